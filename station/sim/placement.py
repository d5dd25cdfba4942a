"""Seeded object placement, physical settling, and RGB-D capture of a station.

Typical use::

    station = build_station(config, objects)
    scene = new_scene(station, seed=3)          # place (seeded) + settle, returns simulator/context
    # a diagram around the station: start_scene(station, diagram, diagram.CreateDefaultContext(), 3)
    cap = capture(station, scene.context)       # rgb, depth_m, label (object ids), poses, camera

Placement is fully determined by the seed: each object keeps its modelled resting orientation
(z up) with a random yaw, and is put at a random spot in the workspace square whose footprint
circle does not overlap earlier objects; it starts ``drop_height_m`` above the table and the
scene is simulated until every object is at rest (or ``settle_max_time_s`` passes). When an
object rolls away while settling (off the table, or ``ROLLED_AWAY_M`` out of the workspace), all
are placed again from another draw of the same seed, up to ``MAX_PLACEMENTS``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from perception.camera import CameraIntrinsics, depth_to_mm
from station.sim.builder import Station, fix_default_inputs

# An object that settles this far outside the workspace square (or below the table) rolled away:
# a scanned tennis ball dropped on the others rolled 1 m, off the table (no rolling resistance).
ROLLED_AWAY_M = 0.10
MAX_PLACEMENTS = 5                         # placements drawn for one seed before giving up


@dataclass
class SettleReport:
    settled: bool
    sim_time_s: float
    wall_s: float
    max_speed: float                      # m/s (pose change over the last chunk) of the fastest object
    off_table: list[int] = field(default_factory=list)  # object ids that fell off or rolled away
    placements: int = 1                   # placements drawn (start_scene: again after one rolled away)


@dataclass
class SceneState:
    simulator: Simulator
    context: object                       # the diagram (root) context
    seed: int
    initial_poses: dict[int, np.ndarray]
    report: SettleReport | None


@dataclass
class Capture:
    rgb: np.ndarray                       # uint8 (H, W, 3)
    depth_m: np.ndarray                   # float32 (H, W), metres along the optical axis, NaN = missing
    label: np.ndarray                     # int32 (H, W): object_id, 0 = table / robot / background
    intrinsics: CameraIntrinsics
    X_WC: np.ndarray                      # 4x4
    object_poses: dict[int, np.ndarray]   # object_id -> X_WO 4x4
    object_names: dict[int, str] = field(default_factory=dict)
    time_s: float = 0.0

    def depth_mm_uint16(self) -> np.ndarray:
        """uint16 millimetres, 0 = missing (the dataset's depth PNG format)."""
        return depth_to_mm(self.depth_m)

    def to_json(self) -> dict:
        return {
            "intrinsics": self.intrinsics.to_dict(),
            "X_WC": self.X_WC.tolist(),
            "depth_scale_m": 0.001,
            "time_s": self.time_s,
            "objects": [{"object_id": int(k), "name": self.object_names.get(k, ""),
                         "X_WO": v.tolist()} for k, v in sorted(self.object_poses.items())],
        }


# ---------------------------------------------------------------------- placement

def _hull_2d(points_xy: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    try:
        return points_xy[ConvexHull(points_xy).vertices]
    except Exception:  # noqa: BLE001 - degenerate (flat / tiny) footprints: use the bounding box
        lo, hi = points_xy.min(0), points_xy.max(0)
        return np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])


def _separation(a: np.ndarray, b: np.ndarray) -> float:
    """Signed separating distance of two convex polygons (>0: apart by at least this; <0: overlap)."""
    best = -np.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        norms = np.linalg.norm(normals, axis=1)
        normals = normals[norms > 1e-12] / norms[norms > 1e-12, None]
        pa, pb = a @ normals.T, b @ normals.T
        gap = np.maximum(pb.min(0) - pa.max(0), pa.min(0) - pb.max(0))
        best = max(best, float(gap.max()))
    return best


def sample_placement(station: Station, seed: int, gap_m: float = 0.01,
                     max_tries: int = 400, attempt: int = 0) -> dict[int, np.ndarray]:
    """Seeded, non-overlapping initial poses {object_id: X_WO 4x4} (pure: touches no context).

    Each object keeps its modelled resting orientation with a random yaw; its footprint (convex
    hull of its points projected on the table) must lie inside the workspace square and be at
    least ``gap_m`` from every earlier footprint. If no such spot is found in ``max_tries``, the
    freest spot is used and the object is dropped from above the others (it settles on them).
    ``attempt`` > 0 draws another placement for the same seed (start_scene's retries)."""
    cfg = station.config
    rng = np.random.default_rng(int(seed) if attempt == 0 else [int(seed), int(attempt)])
    cx, cy = cfg.scene.workspace_center
    half = cfg.scene.workspace_size_m / 2
    placed: list[tuple[np.ndarray, float]] = []  # (footprint polygon in W, top z)
    poses = {}
    for obj in station.objects:
        yaw = rng.uniform(-np.pi, np.pi)
        R = RotationMatrix.MakeZRotation(yaw).matrix()
        pts = obj.points_B @ R.T
        foot = _hull_2d(pts[:, :2])
        lo, hi = foot.min(0), foot.max(0)
        # body-origin ranges that keep the footprint inside the square (centre if it cannot fit)
        xr = (cx - half - lo[0], cx + half - hi[0])
        yr = (cy - half - lo[1], cy + half - hi[1])
        xr = xr if xr[0] <= xr[1] else (cx - (lo[0] + hi[0]) / 2,) * 2
        yr = yr if yr[0] <= yr[1] else (cy - (lo[1] + hi[1]) / 2,) * 2
        best, best_clear = None, -np.inf
        for _ in range(max_tries):
            c = np.array([rng.uniform(*xr), rng.uniform(*yr)])
            clear = min((_separation(foot + c, other) for other, _ in placed), default=np.inf)
            if clear > best_clear:
                best, best_clear = c, clear
            if clear >= gap_m:
                break
        c = best
        z_base = 0.0
        if best_clear < gap_m:                      # crowded: drop it from above the others
            z_base = max(top for _, top in placed) + 0.005
        z = z_base - pts[:, 2].min() + cfg.scene.drop_height_m
        X = np.eye(4)
        X[:3, :3] = R
        X[:3, 3] = [c[0], c[1], z]
        placed.append((foot + c, z + pts[:, 2].max()))
        poses[obj.object_id] = X
    return poses


def set_object_poses(station: Station, context, poses: dict[int, np.ndarray]) -> None:
    """Set free-body poses (and zero velocities) of objects in a diagram context."""
    plant = station.plant
    pc = station.plant_context(context)
    for obj in station.objects:
        if obj.object_id in poses:
            plant.SetFreeBodyPose(pc, obj.body, RigidTransform(np.asarray(poses[obj.object_id])))
            plant.SetFreeBodySpatialVelocity(pc, obj.body, _zero_velocity())


def _zero_velocity():
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))


def object_speeds(station: Station, context) -> np.ndarray:
    """Instantaneous speed of each object: |v| + 0.1 m x |w|."""
    plant = station.plant
    pc = station.plant_context(context)
    out = []
    for obj in station.objects:
        V = plant.EvalBodySpatialVelocityInWorld(pc, obj.body)
        out.append(np.linalg.norm(V.translational()) + 0.1 * np.linalg.norm(V.rotational()))
    return np.asarray(out)


def _pose_motion(a: dict, b: dict) -> float:
    """Largest motion between two pose sets: |dp| + 0.1 m x rotation angle (m)."""
    worst = 0.0
    for k in a:
        dp = np.linalg.norm(a[k][:3, 3] - b[k][:3, 3])
        c = (np.trace(a[k][:3, :3].T @ b[k][:3, :3]) - 1) / 2
        worst = max(worst, dp + 0.1 * float(np.arccos(np.clip(c, -1, 1))))
    return worst


def settle(station: Station, simulator: Simulator, max_time_s: float | None = None,
           speed_tol: float | None = None, chunk_s: float = 0.05) -> SettleReport:
    """Simulate until every object is at rest, at most ``max_time_s``.

    At rest = for three consecutive ``chunk_s`` chunks, no object moved faster on average than
    ``speed_tol`` (pose change per chunk / chunk_s). Averaging over a chunk ignores the sub-mm
    contact jitter of point contact, which instantaneous velocities would see."""
    cfg = station.config
    max_time_s = cfg.scene.settle_max_time_s if max_time_s is None else max_time_s
    speed_tol = cfg.scene.settle_speed_tol if speed_tol is None else speed_tol
    context = simulator.get_mutable_context()
    t0, w0 = context.get_time(), time.perf_counter()
    calm, speed = 0, 0.0
    prev = object_poses(station, context)
    while context.get_time() - t0 < max_time_s - 1e-9:
        simulator.AdvanceTo(context.get_time() + chunk_s)
        now = object_poses(station, context)
        speed = _pose_motion(prev, now) / chunk_s
        prev = now
        calm = calm + 1 if speed < speed_tol else 0
        if calm >= 3 and context.get_time() - t0 >= 0.3:
            break
    pc = station.plant_context(context)
    cx, cy = cfg.scene.workspace_center
    reach = cfg.scene.workspace_size_m / 2 + ROLLED_AWAY_M
    off = []
    for o in station.objects:
        p = station.plant.EvalBodyPoseInWorld(pc, o.body).translation()
        if p[2] < -0.02 or max(abs(p[0] - cx), abs(p[1] - cy)) > reach:
            off.append(o.object_id)
    return SettleReport(settled=calm >= 3, sim_time_s=context.get_time() - t0,
                        wall_s=time.perf_counter() - w0, max_speed=speed, off_table=off)


def start_scene(station: Station, diagram, context, seed: int | None, realtime_rate: float | None = None,
                poses: dict[int, np.ndarray] | None = None, settle_scene: bool = True) -> SceneState:
    """Start a scene in a fresh ``context`` of ``diagram`` (the station's own diagram, or one that
    contains it): objects placed by ``seed`` (or at ``poses``), a Simulator (paced at
    ``realtime_rate`` if given), initialized and settled. Every way a scene starts goes through
    here, so the same seed gives the same scene in every diagram."""
    drawn = poses is None
    start = context.Clone() if drawn and settle_scene else None
    attempt = 0
    while True:
        poses = sample_placement(station, seed, attempt=attempt) if drawn else poses
        set_object_poses(station, context, poses)
        simulator = Simulator(diagram, context)
        if realtime_rate:
            simulator.set_target_realtime_rate(realtime_rate)
        simulator.Initialize()
        report = settle(station, simulator) if settle_scene else None
        attempt += 1
        if start is None or not report.off_table or attempt == MAX_PLACEMENTS:
            break
        context.SetTimeStateAndParametersFrom(start)     # a ball rolled off: place them again
    if report is not None:
        report.placements = attempt
    return SceneState(simulator=simulator, context=context, seed=None if seed is None else int(seed),
                      initial_poses=poses, report=report)


def new_scene(station: Station, seed: int | None = None, settle_scene: bool = True,
              context=None) -> SceneState:
    """Create a context, fix the robot's inputs at home, place objects by ``seed``, settle."""
    seed = station.config.scene.seed if seed is None else int(seed)
    if context is None:
        context = station.diagram.CreateDefaultContext()
    fix_default_inputs(station, context)
    return start_scene(station, station.diagram, context, seed, settle_scene=settle_scene)


# ---------------------------------------------------------------------- capture

def object_poses(station: Station, context) -> dict[int, np.ndarray]:
    pc = station.plant_context(context)
    return {o.object_id: station.plant.EvalBodyPoseInWorld(pc, o.body).GetAsMatrix4()
            for o in station.objects}


def label_to_object_ids(station: Station, label_raw: np.ndarray) -> np.ndarray:
    """Map a raw RenderLabel image (body indices) to object ids (0 elsewhere)."""
    return map_labels(label_raw, station.label_to_object_id())


def map_labels(label_raw: np.ndarray, body_to_object: dict[int, int]) -> np.ndarray:
    """Renderer labels (body indices) -> object ids by ``body_to_object``; 0 elsewhere."""
    raw = label_raw.astype(np.int64)
    out = np.zeros(raw.shape, np.int32)
    for body_index, oid in body_to_object.items():
        out[raw == body_index] = oid
    return out


def capture(station: Station, context) -> Capture:
    """Render RGB, depth and labels at the context's state, with the camera and object poses."""
    d = station.diagram
    context = station.station_context(context)
    camera = station.config.detector_camera
    rgba = d.GetOutputPort(f"{camera}.rgb_image").Eval(context).data
    depth = d.GetOutputPort(f"{camera}.depth_image").Eval(context).data[..., 0].astype(np.float32)
    label_raw = d.GetOutputPort(f"{camera}.label_image").Eval(context).data[..., 0]
    depth = depth.copy()
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return Capture(rgb=np.ascontiguousarray(rgba[..., :3]).copy(), depth_m=depth,
                   label=label_to_object_ids(station, label_raw),
                   intrinsics=station.config.intrinsics, X_WC=station.X_WC.copy(),
                   object_poses=object_poses(station, context),
                   object_names={o.object_id: o.name for o in station.objects},
                   time_s=context.get_time())
