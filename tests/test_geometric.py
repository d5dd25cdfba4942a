"""The geometric (antipodal point-cloud) grasp source on synthetic pinhole depth images. No Drake."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.camera import CameraIntrinsics, look_at
from perception.grasp import Grasp
from planning.backprojection import backproject_grasp
from planning.geometric import GeometricGraspSource
from planning.grasp_source import GraspSource, Observation
from planning.gripper import WSG50

INTR = CameraIntrinsics()
TABLE_Z = 0.0


def render(X_WC, boxes=(), cylinders=(), rings=(), intr=INTR, table_z=TABLE_Z) -> np.ndarray:
    """Exact pinhole depth (along the optical axis) of a table plane, axis-aligned boxes
    (xmin, xmax, ymin, ymax, height), cylinders lying along y (x0, radius, ymin, ymax) and upright
    rings (x0, y0, r_in, r_out, height), e.g. a tape roll."""
    vv, uu = np.mgrid[0:intr.height, 0:intr.width].astype(float)
    d = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu)], -1)
    d = d @ X_WC[:3, :3].T                 # camera-z component 1: t is the depth
    o = X_WC[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (table_z - o[2]) / d[..., 2]
        t = np.where(t > 0, t, np.inf)
        for (x0, x1, y0, y1, h) in boxes:
            lo, hi = np.array([x0, y0, table_z]), np.array([x1, y1, table_z + h])
            t0 = (lo - o) / d
            t1 = (hi - o) / d
            tn = np.nanmax(np.minimum(t0, t1), axis=-1)
            tf = np.nanmin(np.maximum(t0, t1), axis=-1)
            hit = (tn <= tf) & (tn > 0)
            t = np.where(hit & (tn < t), tn, t)
        for (xc, r, y0, y1) in cylinders:
            zc = table_z + r
            dx, dz = d[..., 0], d[..., 2]
            ox, oz = o[0] - xc, o[2] - zc
            A = dx * dx + dz * dz
            B = 2 * (ox * dx + oz * dz)
            C = ox * ox + oz * oz - r * r
            disc = B * B - 4 * A * C
            s = (-B - np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * A)
            y = o[1] + s * d[..., 1]
            hit = (disc >= 0) & (s > 0) & (y >= y0) & (y <= y1)
            t = np.where(hit & (s < t), s, t)
        for (xc, yc, ri, ro, h) in rings:
            dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
            ox, oy = o[0] - xc, o[1] - yc
            s = (table_z + h - o[2]) / dz                      # the top annulus
            rr = np.hypot(ox + s * dx, oy + s * dy)
            t = np.where((s > 0) & (rr >= ri) & (rr <= ro) & (s < t), s, t)
            A = dx * dx + dy * dy
            B = 2 * (ox * dx + oy * dy)
            for r, root in ((ro, -1.0), (ri, 1.0)):            # outer wall near side, inner far side
                disc = B * B - 4 * A * (ox * ox + oy * oy - r * r)
                s = (-B + root * np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * A)
                zz = o[2] + s * dz
                hit = (disc >= 0) & (s > 0) & (zz >= table_z) & (zz <= table_z + h)
                t = np.where(hit & (s < t), s, t)
    return t


def obs(depth, X_WC) -> Observation:
    return Observation(rgb=np.zeros((*depth.shape, 3), np.uint8), depth_m=depth, intrinsics=INTR,
                       X_WC=X_WC)


TOP = look_at([0.5, 0.0, 0.9], [0.5, 0.0, 0.0])
TILTED = look_at([0.25, -0.35, 0.75], [0.52, 0.02, 0.0], image_up=(0.0, 0.0, -1.0))
# 4 cm (x) x 8 cm (y) x 6 cm box: both sides fit the 110 mm stroke, the short side is better.
BOX = (0.48, 0.52, -0.04, 0.04, 0.06)


def world_grasp(g: Grasp, depth, X_WC):
    """The planner's view of an image grasp: its top-down pose and opening."""
    return backproject_grasp(g, depth, INTR, X_WC, table_z=TABLE_Z)


@pytest.mark.parametrize("X_WC", [TOP, TILTED], ids=["top", "tilted"])
def test_box_grasps_go_across_the_short_side_within_the_footprint(X_WC):
    depth = render(X_WC, boxes=[BOX])
    gs = GeometricGraspSource(WSG50, num_samples=200, seed=0).grasps(obs(depth, X_WC))
    assert len(gs) >= 3
    assert all(isinstance(g, Grasp) for g in gs)
    scores = [g.score for g in gs]
    assert scores == sorted(scores, reverse=True)
    assert all(0.0 <= s <= 1.0 for s in scores)
    x0, x1, y0, y1, h = BOX
    for g in gs[:5]:
        gp = world_grasp(g, depth, X_WC)
        ax = gp.closing_axis_W
        assert abs(ax[0]) > math.cos(math.radians(20)), (g, ax)      # closes along x (4 cm side)
        px, py, pz = gp.position
        assert x0 - 0.005 <= px <= x1 + 0.005 and y0 + 0.005 <= py <= y1 - 0.005, gp.position
        assert gp.on_object and abs(gp.surface_z_m - h) < 0.004
        assert 0.04 < gp.opening_m <= WSG50.max_opening_m             # the fingers clear the box
        assert pz - WSG50.tip_depth_m > TABLE_Z                       # tips above the table
    # Every returned grasp sits on the box.
    for g in gs:
        gp = world_grasp(g, depth, X_WC)
        assert x0 - 0.01 <= gp.position[0] <= x1 + 0.01 and y0 - 0.01 <= gp.position[1] <= y1 + 0.01


def test_lying_cylinder_is_grasped_across_its_axis():
    xc, r = 0.5, 0.025
    depth = render(TOP, cylinders=[(xc, r, -0.07, 0.07)])
    gs = GeometricGraspSource(WSG50, seed=0).grasps(obs(depth, TOP))
    assert gs
    for g in gs[:5]:
        gp = world_grasp(g, depth, TOP)
        assert abs(gp.closing_axis_W[0]) > math.cos(math.radians(20))  # across the axis (along x)
        assert abs(gp.position[0] - xc) < 0.006                         # centred on the axis
        assert abs(gp.position[1]) < 0.07
        assert gp.opening_m > 2 * r


def test_ring_wider_than_the_stroke_is_grasped_by_its_wall():
    # A tape-roll-like ring: 11 cm across (over the 110 mm stroke), 2 cm wall, 3 cm high.
    xc, yc, ri, ro, h = 0.55, 0.0, 0.035, 0.055, 0.03
    X_WC = look_at([0.55, 0.0, 0.8], [0.55, 0.0, 0.0], image_up=(1.0, 0.0, 0.0))   # the station's camera
    depth = render(X_WC, rings=[(xc, yc, ri, ro, h)])
    gs = GeometricGraspSource(WSG50, seed=0).grasps(obs(depth, X_WC))
    assert len(gs) >= 3
    for g in gs[:5]:
        gp = backproject_grasp(g, depth, INTR, X_WC, table_z=TABLE_Z)
        radial = gp.position[:2] - [xc, yc]
        r = np.linalg.norm(radial)
        assert ri - 0.003 < r < ro + 0.003, r                           # on the wall
        assert abs(radial @ gp.closing_axis_W[:2]) / r > math.cos(math.radians(25))  # radial
        assert gp.opening_m < 0.08


def test_two_objects_are_not_grasped_together():
    boxes = [(0.40, 0.44, -0.05, 0.05, 0.05), (0.47, 0.51, -0.05, 0.05, 0.05)]  # 3 cm apart
    depth = render(TOP, boxes=boxes)
    gs = GeometricGraspSource(WSG50, seed=0).grasps(obs(depth, TOP))
    assert gs
    for g in gs:
        gp = world_grasp(g, depth, TOP)
        # each grasp is on one box, closing across it (not spanning the 3 cm gap)
        on = [b for b in boxes if b[0] - 0.01 <= gp.position[0] <= b[1] + 0.01]
        assert len(on) == 1, gp.position
        assert abs(gp.closing_axis_W[0]) > math.cos(math.radians(25))


def test_object_wider_than_the_stroke_gives_no_grasp_across_it():
    # 12 cm x 14 cm: neither side fits the 110 mm stroke.
    depth = render(TOP, boxes=[(0.44, 0.56, -0.07, 0.07, 0.04)])
    assert GeometricGraspSource(WSG50, seed=0).grasps(obs(depth, TOP)) == []


@pytest.mark.parametrize("X_WC", [TOP, TILTED], ids=["top", "tilted"])
def test_empty_table_gives_no_grasp(X_WC):
    src = GeometricGraspSource(WSG50, seed=0)
    assert src.grasps(obs(render(X_WC), X_WC)) == []


@pytest.mark.parametrize("fill", [np.nan, 0.0, np.inf])
def test_no_depth_at_all_gives_no_grasp(fill):
    depth = np.full((INTR.height, INTR.width), fill)
    assert GeometricGraspSource(WSG50, seed=0).grasps(obs(depth, TOP)) == []


def test_deterministic_for_a_seed():
    depth = render(TILTED, boxes=[BOX], cylinders=[(0.62, 0.02, -0.06, 0.06)])
    a = GeometricGraspSource(WSG50, num_samples=150, seed=3).grasps(obs(depth, TILTED))
    b = GeometricGraspSource(WSG50, num_samples=150, seed=3).grasps(obs(depth, TILTED))
    src = GeometricGraspSource(WSG50, num_samples=150, seed=3)
    c1, c2 = src.grasps(obs(depth, TILTED)), src.grasps(obs(depth, TILTED))
    assert a and [g.to_dict() for g in a] == [g.to_dict() for g in b]
    assert [g.to_dict() for g in c1] == [g.to_dict() for g in c2] == [g.to_dict() for g in a]


def test_missing_and_nan_depth_pixels_are_handled():
    depth = render(TOP, boxes=[BOX])
    rng = np.random.default_rng(0)
    holes = rng.random(depth.shape)
    depth[holes < 0.10] = np.nan
    depth[(holes >= 0.10) & (holes < 0.15)] = 0.0
    depth[(holes >= 0.15) & (holes < 0.17)] = np.inf
    depth[200:215, 300:340] = np.nan                      # a missing patch on the box top
    gs = GeometricGraspSource(WSG50, seed=0).grasps(obs(depth[..., None], TOP))  # H x W x 1 too
    assert len(gs) >= 3
    x0, x1, y0, y1, _ = BOX
    for g in gs[:5]:
        with np.errstate(invalid="ignore"):      # the planner's own read of the holed image
            gp = world_grasp(g, depth, TOP)
        assert abs(gp.closing_axis_W[0]) > math.cos(math.radians(20))
        assert x0 - 0.005 <= gp.position[0] <= x1 + 0.005 and y0 <= gp.position[1] <= y1


def test_estimates_a_raised_table_itself():
    # Table at 0.1 m, box on it; the source is told nothing about the table.
    z = 0.1
    box = (0.48, 0.52, -0.04, 0.04, 0.06)
    depth = render(TOP, boxes=[box], table_z=z)
    gs = GeometricGraspSource(WSG50, seed=0).grasps(obs(depth, TOP))
    assert gs
    gp = backproject_grasp(gs[0], depth, INTR, TOP, table_z=z)
    assert abs(gp.closing_axis_W[0]) > math.cos(math.radians(20))
    assert gp.position[2] - WSG50.tip_depth_m > z


def test_built_by_name_as_a_grasp_source():
    from station.loop.sources import make_source

    src = make_source("geometric", seed=1, gripper=WSG50, table_z=0.0)
    assert isinstance(src, GeometricGraspSource) and isinstance(src, GraspSource)
    assert src.name == "geometric" and src.seed == 1
