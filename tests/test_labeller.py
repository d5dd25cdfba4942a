"""Antipodal labeller on known geometry, and the free-floating-gripper check that labels are real."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from perception.camera import CameraIntrinsics
from perception.grasp import is_correct
from planning.gripper import WSG50
from station.labels.antipodal import AntipodalScene
from station.labels.free_gripper import simulate_grasp
from station.labels.geometry import box_corners, finger_boxes_G, grasp_frame
from station.labels.label_types import Grasp3D, LabellerParams, LabelReason
from station.labels.labelling import (
    label_objects,
    label_objects_3d,
    suppress_near_duplicates,
)
from station.labels.projection import project_labels

INTR = CameraIntrinsics()
CAM_H = 0.7


def _camera() -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])   # looking straight down, image x = +x_W, y = -y_W
    X[:3, 3] = [0, 0, CAM_H]
    return X


def _box(size, oid=1, xy=(0.0, 0.0), yaw=0.0):
    spec = SimpleNamespace(name=f"box{oid}", object_id=oid, visual_mesh=trimesh.creation.box(size), mass_kg=0.2)
    X = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    X[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    X[:3, 3] = [xy[0], xy[1], size[2] / 2]
    return spec, X


@pytest.fixture(scope="module")
def box_labels():
    spec, X = _box((0.12, 0.05, 0.04))
    return spec, X, label_objects([(spec, X)], INTR, _camera(), rng=np.random.default_rng(0))


def test_box_grasps_cross_the_short_side(box_labels):
    _, _, labels = box_labels
    grasps = labels.objects[0].grasps
    assert len(grasps) >= 8
    for g in grasps:
        x_G, z_G = g.X_WG[:3, 0], g.X_WG[:3, 2]
        assert abs(x_G[0]) < math.sin(math.radians(15))       # closing along y_W: the 5 cm side
        assert z_G[2] < -0.99                                  # top-down approach
        assert g.opening_m == pytest.approx(0.05, abs=0.003)
        assert g.pregrasp_opening_m <= WSG50.max_opening_m
        assert 0 < g.quality <= 1


def test_box_grasps_spread_and_clear_the_table(box_labels):
    _, _, labels = box_labels
    centres = np.array([g.X_WG[:3, 3] for g in labels.objects[0].grasps])
    assert np.ptp(centres[:, 0]) > 0.04                        # spread along the box, not one grasp
    for g in labels.objects[0].grasps:
        for lo, hi in finger_boxes_G(g.pregrasp_opening_m):
            corners = box_corners(lo, hi) @ g.X_WG[:3, :3].T + g.X_WG[:3, 3]
            assert corners[:, 2].min() >= LabellerParams().tip_clearance_m - 1e-9  # tips clear the table
        # pads overlap the box (top at 4 cm)
        assert g.X_WG[2, 3] - WSG50.tip_depth_m < 0.04


def test_box_rectangles_in_image_and_sized(box_labels):
    _, _, labels = box_labels
    ol = labels.objects[0]
    assert len(ol.positives) == len(ol.grasps)
    for g, g3 in zip(ol.positives, ol.grasps):
        c = g.corners()
        assert c.min() >= 0 and c[:, 0].max() < INTR.width and c[:, 1].max() < INTR.height
        depth = CAM_H - g3.X_WG[2, 3]
        expected = (g3.opening_m + 2 * LabellerParams().draw_margin_m) * INTR.fx / depth
        assert g.opening_px == pytest.approx(expected, rel=0.03)
        assert g.jaw_px == pytest.approx(WSG50.finger_width_m * INTR.fx / depth, rel=0.03)
        # closing axis along y_W = image -y: a vertical rectangle (angle near +-90)
        assert abs(abs(g.angle_deg) - 90) < 15
        assert g.object_id == 1


def test_negatives_fail_and_do_not_match_positives(box_labels):
    spec, X, labels = box_labels
    ol = labels.objects[0]
    assert len(ol.negatives) >= 5
    reasons = {g.reason for g in ol.negative_grasps}
    assert reasons & {LabelReason.WRONG_ANGLE, LabelReason.OFF_OBJECT, LabelReason.TOO_WIDE}
    for n in ol.negatives:
        assert not any(is_correct(n, p) for p in ol.positives)
    scene = AntipodalScene([(spec, X)], WSG50, 0.0, LabellerParams(), np.random.default_rng(1))
    for g in ol.negative_grasps:
        if g.reason in (LabelReason.WRONG_ANGLE, LabelReason.OFF_OBJECT):
            assert scene.evaluate(0, g.X_WG, g.pregrasp_opening_m)[0] != LabelReason.OK


def test_too_wide_object_has_no_positives():
    spec, X = _box((0.13, 0.12, 0.04))
    labels = label_objects([(spec, X)], INTR, _camera(), rng=np.random.default_rng(0))
    assert labels.objects[0].grasps == []
    assert any(g.reason == LabelReason.TOO_WIDE for g in labels.objects[0].negative_grasps)


def test_neighbour_blocks_fingers():
    a = _box((0.10, 0.05, 0.04), 1, (0.0, 0.0))
    b = _box((0.10, 0.05, 0.06), 2, (0.0, 0.062))      # 1.2 cm gap along y: no room for a finger
    labels = label_objects([a, b], INTR, _camera(), rng=np.random.default_rng(0))
    ga = labels.objects[0].grasps
    # any grasp of box 1 across its short side (y) would put a finger in the 12 mm gap: none left
    assert all(abs(g.X_WG[1, 0]) < 0.5 for g in ga)
    assert labels.objects[0].rejections.get(LabelReason.COLLISION, 0) > 0


def test_project_labels_moves_with_the_camera(box_labels):
    spec, X, _ = box_labels
    l3 = label_objects_3d([(spec, X)], rng=np.random.default_rng(0))
    cam = _camera()
    cam2 = cam.copy()
    cam2[0, 3] += 0.02                                   # camera 2 cm along +x_W: image shifts left
    p1 = project_labels(l3, INTR, cam).positives
    p2 = project_labels(l3, INTR, cam2).positives
    assert len(p1) == len(p2) > 0
    dx = np.mean([a.center_px[0] - b.center_px[0] for a, b in zip(p1, p2)])
    assert dx == pytest.approx(0.02 * INTR.fx / (CAM_H - 0.03), rel=0.2)


def test_reason_codes_are_the_saved_strings(box_labels):
    """Datasets store reasons as these strings (docs/dataset_format.md): the enum must not change them."""
    assert [r.value for r in LabelReason] == [
        "ok", "off_object", "too_wide", "collision", "table", "not_antipodal", "two_objects",
        "wrong_angle", "too_thin", "tip_contact", "marginal"]
    g = box_labels[2].objects[0].negative_grasps[0]
    d = g.to_dict()
    assert type(d["reason"]) is str and d["reason"] == g.reason
    assert json.loads(json.dumps(d))["reason"] == str(g.reason)
    back = Grasp3D.from_dict(json.loads(json.dumps(d)))
    assert back.reason is LabelReason(d["reason"]) and np.array_equal(back.X_WG, g.X_WG)
    assert Grasp3D.from_dict({k: v for k, v in d.items() if k != "reason"}).reason is LabelReason.OK


def test_suppress_near_duplicates_needs_both_near_and_parallel():
    def cand(q, xy, yaw_deg):
        a = math.radians(yaw_deg)
        return (q, grasp_frame(np.array([*xy, 0.0]), np.array([math.cos(a), math.sin(a), 0.0])))

    best = cand(0.9, (0.0, 0.0), 0.0)
    near_parallel = cand(0.8, (0.005, 0.0), 10.0)
    near_flipped = cand(0.7, (0.0, 0.005), 175.0)     # same axis modulo 180 degrees
    near_crossing = cand(0.6, (0.005, 0.0), 60.0)
    far_parallel = cand(0.5, (0.05, 0.0), 0.0)
    kept = suppress_near_duplicates([far_parallel, near_crossing, near_flipped, near_parallel, best],
                                    0.012, 20.0, 10)
    assert kept == [best, near_crossing, far_parallel]
    assert suppress_near_duplicates([best, far_parallel], 0.012, 20.0, 1) == [best]


@pytest.mark.slow
def test_free_floating_gripper_holds_positives_and_drops_negatives(box_labels):
    spec, X, labels = box_labels
    ol = labels.objects[0]
    for g in ol.grasps[:2]:
        r = simulate_grasp([(spec, X)], g)
        assert r.held, r
        assert r.final_opening_m == pytest.approx(0.05, abs=0.006)
    negs = [g for g in ol.negative_grasps if g.reason in (LabelReason.WRONG_ANGLE, LabelReason.OFF_OBJECT)][:2]
    assert negs
    for g in negs:
        assert not simulate_grasp([(spec, X)], g).held


def test_flat_glasses_have_positives_at_the_arms_tip_clearance():
    """Lying flat the glasses are 7 mm tall (rims) / 13.5 mm (temples): with the finger tips at the
    back-projection's clearance above the table (3 mm) the rims are graspable from outside; at 5 mm
    the contact patch sat on the tips and nearly every placement had no positive."""
    from planning.backprojection import BackprojectionParams
    from station.objects import household_object

    assert LabellerParams().tip_clearance_m == pytest.approx(BackprojectionParams().tip_clearance_m)
    spec = household_object("glasses")
    X = np.eye(4)
    X[:3, 3] = [0.55, 0.0, -spec.visual_mesh.bounds[0, 2]]
    labels = label_objects_3d([(spec, X)], WSG50, np.random.default_rng(0))
    grasps = labels.objects[0].grasps
    assert len(grasps) >= 5
    for g in grasps:  # the tips stay above the table by the clearance
        assert g.X_WG[2, 3] - WSG50.tip_depth_m >= LabellerParams().tip_clearance_m - 1e-9


def test_contact_just_above_the_tips_is_neither_positive_nor_negative():
    """A 5.5 mm flat bar: with the tips at the 3 mm clearance some contact patches are centred
    under 1.5 mm above them, where a part can be pushed out below the fingers (the household
    scissors' lower blade: 17 of 25 such positives lifted). Those grasps are `marginal`: neither
    positives nor negatives. An 8 mm bar's patches sit higher: its labels are unchanged."""
    def labels(h, sure_m):
        spec, X = _box((0.10, 0.02, h))
        return label_objects_3d([(spec, X)], WSG50, np.random.default_rng(0),
                                params=LabellerParams(sure_contact_above_tip_m=sure_m)).objects[0]

    sure = LabellerParams().sure_contact_above_tip_m
    new, old = labels(0.0055, sure), labels(0.0055, 0.0)
    assert new.rejections.get(LabelReason.MARGINAL, 0) > 0
    assert len(new.grasps) < len(old.grasps)
    assert all(g.reason != LabelReason.MARGINAL for g in new.negative_grasps)
    assert len(new.negative_grasps) < len(old.negative_grasps)   # what was positive is no negative
    new, old = labels(0.008, sure), labels(0.008, 0.0)
    assert [g.X_WG.tolist() for g in new.grasps] == [g.X_WG.tolist() for g in old.grasps]


def test_collision_negatives_also_fail_opened_to_the_full_extent():
    """The planner opens to the object's scanned extent, so a `collision` negative must also fail
    opened to the object's full extent in the finger band: on the flat household scissors 3-4 of
    about 30 per placement passed that way before this rule."""
    from station.labels.labelling import _widened
    from station.objects import household_object

    spec = household_object("scissors")
    X = np.eye(4)
    X[:3, 3] = [0.55, 0.0, -spec.visual_mesh.bounds[0, 2]]
    params = LabellerParams()
    checked = 0
    for seed in (0, 1):
        labels = label_objects_3d([(spec, X)], WSG50, np.random.default_rng(seed), params=params)
        scene = AntipodalScene([(spec, X)], WSG50, 0.0, params, np.random.default_rng(seed))
        for g in labels.objects[0].negative_grasps:
            wide = _widened(scene, 0, g.X_WG, params) if g.reason == LabelReason.COLLISION else None
            if wide is None:
                continue
            reason = scene.evaluate(0, *wide, params.negative_graze_m)[0]
            assert reason not in (LabelReason.OK, LabelReason.MARGINAL)
            checked += 1
    assert checked >= 20


def _rotated_about(g, c_px, deg):
    """``g`` turned by ``deg`` about the image point ``c_px`` (a top-down camera: a turn of the
    scene about the vertical through it)."""
    from perception.grasp import Grasp

    a = math.radians(deg)
    d = np.subtract(g.center_px, c_px)
    rc = (c_px[0] + math.cos(a) * d[0] - math.sin(a) * d[1], c_px[1] + math.sin(a) * d[0] + math.cos(a) * d[1])
    return Grasp(rc, g.angle_deg + deg, g.opening_px, g.jaw_px, 1.0)


def test_a_rim_grasp_between_sparse_labels_matches_a_positive_at_full_resolution():
    """The household bowl keeps 16-23 positives round its rim, so a rim grasp between two of them
    matches none (the pick judge's "not detected" that lifted). The labeller at full resolution
    has a positive there; the same grasp turned across the rim, or moved into the bowl, has none."""
    from perception.grasp import Grasp, matches_any
    from station.labels.matching import matching_positive
    from station.objects import household_object

    spec = household_object("bowl")
    X = np.eye(4)
    X[:3, 3] = [0.0, 0.0, -spec.visual_mesh.bounds[0, 2]]
    params = LabellerParams.for_positives()
    positives = label_objects([(spec, X)], INTR, _camera(), rng=np.random.default_rng(3),
                              params=params).objects[0].positives
    c_px = tuple(INTR.project(np.array([[0.0, 0.0, CAM_H]]))[0])   # the bowl's axis in the image
    between = next(q for g in positives for deg in range(4, 360, 4)
                   if not matches_any(q := _rotated_about(g, c_px, deg), positives))

    def match(g):
        return matching_positive([(spec, X)], spec.object_id, g, INTR, _camera(), WSG50, seed=3,
                                 params=params)

    found = match(between)
    assert found is not None and is_correct(between, found) and found.object_id == spec.object_id
    assert match(Grasp(between.center_px, between.angle_deg + 90, between.opening_px,
                       between.jaw_px)) is None
    assert match(Grasp(c_px, between.angle_deg, between.opening_px, between.jaw_px)) is None
