"""Planning: back-projection (known answers on a synthetic pinhole scene), selection, motion."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from perception.camera import CameraIntrinsics, look_at
from perception.grasp import Grasp
from planning.backprojection import (
    BackprojectionError,
    BackprojectionParams,
    backproject_grasp,
    estimate_table_z,
    project_grasp_pose,
    top_down_rotation,
)
from planning.gripper import WSG50
from planning.selection import order_candidates, segment_objects

INTR = CameraIntrinsics()
TABLE_Z = 0.0


def render_boxes(X_WC, boxes, intr=INTR, table_z=TABLE_Z) -> np.ndarray:
    """Exact pinhole depth (along the optical axis) of a table plane and axis-aligned boxes
    given as (xmin, xmax, ymin, ymax, height) standing on the table."""
    vv, uu = np.mgrid[0:intr.height, 0:intr.width].astype(float)
    d_C = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu)], -1)
    d_W = d_C @ X_WC[:3, :3].T            # scaled so that the camera-z component is 1
    o = X_WC[:3, 3]
    t = (table_z - o[2]) / d_W[..., 2]     # the table
    t = np.where(t > 0, t, np.inf)
    for (x0, x1, y0, y1, h) in boxes:
        top = table_z + h
        s = (top - o[2]) / d_W[..., 2]     # the box top
        p = o + s[..., None] * d_W
        hit = (s > 0) & (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= y0) & (p[..., 1] <= y1)
        t = np.where(hit & (s < t), s, t)
        # the four side faces
        for axis, val, (a, b, c0, c1) in ((0, x0, (1, 2, y0, y1)), (0, x1, (1, 2, y0, y1)),
                                          (1, y0, (0, 2, x0, x1)), (1, y1, (0, 2, x0, x1))):
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (val - o[axis]) / d_W[..., axis]
            p = o + s[..., None] * d_W
            hit = ((s > 0) & (p[..., a] >= c0) & (p[..., a] <= c1) & (p[..., 2] >= table_z)
                   & (p[..., 2] <= top))
            t = np.where(hit & (s < t), s, t)
    return t.astype(np.float64)  # t is the camera-z distance because d_C has z = 1


NO_MARGIN = BackprojectionParams(opening_margin_frac=0.0, opening_margin_m=0.0,
                                 finger_clearance_m=0.0, scan_factor=0.0)


def test_backprojection_known_answer_top_down_camera():
    X_WC = look_at([0.5, 0.0, 0.9], [0.5, 0.0, 0.0])
    box = (0.47, 0.53, -0.04, 0.04, 0.07)  # 6 cm x 8 cm x 7 cm box centred at (0.5, 0)
    depth = render_boxes(X_WC, [box])
    # An image grasp across the box's x extent, centred on the box, 10 cm opening on the top face.
    truth = np.eye(4)
    truth[:3, :3] = top_down_rotation(np.array([1.0, 0.0, 0.0]))
    truth[:3, 3] = [0.5, 0.0, 0.07]
    g = project_grasp_pose(truth, 0.10, 0.02, INTR, X_WC)
    gp = backproject_grasp(g, depth, INTR, X_WC, table_z=TABLE_Z, params=NO_MARGIN)
    assert gp.on_object
    assert abs(gp.surface_z_m - 0.07) < 1e-4
    expected = truth[:3, 3] - [0.0, 0.0, NO_MARGIN.grasp_depth_m]
    assert np.linalg.norm(gp.position - expected) < 5e-4
    assert abs(gp.opening_m - 0.10) < 5e-4
    assert abs(abs(gp.closing_axis_W @ [1.0, 0.0, 0.0]) - 1.0) < 1e-6
    np.testing.assert_allclose(gp.X_WG[:3, 2], [0, 0, -1], atol=1e-12)
    # The table height estimate from the image alone agrees.
    assert abs(estimate_table_z(depth, INTR, X_WC) - TABLE_Z) < 2e-3


def test_backprojection_tilted_camera_and_robust_to_holes():
    X_WC = look_at([0.2, -0.35, 0.75], [0.55, 0.05, 0.0], image_up=(0.0, 0.0, -1.0))
    box = (0.52, 0.58, 0.02, 0.08, 0.06)
    depth = render_boxes(X_WC, [box])
    rng = np.random.default_rng(0)
    holes = rng.random(depth.shape) < 0.15         # 15 % of the pixels lose their depth
    depth[holes] = 0.0
    speckle = rng.random(depth.shape) < 0.02       # and 2 % are wildly wrong
    depth[speckle] *= 1.5
    truth = np.eye(4)
    truth[:3, :3] = top_down_rotation(np.array([math.cos(0.6), math.sin(0.6), 0.0]))
    truth[:3, 3] = [0.55, 0.05, 0.06]
    g = project_grasp_pose(truth, 0.04, 0.015, INTR, X_WC)
    # A 4 cm opening on a 6 cm box lands both fingers on its top (a grasp the landing check
    # rejects, test below): this test is about reading depth, so it skips the landing.
    params = replace(NO_MARGIN, finger_landing=False)
    gp = backproject_grasp(g, depth, INTR, X_WC, table_z=TABLE_Z, params=params)
    assert abs(gp.surface_z_m - 0.06) < 5e-4
    np.testing.assert_allclose(gp.position[:2], truth[:2, 3], atol=1e-3)
    assert abs(gp.closing_axis_W @ truth[:3, 0]) > math.cos(math.radians(0.5))
    assert abs(gp.opening_m - 0.04) < 1e-3


def test_pose_round_trip():
    """pose -> image rectangle -> pose, for several poses and a tilted camera."""
    X_WC = look_at([0.1, 0.3, 0.8], [0.5, 0.0, 0.0], image_up=(0.0, 0.0, -1.0))
    box = (0.40, 0.60, -0.10, 0.10, 0.04)   # a wide slab: every grasp below lands on its top
    depth = render_boxes(X_WC, [box])
    params = BackprojectionParams(opening_margin_frac=0.0, opening_margin_m=0.0,
                                  finger_clearance_m=0.0, scan_factor=0.0, grasp_depth_m=0.0,
                                  finger_landing=False)  # the slab is under the fingers: geometry only
    for k, (x, y, yaw, opening) in enumerate([(0.5, 0.0, 0.0, 0.05), (0.45, -0.05, 1.0, 0.08),
                                              (0.55, 0.06, -2.2, 0.03)]):
        X = np.eye(4)
        X[:3, :3] = top_down_rotation(np.array([math.cos(yaw), math.sin(yaw), 0.0]))
        X[:3, 3] = [x, y, 0.04]
        g = project_grasp_pose(X, opening, WSG50.finger_width_m, INTR, X_WC)
        gp = backproject_grasp(g, depth, INTR, X_WC, table_z=TABLE_Z, params=params)
        np.testing.assert_allclose(gp.position, X[:3, 3], atol=5e-4, err_msg=f"pose {k}")
        assert abs(gp.closing_axis_W @ X[:3, 0]) > math.cos(math.radians(0.5))
        assert abs(gp.opening_m - opening) < 5e-4
        g2 = project_grasp_pose(gp.X_WG, gp.opening_m, WSG50.finger_width_m, INTR, X_WC)
        assert np.hypot(*(np.subtract(g2.center_px, g.center_px))) < 0.5


def test_grasp_height_respects_the_table_and_opening_covers_the_object():
    X_WC = look_at([0.5, 0.0, 0.9], [0.5, 0.0, 0.0])
    flat = (0.455, 0.545, -0.03, 0.03, 0.015)  # a 1.5 cm tall, 9 cm long flat object
    depth = render_boxes(X_WC, [flat])
    truth = np.eye(4)
    truth[:3, :3] = top_down_rotation(np.array([1.0, 0.0, 0.0]))
    truth[:3, 3] = [0.5, 0.0, 0.015]
    # A too-narrow rectangle (6 cm) over a 9 cm object: the depth scan widens the opening.
    g = project_grasp_pose(truth, 0.06, 0.02, INTR, X_WC)
    gp = backproject_grasp(g, depth, INTR, X_WC, table_z=TABLE_Z)
    tip_z = gp.position[2] - WSG50.tip_depth_m
    assert tip_z >= TABLE_Z + BackprojectionParams().tip_clearance_m - 1e-9
    assert gp.extent_m is not None and abs(gp.extent_m - 0.09) < 3e-3
    assert gp.opening_m >= 0.09 + 0.01 and gp.opening_m <= WSG50.max_opening_m


def test_a_finger_landing_as_high_as_the_object_rejects_the_grasp():
    """Finger landing lifts a grasp whose finger footprint holds something tall; when the lift puts
    the tips above everything between the pads, the grasp would close on air: it is rejected (the
    planner then tries the next candidate), and a lift that leaves the pads enough is kept."""
    from planning.backprojection import BackprojectionError
    X_WC = look_at([0.5, 0.0, 0.9], [0.5, 0.0, 0.0])
    X = np.eye(4)
    X[:3, :3] = top_down_rotation(np.array([1.0, 0.0, 0.0]))
    X[:3, 3] = [0.5, 0.0, 0.01]
    opening = 0.05                        # fingers land at x = 0.5 +- (0.025 .. 0.037)
    low = (0.49, 0.51, -0.01, 0.01, 0.010)             # 10 mm tall, between the pads
    params = BackprojectionParams(opening_margin_frac=0.0, opening_margin_m=0.0, scan_factor=0.0)
    g = project_grasp_pose(X, opening, 0.02, INTR, X_WC, surface_z=0.01)

    alone = backproject_grasp(g, render_boxes(X_WC, [low]), INTR, X_WC, TABLE_Z, params=params)
    assert alone.position[2] - WSG50.tip_depth_m < 0.005          # tips low on the object

    tall = (0.525, 0.545, -0.02, 0.02, 0.012)          # a 12 mm neighbour under one finger
    with pytest.raises(BackprojectionError, match="finger would land"):
        backproject_grasp(g, render_boxes(X_WC, [low, tall]), INTR, X_WC, TABLE_Z, params=params)

    # A 4 mm neighbour lifts the grasp but leaves the pads 10 - 4 - 3 (clearance) = 3 mm: kept.
    short = (0.525, 0.545, -0.02, 0.02, 0.004)
    lifted = backproject_grasp(g, render_boxes(X_WC, [low, short]), INTR, X_WC, TABLE_Z, params=params)
    tip_z = lifted.position[2] - WSG50.tip_depth_m
    assert 0.004 < tip_z < 0.010 - params.min_pad_overlap_m
    off = replace(params, min_pad_overlap_m=0.0)
    assert backproject_grasp(g, render_boxes(X_WC, [low, tall]), INTR, X_WC, TABLE_Z,
                             params=off).position[2] - WSG50.tip_depth_m > 0.012


def test_a_part_thinner_than_the_closed_fingers_gap_is_rejected():
    """A gripper that closes to a gap (Drake's WSG 50: 5 mm between its studs) cannot squeeze a
    part under that gap + ``min_part_width_m``: a 6 mm bar is rejected for it, kept for ours
    (closing to 0), and a 14 mm bar is kept for both."""
    from planning.gripper import GripperGeometry
    X_WC = look_at([0.5, 0.0, 0.9], [0.5, 0.0, 0.0])
    gapped = GripperGeometry(min_opening_m=0.005, closed_gap_m=0.005)
    X = np.eye(4)
    X[:3, :3] = top_down_rotation(np.array([1.0, 0.0, 0.0]))
    X[:3, 3] = [0.5, 0.0, 0.012]
    g = project_grasp_pose(X, 0.03, 0.02, INTR, X_WC, surface_z=0.012)
    for width_m, kept_by_gapped in ((0.006, False), (0.014, True)):
        bar = (0.5 - width_m / 2, 0.5 + width_m / 2, -0.05, 0.05, 0.012)   # long along y
        depth = render_boxes(X_WC, [bar])
        ours = backproject_grasp(g, depth, INTR, X_WC, TABLE_Z)
        assert abs(ours.extent_m - width_m) < 3e-3
        if kept_by_gapped:
            assert backproject_grasp(g, depth, INTR, X_WC, TABLE_Z, gapped).extent_m > 0.009
        else:
            with pytest.raises(BackprojectionError, match="closed fingers"):
                backproject_grasp(g, depth, INTR, X_WC, TABLE_Z, gapped)
    off = BackprojectionParams(min_part_width_m=0.0)
    bar = (0.497, 0.503, -0.05, 0.05, 0.012)
    assert backproject_grasp(g, render_boxes(X_WC, [bar]), INTR, X_WC, TABLE_Z, gapped, params=off)


def test_segmentation_and_center_policy():
    X_WC = look_at([0.5, 0.0, 0.9], [0.5, 0.0, 0.0])
    boxes = [(0.40, 0.46, -0.10, -0.04, 0.05), (0.55, 0.61, 0.02, 0.10, 0.03)]
    depth = render_boxes(X_WC, boxes)
    blobs, labels = segment_objects(depth, INTR, X_WC, table_z=TABLE_Z)
    assert len(blobs) == 2
    X_CW = np.linalg.inv(X_WC)
    centres = sorted(INTR.project((X_CW @ [0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3]), b[4], 1.0])[:3])
                     .tolist() for b in boxes)
    got = sorted(list(b.centroid_px) for b in blobs)
    np.testing.assert_allclose(got, centres, atol=2.0)  # the mask is computed at stride 2
    c0 = np.array(centres[0])
    off = Grasp(tuple(c0 + [15.0, 0.0]), 0.0, 40.0, 15.0, score=0.9)
    on = Grasp(tuple(c0 + [1.0, 1.0]), 0.0, 40.0, 15.0, score=0.5)
    assert order_candidates([on, off], "top1")[0] is off
    ordered = order_candidates([on, off], "center", depth_m=depth, intrinsics=INTR, X_WC=X_WC,
                               table_z=TABLE_Z)
    assert ordered[0] is on and ordered[1] is off
    with pytest.raises(ValueError):
        order_candidates([on], "nope")


# ---- motion ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def planner():
    from planning.motion import MotionPlanner

    return MotionPlanner()


def _top_down(x, y, z, yaw=0.0):
    from planning.backprojection import GraspPose

    X = np.eye(4)
    X[:3, :3] = top_down_rotation(np.array([math.cos(yaw), math.sin(yaw), 0.0]))
    X[:3, 3] = [x, y, z]
    return GraspPose(X, 0.06, z + 0.02, 0.0, z + 0.02)


def test_motion_plan_tracks_keyframes_within_limits(planner):
    arm = planner.arm
    gp = _top_down(0.55, 0.08, 0.03, yaw=0.7)
    plan = planner.plan(gp, arm.nominal_q)
    # Inside the joint limits, under the velocity limits, zero velocity at both ends.
    assert np.all(plan.q >= arm.q_lo) and np.all(plan.q <= arm.q_hi)
    v = np.diff(plan.q, axis=0) / np.diff(plan.times)[:, None]
    assert np.all(np.abs(v) <= arm.v_max * planner.params.velocity_fraction + 1e-9)
    # The grasp keyframe is reached, up to the x_G sign (the planner may flip the closing axis).
    j = int(np.argmin(np.abs(plan.times - plan.keyframe_times["grasp"])))
    X = arm.fk(plan.q[j]).GetAsMatrix4()
    assert np.linalg.norm(X[:3, 3] - gp.X_WG[:3, 3]) < 2e-3
    assert abs(X[:3, 0] @ gp.X_WG[:3, 0]) > math.cos(math.radians(2))
    np.testing.assert_allclose(X[:3, 2], [0, 0, -1], atol=0.035)
    # The approach is vertical: between pre-grasp and grasp the gripper stays above the grasp point.
    t0, t1 = plan.keyframe_times["pregrasp"], plan.keyframe_times["grasp"]
    for qk in plan.q[(plan.times >= t0) & (plan.times <= t1)]:
        p = arm.fk(qk).translation()
        assert np.linalg.norm(p[:2] - gp.X_WG[:2, 3]) < 3e-3
    # The lift raises the grasp frame by lift_m.
    X_end = arm.fk(plan.q[-1]).GetAsMatrix4()
    assert abs(X_end[2, 3] - gp.X_WG[2, 3] - planner.params.lift_m) < 2e-3


def test_unreachable_grasp_falls_back_to_the_next(planner):
    from planning.motion import Unreachable, plan_first_reachable

    far = _top_down(1.60, 0.0, 0.03)        # 1.6 m away: beyond the arm's reach
    near = _top_down(0.50, -0.05, 0.03, yaw=-1.2)
    with pytest.raises(Unreachable):
        planner.plan(far, planner.arm.nominal_q)
    plan, index, attempts = plan_first_reachable(planner, [("far", far), ("near", near)],
                                                 planner.arm.nominal_q)
    assert plan is not None and index == 1
    assert len(attempts) == 1 and "Unreachable" in attempts[0].reason
    plan, index, attempts = plan_first_reachable(planner, [("far", far)], planner.arm.nominal_q)
    assert plan is None and index is None and len(attempts) == 1


def test_a_tilted_approach_leans_towards_the_base_and_keeps_the_tips_off_the_table():
    from planning.approach_tilt import tilt_towards_base

    gp = _top_down(0.31, 0.0, 0.02, yaw=math.pi / 2)        # closing axis across the radial x
    tilted = tilt_towards_base(gp, np.zeros(3), math.radians(25), WSG50, 0.003)
    z_G = tilted.X_WG[:3, 2]
    assert z_G[0] < 0 and math.degrees(math.acos(-z_G[2])) == pytest.approx(25.0)
    np.testing.assert_allclose(tilted.X_WG[:3, 0], gp.X_WG[:3, 0], atol=1e-12)   # fingers level
    R, p = tilted.X_WG[:3, :3], tilted.X_WG[:3, 3]
    h = gp.opening_m / 2 + WSG50.finger_thickness_m
    corners = [R @ [x, y, WSG50.tip_depth_m] + p for x in (h, -h) for y in (0.011, -0.011)]
    assert min(c[2] for c in corners) >= 0.003 - 1e-9
    assert p[2] > gp.X_WG[2, 3]                             # raised for the finger width's corner
    away = tilt_towards_base(gp, np.zeros(3), -math.radians(25), WSG50, 0.003)
    assert away.X_WG[0, 2] > 0 and math.degrees(math.acos(-away.X_WG[2, 2])) == pytest.approx(25.0)
    with pytest.raises(BackprojectionError, match="points at the arm's base"):
        tilt_towards_base(_top_down(0.31, 0.0, 0.02, yaw=0.0), np.zeros(3), math.radians(25), WSG50, 0.003)


def test_an_object_too_near_the_base_for_a_top_down_grasp_is_planned_tilted(planner):
    """At 0.31 m from the base no top-down pose is reachable; with the tilt fallback the same
    image grasp is planned, its approach leaning towards the base; without it, nothing."""
    from planning.motion import MotionParams, MotionPlanner
    from planning.pick_planning import plan_pick

    X_WC = look_at([0.31, 0.0, 0.8], [0.31, 0.0, 0.0])
    bar = (0.26, 0.36, -0.015, 0.015, 0.04)                 # 10 cm along x, 3 cm across, 4 cm tall
    depth = render_boxes(X_WC, [bar])
    truth = _top_down(0.31, 0.0, 0.02, yaw=math.pi / 2).X_WG
    g = project_grasp_pose(truth, 0.05, 0.02, INTR, X_WC, surface_z=0.04)
    q0 = planner.arm.nominal_q
    off = MotionPlanner(planner.arm, replace(MotionParams(), reach_tilts_rad=()))
    assert plan_pick([g], depth, INTR, X_WC, off, q0).plan is None
    planned = plan_pick([g], depth, INTR, X_WC, planner, q0)
    assert planned.plan is not None and planned.index == 0
    assert planned.plan.X_WG_grasp[0, 2] < -0.3             # z_G leans towards the base (-x)
    assert "Unreachable" in planned.attempts[0].reason      # the top-down try came first
