"""Is an image grasp a positive of the labeller at full resolution? The pick judge's second look.

A labelling proposes from ``proposals_per_object`` (260) of an object's surface samples and keeps
at most ``max_grasps_per_object`` positives, 12 mm apart, so a long rim gets few of them: 16-23
round the household bowl. A correct grasp between two of them matches neither: on the new pads
(2026-12-20) 20 centre-policy detector trials were judged "not detected" and all 20 lifted; 10 were
the bowl, at Jaccard 0.03-0.23 with its nearest label. Labelling every trial with 1,000 proposals
matched 9 of those 10 but costs 4x (1.1 s instead of 0.28 s a trial), and still samples.

:func:`matching_positive` proposes from *every* eligible sample of the object instead, checks only
the proposals drawn at the grasp's angle, nearest first, and stops at the first accepted one that
matches: what a labelling at full density would answer for the one grasp the judge asks about.
The positives are the labeller's own (same check, same surface samples, no spacing and no cap).
"""

from __future__ import annotations

import math

import numpy as np

from perception.camera import CameraIntrinsics, invert_pose, transform_points
from perception.grasp import ANGLE_TOLERANCE_DEG, Grasp, angle_differences_deg, is_correct
from planning.gripper import WSG50, GripperGeometry
from station.labels.antipodal import AntipodalScene
from station.labels.label_types import LabellerParams, ObjectLabels
from station.labels.labelling import check_proposals
from station.labels.projection import project_grasp

# a sample whose closing axis is turned from the grasp by more than the metric's tolerance plus
# the proposals' yaw jitter and this (perspective) cannot give a matching positive
_PERSPECTIVE_SLACK_DEG = 3.0


def matching_positive(objects, object_id: int, grasp: Grasp, intrinsics: CameraIntrinsics,
                      X_WC: np.ndarray, gripper: GripperGeometry = WSG50, seed: int = 0,
                      table_z: float = 0.0, params: LabellerParams | None = None) -> Grasp | None:
    """The first positive of object ``object_id`` at the labeller's full resolution whose image
    rectangle matches ``grasp`` (the paper's metric), or None.

    ``objects`` = [(spec, X_WO 4x4), ...] as for the labeller; with the trial's ``seed`` the
    surface samples are the ones its labels were drawn from."""
    params = params or LabellerParams.for_positives()
    objects = list(objects)
    ks = [k for k, (spec, _X) in enumerate(objects) if int(spec.object_id) == int(object_id)]
    if not ks:
        return None
    k = ks[0]
    rng = np.random.default_rng(int(seed))
    scene = AntipodalScene(objects, gripper, table_z, params, rng)
    idx = scene.eligible(k)
    if len(idx) == 0:
        return None
    # the samples' image positions and closing angles (before the proposals' yaw jitter)
    d_W = scene.closing_axes(idx)
    X_CW = invert_pose(np.asarray(X_WC, dtype=float))
    uv = intrinsics.project(transform_points(X_CW, scene.points[idx]))
    uv_d = intrinsics.project(transform_points(X_CW, scene.points[idx] + 0.01 * d_W))
    ang = np.degrees(np.arctan2(uv_d[:, 1] - uv[:, 1], uv_d[:, 0] - uv[:, 0]))
    turn = angle_differences_deg(ang, grasp.angle_deg)
    keep = turn < ANGLE_TOLERANCE_DEG + params.yaw_jitter_deg + _PERSPECTIVE_SLACK_DEG
    idx, uv = idx[keep], uv[keep]
    # a matching positive nearly repeats the grasp, so one of its contacts lies by the grasp's
    # rectangle: those samples first, the rest only when they give no match
    dist = np.hypot(*(uv - np.asarray(grasp.center_px, dtype=float)).T)
    near = dist < math.hypot(grasp.opening_px / 2, grasp.jaw_px / 2) + grasp.jaw_px
    tally = ObjectLabels(int(object_id), str(object_id))
    drawn = 2 * params.draw_margin_m
    for samples in (idx[near][np.argsort(dist[near])], idx[~near][np.argsort(dist[~near])]):
        props = scene.propose(k, rng, samples)
        good, _failed = check_proposals(scene, k, gripper, params, rng, tally, props)
        for q, X, w, _pre in good:
            g2 = project_grasp(X, w + drawn, intrinsics, X_WC, gripper, q, object_id, params.min_rect_px)
            if g2 is not None and is_correct(grasp, g2):
                return g2
    return None
