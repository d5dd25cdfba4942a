"""Ground-truth grasps per object: antipodal positives, provably failing negatives, image rectangles.

For each object of a settled scene (``objects`` = [(spec, X_WO 4x4), ...]) the antipodal check of
station/labels/antipodal.py accepts or rejects each proposal, then:

* positives: the best accepted grasps, kept spread out over the object by
  :func:`suppress_near_duplicates` (position and closing angle);
* negatives: plausible grasps whose 3-D check provably fails: a positive turned by a wrong angle,
  a positive shifted off the object, and the rejected proposals (too wide for the stroke,
  colliding, not antipodal, ...), each with its ``LabelReason``; kept only if they also fail for
  a gripper that merely grazes (``negative_graze_m``) and at the planner's pose of their rectangle;
* neither: ``marginal`` grasps (contact just above the finger tips), which lift too often to be
  negatives and too rarely to be positives.

:func:`label_objects_3d` depends only on the scene; station/labels/projection.py draws the result
for a camera, and :func:`label_objects` does both.
"""

from __future__ import annotations

import math

import numpy as np

from perception.camera import CameraIntrinsics
from planning.gripper import WSG50, GripperGeometry
from station.labels.antipodal import AntipodalScene
from station.labels.execution import ExecutionCheck
from station.labels.geometry import closing_yaw, rotate_about_z_G, shift_G
from station.labels.label_types import (
    Grasp3D,
    LabellerParams,
    LabelReason,
    ObjectLabels,
    SceneLabels,
)
from station.labels.projection import project_labels


def suppress_near_duplicates(cands: list[tuple], dist_m: float, angle_deg: float, limit: int) -> list[tuple]:
    """Greedy spacing of candidate grasps: the best first, dropping any that nearly repeats one kept.

    ``cands`` are tuples ``(quality, X_WG, ...)`` (extra fields ride along). Taken in order of
    decreasing quality (stable for ties), a candidate is dropped when a kept one has its origin
    closer than ``dist_m`` **and** its closing axis within ``angle_deg`` (modulo 180 degrees: a
    parallel gripper is symmetric); at most ``limit`` are kept. This compares grasp poses, not
    rectangle overlaps: two grasps at one place but crossing at a large angle are both kept.
    """
    kept = []
    ang = math.radians(angle_deg)
    for c in sorted(cands, key=lambda t: -t[0]):
        o, a = c[1][:3, 3], closing_yaw(c[1])
        clash = False
        for k in kept:
            if np.linalg.norm(k[1][:3, 3] - o) < dist_m:
                da = abs((a - closing_yaw(k[1]) + math.pi / 2) % math.pi - math.pi / 2)
                if da < ang:
                    clash = True
                    break
        if not clash:
            kept.append(c)
            if len(kept) >= limit:
                break
    return kept


def label_objects(objects, intrinsics: CameraIntrinsics, X_WC: np.ndarray,
                  gripper: GripperGeometry = WSG50, rng: np.random.Generator | None = None,
                  table_z: float = 0.0, params: LabellerParams | None = None) -> SceneLabels:
    """Antipodal ground-truth grasps for ``objects`` = [(spec, X_WO 4x4), ...] seen by a camera.

    ``spec`` needs ``visual_mesh`` (trimesh in the object frame), ``object_id`` and ``name``.
    The 3-D labels depend only on the scene; :func:`project_labels` turns them into image
    rectangles for any camera (the dataset labels a settled scene once and projects it per view).
    """
    params = params or LabellerParams()
    labels = label_objects_3d(objects, gripper, rng, table_z, params)
    return project_labels(labels, intrinsics, X_WC, gripper, params)


def label_objects_3d(objects, gripper: GripperGeometry = WSG50, rng: np.random.Generator | None = None,
                     table_z: float = 0.0, params: LabellerParams | None = None) -> SceneLabels:
    """The 3-D part of :func:`label_objects`: grasps and failing grasps, no image rectangles."""
    params = params or LabellerParams()
    rng = rng if rng is not None else np.random.default_rng(0)
    objects = list(objects)
    scene = AntipodalScene(objects, gripper, table_z, params, rng)
    check = ExecutionCheck(scene, gripper, params) if params.judge_at_planner_pose and objects else None
    out = []
    for k, (spec, _X) in enumerate(objects):
        oid = int(spec.object_id)
        ol = ObjectLabels(oid, str(getattr(spec, "name", oid)))
        good, failed = check_proposals(scene, k, gripper, params, rng, ol)
        kept = suppress_near_duplicates(good, params.nms_distance_m, params.nms_angle_deg,
                                        params.max_grasps_per_object)
        ol.grasps = [Grasp3D(X, w, pre, oid, q) for q, X, w, pre in kept]
        negs = _provably_failing(scene, check, k, _negatives(scene, k, kept, failed, params, rng), params)
        ol.negative_grasps = [Grasp3D(X, w, pre, oid, 0.0, reason) for _, X, w, pre, reason in negs]
        out.append(ol)
    return SceneLabels(out)


def check_proposals(scene: AntipodalScene, k: int, gripper: GripperGeometry, params: LabellerParams,
                    rng: np.random.Generator, ol: ObjectLabels, props: list[tuple] | None = None):
    """Check proposals on object ``k`` (``props``, else ``scene.propose(k, rng)``); counts
    ``ol.proposals`` and ``ol.rejections``.

    Returns (good, failed): good = [(quality, X_WG, width, pre_open)] of accepted grasps,
    failed = [(reason, X_WG, width, pre_open)] of rejected ones.
    """
    props = scene.propose(k, rng) if props is None else props
    ol.proposals = len(props)
    good, failed = [], []
    for X, pre, w_ray in props:
        if params.pre_opening_m(w_ray, gripper.max_opening_m) is None:
            # wider than the stroke: drawn as the rectangle across the object, a negative
            too_wide = LabelReason.TOO_WIDE
            ol.rejections[too_wide] = ol.rejections.get(too_wide, 0) + 1
            failed.append((too_wide, X, w_ray, pre))
            continue
        reason, info = scene.evaluate(k, X, pre)
        if reason == LabelReason.COLLISION:
            # the object may widen away from the ray's height: open to its full extent in the
            # finger band (if that fits the stroke) and try again
            wide = _widened(scene, k, X, params)
            if wide is not None:
                r2, info2 = scene.evaluate(k, *wide)
                if r2 == LabelReason.OK:
                    X, pre, reason, info = *wide, r2, info2
        if reason == LabelReason.OK:
            # recentre on the contacts and re-check with the final pre-grasp opening
            Xc = shift_G(X, [(info["xl"] + info["xr"]) / 2, 0, 0])
            pre2 = params.pre_opening_m(info["width"], gripper.max_opening_m)
            reason, info2 = scene.evaluate(k, Xc, pre2)
            if reason == LabelReason.OK:
                good.append((info2["quality"], Xc, info2["width"], pre2))
                continue
            X, pre, info = Xc, pre2, info2
        ol.rejections[reason] = ol.rejections.get(reason, 0) + 1
        width = info.get("width", w_ray)
        failed.append((reason, X, width, pre))
    return good, failed


def _widened(scene: AntipodalScene, k: int, X: np.ndarray,
             params: LabellerParams) -> tuple[np.ndarray, float] | None:
    """(X_WG, pre-grasp opening) centred on and opened to object k's full extent in the finger
    band at X, or None where that does not fit the stroke."""
    wide = scene.band_extent(k, X)
    if wide is None:
        return None
    pre = params.pre_opening_m(wide[1] - wide[0], scene.gripper.max_opening_m)
    if pre is None:
        return None
    return shift_G(X, [(wide[0] + wide[1]) / 2, 0, 0]), pre


_GRAZE_CAN_CHANGE = (LabelReason.COLLISION, LabelReason.WRONG_ANGLE)
_NOT_FAILING = (LabelReason.OK, LabelReason.MARGINAL)   # what no negative may be


def _provably_failing(scene: AntipodalScene, check: ExecutionCheck | None, k: int, negs: list[tuple],
                      params: LabellerParams) -> list[tuple]:
    """The negatives that fail beyond doubt: also for fingers and palm ``negative_graze_m``
    narrower on each side (what the descent only grazes, the arm nudges aside and may still
    lift), and, with a ``check``, also at the pose the planner makes of their rectangle
    (station/labels/execution.py; one the planner cannot place keeps its label). At the
    labeller's own pose only a collision can turn into a pass when the gripper is narrowed (every
    later test is the same), so only `collision` and `wrong_angle` negatives (a turned positive:
    its failure was not recorded) are checked again there; a `collision` negative must also fail
    opened to the object's full extent in the finger band.

    Positives are not re-judged: at the planner's pose the check rejects most bowl positives
    (a sloped wall: `not_antipodal`; the finger column grazing the rim: `collision`), yet 13 of 13
    bowl positives lifted with the arm. The check (mu 0.5, any point in the finger column) is
    stricter than physics (pads at mu 1.0 that nudge what they graze), which is safe for a
    negative's failure and wrong for a positive's."""
    graze, d = params.negative_graze_m, 2 * params.draw_margin_m
    out = []
    for c in negs:
        _q, X, w, pre, reason = c
        if (graze > 0 and reason in _GRAZE_CAN_CHANGE
                and scene.evaluate(k, X, pre, graze)[0] in _NOT_FAILING):
            continue
        if reason == LabelReason.COLLISION:
            # opened to the object's full extent in the band (the planner opens to the scanned
            # extent) it may pass: on the household scissors 3-4 of 30 collision negatives per
            # placement did, and 6 of 61 executed ones lifted (validate-labels, 2026-12-15)
            wide = _widened(scene, k, X, params)
            if wide is not None and scene.evaluate(k, *wide, graze)[0] in _NOT_FAILING:
                continue
        if check is not None and check.reason(k, X, max(w, params.min_width_m) + d, graze) in _NOT_FAILING:
            continue
        out.append(c)
    return out


def _negatives(scene: AntipodalScene, k: int, kept: list[tuple], failed: list[tuple],
               params: LabellerParams, rng: np.random.Generator) -> list[tuple]:
    """Provably failing grasps near object ``k``: [(0.0, X_WG, width, pre_open, reason)], spread out.

    ``kept`` are the positives (quality, X_WG, width, pre_open), ``failed`` the rejected proposals.
    """
    cands: list[tuple[LabelReason, np.ndarray, float, float]] = []
    for _q, X, w, pre in kept:
        # wrong angle: the same rectangle turned 45..90 degrees
        turn = math.radians(rng.uniform(45, 90)) * rng.choice([-1, 1])
        cands.append((LabelReason.WRONG_ANGLE, rotate_about_z_G(X, turn), w, pre))
        # off the object: shifted across the jaw by more than the object's extent there
        side = rng.choice([-1, 1]) * rng.uniform(0.03, 0.07)
        cands.append((LabelReason.OFF_OBJECT, shift_G(X, [0, side, 0]), w, pre))
    order = rng.permutation(len(failed))
    cands += [failed[i] for i in order if failed[i][0] != LabelReason.MARGINAL]
    negs: list[tuple[LabelReason, np.ndarray, float, float]] = []
    for reason, X, w, pre in cands:
        if len(negs) >= 2 * params.max_negatives_per_object:
            break
        if reason in (LabelReason.WRONG_ANGLE, LabelReason.OFF_OBJECT):
            # a moved positive is a negative only if it really fails; keep the real reason
            # when a shifted grasp fails for another one (e.g. it lands on a neighbour)
            r2, _info = scene.evaluate(k, X, pre)
            if r2 in _NOT_FAILING:
                continue
            if reason == LabelReason.OFF_OBJECT and r2 != LabelReason.OFF_OBJECT:
                reason = r2
        negs.append((reason, X, w, pre))
    return suppress_near_duplicates([(0.0, X, w, pre, reason) for reason, X, w, pre in negs],
                                    params.nms_distance_m * 0.5, params.nms_angle_deg * 0.5,
                                    2 * params.max_negatives_per_object)
