"""3-D labels drawn as image grasp rectangles for one camera (docs/conventions.md, 'Image grasp rectangles').

A grasp becomes a Cornell-style rectangle: centre = projection of the grasp point, opening = the
distance between the projected fingers at the drawn width, jaw = projected finger width (or a
look's drawing convention, ``jaw_rule``), angle = projected closing axis. Positives are drawn at
their contact width plus ``draw_margin_m`` per side. Negatives that the rectangle metric (docs/metric.md) would count as matching a positive are
dropped, so no negative is "correct".
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from perception.camera import CameraIntrinsics, invert_pose, transform_points
from perception.grasp import ANGLE_TOLERANCE_DEG, Grasp, angle_differences_deg, is_correct
from planning.gripper import WSG50, GripperGeometry
from station.labels.label_types import LabellerParams, ObjectLabels, SceneLabels


def project_grasp(X_WG: np.ndarray, opening_m: float, intrinsics: CameraIntrinsics,
                  X_WC: np.ndarray, gripper: GripperGeometry = WSG50, score: float = 1.0,
                  object_id: int | None = None, min_px: float = 3.0) -> Grasp | None:
    """Image rectangle of a 3-D grasp drawn ``opening_m`` wide; None if not fully in the image."""
    return _project(X_WG, opening_m, intrinsics, invert_pose(np.asarray(X_WC, dtype=float)), gripper,
                    score, object_id, min_px)


def _project(X_WG: np.ndarray, opening_m: float, intrinsics: CameraIntrinsics, X_CW: np.ndarray,
             gripper: GripperGeometry, score: float, object_id: int | None, min_px: float,
             jaw_rule: Callable[[float], float] | None = None) -> Grasp | None:
    """:func:`project_grasp` with the camera's inverse pose given (a view draws hundreds);
    ``jaw_rule``: the jaw side drawn from the opening (a dataset's convention) instead of the
    projected finger width."""
    o, x, y = X_WG[:3, 3], X_WG[:3, 0], X_WG[:3, 1]
    hw = gripper.finger_width_m / 2
    pts_W = np.array([o, o - x * opening_m / 2, o + x * opening_m / 2, o - y * hw, o + y * hw])
    p_C = transform_points(X_CW, pts_W)
    z = p_C[:, 2]
    if z.min() <= 1e-3:
        return None
    u, v = intrinsics.project(p_C).T
    ex, ey = float(u[2] - u[1]), float(v[2] - v[1])
    opening_px = float(np.hypot(ex, ey))
    jaw_px = float(np.hypot(u[4] - u[3], v[4] - v[3])) if jaw_rule is None else float(jaw_rule(opening_px))
    if opening_px < min_px or jaw_px < min_px:
        return None
    g = Grasp((u[0], v[0]), math.degrees(math.atan2(ey, ex)), opening_px, jaw_px,
              float(score), object_id)
    c = g.corners()
    if (c[:, 0].min() < 0 or c[:, 1].min() < 0 or c[:, 0].max() > intrinsics.width - 1
            or c[:, 1].max() > intrinsics.height - 1):
        return None
    return g


def project_labels(labels: SceneLabels, intrinsics: CameraIntrinsics, X_WC: np.ndarray,
                   gripper: GripperGeometry = WSG50, params: LabellerParams | None = None,
                   jaw_rule: Callable[[float], float] | None = None) -> SceneLabels:
    """Image rectangles of 3-D labels for one camera; grasps not fully in the image are dropped,
    as are negatives that the paper's metric would count as matching a positive. ``jaw_rule``:
    see :func:`_project` (``Look.jaw_rule``)."""
    params = params or LabellerParams()
    X_CW = invert_pose(np.asarray(X_WC, dtype=float))
    out = []
    for ol in labels.objects:
        n = ObjectLabels(ol.object_id, ol.name, proposals=ol.proposals, rejections=dict(ol.rejections))
        for g3 in ol.grasps:
            g2 = _project(g3.X_WG, g3.opening_m + 2 * params.draw_margin_m, intrinsics, X_CW,
                          gripper, 1.0, ol.object_id, params.min_rect_px, jaw_rule)
            if g2 is not None:
                n.grasps.append(g3)
                n.positives.append(g2)
        out.append(n)
    all_pos = [g for n in out for g in n.positives]
    # rectangles whose enclosing circles are apart do not overlap (Jaccard 0, never "correct"),
    # nor are rectangles turned by the metric's angle tolerance or more: only the positives near
    # a negative and about parallel to it go through the exact metric (same answers, far fewer calls)
    pos_c = np.array([g.center_px for g in all_pos], dtype=float).reshape(-1, 2)
    pos_r = np.array([0.5 * math.hypot(g.opening_px, g.jaw_px) for g in all_pos], dtype=float)
    pos_a = np.array([g.angle_deg for g in all_pos], dtype=float)
    for ol, n in zip(labels.objects, out):
        for g3 in ol.negative_grasps:
            if len(n.negatives) >= params.max_negatives_per_object:
                break
            draw = max(g3.opening_m, params.min_width_m) + 2 * params.draw_margin_m
            g2 = _project(g3.X_WG, draw, intrinsics, X_CW, gripper, 0.0, ol.object_id, params.min_rect_px,
                          jaw_rule)
            if g2 is None:
                continue
            r2 = 0.5 * math.hypot(g2.opening_px, g2.jaw_px)
            near = np.flatnonzero((np.hypot(*(pos_c - g2.center_px).T) < pos_r + r2 + 1.0)
                                  & (angle_differences_deg(g2.angle_deg, pos_a) < ANGLE_TOLERANCE_DEG + 1e-6))
            if any(is_correct(g2, all_pos[i]) for i in near):
                continue
            n.negative_grasps.append(g3)
            n.negatives.append(g2)
    return SceneLabels(out)
