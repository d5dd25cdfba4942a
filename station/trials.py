"""Pick trials: the paper's physical-grasping protocol in simulation (``grasp-station pick``).

One trial: reset the station (fresh context, the object placed by the trial's seed, settled), capture
RGB-D, get ranked image grasps from a grasp source, order them by the selection policy, back-project
and plan the first reachable one, execute it in the simulator and judge it.

Judging (ground truth is used only here and by the oracle source):

* success: after the hold, the object's lowest point is >= 10 cm above the table and the object
  overlaps the gap between the finger pads (with the fingers not fully closed);
* ``collision``: the object was pushed (> 2 cm or > 20 deg) before the fingers closed;
* ``missed``: the object never left the table (below 2 cm at the end of the lift);
* ``slipped``: it was lifted but is not held / high enough after the hold;
* ``no_grasp``: the source returned nothing; ``unreachable``: no candidate could be planned;
* ``timeout``: the trial ran past its wall-clock limit; ``error``: an exception (its text is kept).

"Detected" (the paper's vision column): the executed image grasp matches a ground-truth rectangle
of the object under its centre (perception.grasp.is_correct: Jaccard > 0.25, angle < 30 deg).

Protocol: each object alone on the table, ``--trials`` placements each; trial ``k`` of object
``o`` uses the seed ``SeedSequence([seed, object_id, k])``, so results do not depend on the order
or the process a trial runs in (``--workers``).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field

import numpy as np

from perception.grasp import Grasp, is_correct
from perception.reporting import print_table, write_json
from planning.gripper import WSG50

REASONS = ("success", "no_grasp", "unreachable", "missed", "slipped", "collision", "timeout", "error")
LIFT_TARGET_M = 0.10
TABLE_Z = 0.0


def trial_seed(seed: int, object_id: int, trial: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(object_id), int(trial)]).generate_state(1)[0])


@dataclass
class TrialResult:
    object_name: str
    object_id: int
    trial: int
    seed: int
    policy: str
    source: str
    success: bool = False
    reason: str = "error"
    detected: bool | None = None
    message: str = ""
    n_grasps: int = 0
    candidate_index: int | None = None
    attempts: list = field(default_factory=list)
    grasp: dict | None = None
    grasp_pose: dict | None = None
    plan: dict | None = None
    lift_height_m: float | None = None
    final_opening_m: float | None = None
    displacement_before_close_m: float | None = None
    timing: dict = field(default_factory=dict)  # ms: settle, capture, label, detect, plan; s: sim, wall

    def to_dict(self) -> dict:
        return asdict(self)


# ---------------------------------------------------------------------- the pick environment
class PickEnvironment:
    """One station (fixed object set) with trajectory sources on the arm and gripper inputs.

    Reused across trials: every trial starts from a fresh default context.
    """

    def __init__(self, config=None, objects=None, meshcat=None, motion_params=None,
                 backprojection_params=None):
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
        from pydrake.trajectories import PiecewisePolynomial

        from planning.motion import ArmModel, MotionParams, MotionPlanner
        from station.builder import build_station
        from station.config import StationConfig

        t0 = time.perf_counter()
        self.config = config or StationConfig()
        self.station = build_station(self.config, objects, meshcat)
        self.home_q = np.asarray(self.config.iiwa_home_q, dtype=float)
        b = DiagramBuilder()
        sd = b.AddSystem(self.station.diagram)
        self._hold_q = PiecewisePolynomial(self.home_q[:, None])
        self._hold_w = PiecewisePolynomial(np.array([[self.config.wsg_home_opening_m]]))
        self.iiwa_source = b.AddSystem(TrajectorySource(self._hold_q))
        self.iiwa_source.set_name("iiwa_plan")
        self.wsg_source = b.AddSystem(TrajectorySource(self._hold_w))
        self.wsg_source.set_name("wsg_plan")
        force = b.AddSystem(ConstantVectorSource([self.config.wsg_force_limit_n]))
        b.Connect(self.iiwa_source.get_output_port(), sd.GetInputPort("iiwa.position"))
        b.Connect(self.wsg_source.get_output_port(), sd.GetInputPort("wsg.position"))
        b.Connect(force.get_output_port(), sd.GetInputPort("wsg.force_limit"))
        self.diagram = b.Build()
        self.planner = MotionPlanner(ArmModel(nominal_q=self.home_q), motion_params or MotionParams())
        from planning.backprojection import BackprojectionParams

        self.backprojection_params = backprojection_params or BackprojectionParams()
        self.meshcat = meshcat
        self.build_s = time.perf_counter() - t0

    def station_context(self, root):
        return self.station.diagram.GetMyContextFromRoot(root)

    def reset(self, seed: int):
        """Fresh context, hold at home, place by ``seed``, settle. Returns (simulator, root context)."""
        from pydrake.systems.analysis import Simulator

        from station import placement

        self.iiwa_source.UpdateTrajectory(self._hold_q)
        self.wsg_source.UpdateTrajectory(self._hold_w)
        context = self.diagram.CreateDefaultContext()
        poses = placement.sample_placement(self.station, seed)
        placement.set_object_poses(self.station, context, poses)
        simulator = Simulator(self.diagram, context)
        if self.meshcat is not None:
            simulator.set_target_realtime_rate(1.0)
        simulator.Initialize()
        report = placement.settle(self.station, simulator)
        return simulator, context, report

    def execute(self, plan, t0: float) -> None:
        self.iiwa_source.UpdateTrajectory(plan.iiwa_trajectory(t0))
        self.wsg_source.UpdateTrajectory(plan.wsg_trajectory(t0, self.config.wsg_home_opening_m))

    # ---- ground truth, for judging ------------------------------------------------------------
    def object_state(self, context, obj):
        """(X_WO 4x4, lowest point z, object hull points in the grasp frame G)."""
        plant = self.station.plant
        pc = self.station.plant_context(context)
        X_WO = plant.EvalBodyPoseInWorld(pc, obj.body).GetAsMatrix4()
        p_W = obj.points_B @ X_WO[:3, :3].T + X_WO[:3, 3]
        X_WG = self.station.grasp_frame().CalcPoseInWorld(pc).GetAsMatrix4()
        p_G = (p_W - X_WG[:3, 3]) @ X_WG[:3, :3]
        return X_WO, float(p_W[:, 2].min()), p_G

    def finger_opening(self, context) -> float:
        q = self.station.plant.GetPositions(self.station.plant_context(context), self.station.wsg)
        return float(q[1] - q[0])


def between_fingers(p_G: np.ndarray, opening_m: float, gripper) -> bool:
    """Does the object's bounding box in G overlap the gap between the two pads?"""
    lo, hi = p_G.min(axis=0), p_G.max(axis=0)
    gap_lo = np.array([-opening_m / 2, -gripper.finger_width_m / 2, gripper.palm_face_z_m])
    gap_hi = np.array([opening_m / 2, gripper.finger_width_m / 2, gripper.tip_depth_m])
    return bool(np.all(hi >= gap_lo) and np.all(lo <= gap_hi)) and opening_m > 0.002


def _angle_between(R1: np.ndarray, R2: np.ndarray) -> float:
    c = (np.trace(R1.T @ R2) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def record_failure(res: TrialResult, e: Exception) -> None:
    """A trial that raised: ``timeout`` for TimeoutError, else ``error`` with the traceback."""
    if isinstance(e, TimeoutError):
        res.reason, res.message = "timeout", str(e)
    else:
        res.reason = "error"
        res.message = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=4)}"


def judge_pick(env, context, obj, plan, advance, res: TrialResult) -> None:
    """Play a pick out to its end and judge it (the one judge of open- and closed-loop trials).

    ``advance(t_rel)`` runs the simulator to ``t_rel`` seconds after the plan's start. Fills
    ``res``: success, reason (collision / missed / slipped), message, lift height, final opening.
    """
    kt = plan.keyframe_times
    X0, _, _ = env.object_state(context, obj)
    advance(kt["grasp"])
    X1, _, _ = env.object_state(context, obj)
    disp = float(np.linalg.norm(X1[:3, 3] - X0[:3, 3]))
    turn = _angle_between(X0[:3, :3], X1[:3, :3])
    res.displacement_before_close_m = disp
    pushed = disp > 0.02 or turn > 20.0
    advance(kt["lifted"])
    _, z_lift, _ = env.object_state(context, obj)
    advance(plan.duration_s)
    _, z_end, p_G = env.object_state(context, obj)
    width = env.finger_opening(context)
    res.lift_height_m = z_end - TABLE_Z
    res.final_opening_m = width
    held = between_fingers(p_G, width, WSG50)
    if z_end - TABLE_Z >= LIFT_TARGET_M and held:
        res.success, res.reason = True, "success"
    elif pushed:
        res.reason = "collision"
        res.message = f"object pushed {100 * disp:.1f} cm / {turn:.0f} deg before closing"
    elif z_lift - TABLE_Z < 0.02:
        res.reason = "missed"
        res.message = f"object not lifted (fingers at {1000 * width:.1f} mm)"
    else:
        res.reason = "slipped"
        res.message = (f"lifted to {100 * (z_lift - TABLE_Z):.1f} cm, after the hold "
                       f"{100 * (z_end - TABLE_Z):.1f} cm, held={held}")


# ---------------------------------------------------------------------- one trial
def run_trial(env: PickEnvironment, source, obj_index: int, trial: int, seed: int,
              policy: str = "top1", source_name: str = "oracle", wall_limit_s: float = 120.0,
              label_params=None) -> TrialResult:
    """One seeded pick trial of ``env.station.objects[obj_index]`` alone on the table."""
    from planning.backprojection import backproject_grasp
    from planning.grasp_source import Observation
    from planning.motion import plan_first_reachable
    from planning.selection import order_candidates
    from station import placement
    from station.oracle import label_scene

    obj = env.station.objects[obj_index]
    ts = trial_seed(seed, obj.object_id, trial)
    res = TrialResult(obj.name, obj.object_id, trial, ts, policy, source_name)
    tm = res.timing
    w_start = time.perf_counter()
    c_start = time.process_time()
    sim_t0 = 0.0
    context = None
    try:
        t = time.perf_counter()
        simulator, context, report = env.reset(ts)
        tm["settle_ms"] = 1000 * (time.perf_counter() - t)
        sctx = env.station_context(context)
        t = time.perf_counter()
        cap = placement.capture(env.station, sctx)
        tm["capture_ms"] = 1000 * (time.perf_counter() - t)
        scene = [(o.spec, cap.object_poses[o.object_id]) for o in env.station.objects]
        t = time.perf_counter()
        labels = label_scene(scene, cap.intrinsics, cap.X_WC, WSG50, ts, TABLE_Z, label_params)
        tm["label_ms"] = 1000 * (time.perf_counter() - t)
        truths = {ol.object_id: ol.positives for ol in labels.objects}
        obs = Observation(cap.rgb, cap.depth_m, cap.intrinsics, cap.X_WC, cap.label,
                          {"table_z": TABLE_Z, "scene": scene, "labels": labels, "seed": ts,
                           "time_s": cap.time_s})
        t = time.perf_counter()
        grasps = list(source.grasps(obs))
        tm["detect_ms"] = 1000 * (time.perf_counter() - t)
        res.n_grasps = len(grasps)
        if not grasps:
            res.reason = "no_grasp"
            n_truth = sum(len(v) for v in truths.values())
            res.message = f"the source returned no grasp (ground truth has {n_truth})"
            return res

        # ---- select + back-project + plan (the timed planning step)
        t, c = time.perf_counter(), time.process_time()
        ordered = order_candidates(grasps, policy, depth_m=cap.depth_m, intrinsics=cap.intrinsics,
                                   X_WC=cap.X_WC, table_z=TABLE_Z)

        def lazy(g):
            return lambda: backproject_grasp(g, cap.depth_m, cap.intrinsics, cap.X_WC, TABLE_Z,
                                             params=env.backprojection_params)

        plan, index, attempts = plan_first_reachable(
            env.planner, [(g, lazy(g)) for g in ordered], env.home_q)
        tm["plan_ms"] = 1000 * (time.perf_counter() - t)
        tm["plan_cpu_ms"] = 1000 * (time.process_time() - c)
        res.attempts = [asdict(a) for a in attempts]
        if plan is None:
            res.reason = "unreachable"
            res.message = attempts[0].reason if attempts else "no candidate"
            return res
        tm["plan_committed_ms"] = plan.plan_ms
        g = ordered[index]
        res.candidate_index = index
        res.grasp = g.to_dict()
        res.plan = plan.to_dict()
        res.grasp_pose = plan.grasp_pose.to_dict() if plan.grasp_pose is not None else None
        # the object the executed grasp is on: the label under its centre, else the nearest
        u, v = (int(round(c)) for c in g.center_px)
        oid = int(cap.label[v, u]) if 0 <= v < cap.label.shape[0] and 0 <= u < cap.label.shape[1] else 0
        truth = truths.get(oid) or truths.get(obj.object_id, [])
        res.detected = any(is_correct(g, tr) for tr in truth)

        # ---- execute
        sim_t0 = context.get_time()
        env.execute(plan, sim_t0)

        def advance(t_rel):
            simulator.AdvanceTo(sim_t0 + t_rel)
            if time.perf_counter() - w_start > wall_limit_s:
                raise TimeoutError(f"trial ran past {wall_limit_s:.0f} s wall time")

        judge_pick(env, context, obj, plan, advance, res)
        return res
    except Exception as e:  # noqa: BLE001 - one bad trial must not end the run
        record_failure(res, e)
        return res
    finally:
        tm["wall_s"] = time.perf_counter() - w_start
        tm["cpu_s"] = time.process_time() - c_start
        tm["sim_s"] = context.get_time() if context is not None else 0.0
        tm["motion_sim_s"] = (context.get_time() - sim_t0) if (context is not None and sim_t0) else 0.0


# ---------------------------------------------------------------------- runs, workers
_WORKER_ENVS: dict = {}
_WORKER_SOURCES: dict = {}


def object_set(objects_arg, seed: int) -> list:
    """The protocol's objects: 'household' (all ten), 'random' (ten, by seed) or mesh paths."""
    from station.objects import resolve_objects

    if isinstance(objects_arg, str) and objects_arg in ("household", "random"):
        return resolve_objects(objects_arg, 10, seed)
    paths = [objects_arg] if isinstance(objects_arg, str) else list(objects_arg)
    return resolve_objects(paths, len(paths), seed)


def _env_and_trial(closed_loop: bool):
    """(environment class, trial function): the closed-loop diagram (issue 6) or the open loop."""
    if closed_loop:
        from station.pick_system import ClosedLoopTrialEnvironment, run_trial_closed_loop

        return ClosedLoopTrialEnvironment, run_trial_closed_loop
    return PickEnvironment, run_trial


def _job(args) -> dict:
    (obj_index, trial, seed, policy, source_name, objects_arg, config_dict, wall_limit_s,
     closed_loop) = args
    from planning.grasp_source import make_source
    from station.config import StationConfig

    env_cls, trial_fn = _env_and_trial(closed_loop)
    if obj_index not in _WORKER_ENVS:
        _WORKER_ENVS.clear()  # one station per worker at a time: memory stays flat
        spec = object_set(objects_arg, seed)[obj_index]
        cfg = StationConfig.from_dict(config_dict) if config_dict else StationConfig()
        _WORKER_ENVS[obj_index] = env_cls(cfg, [spec])
    env = _WORKER_ENVS[obj_index]
    if source_name not in _WORKER_SOURCES:
        _WORKER_SOURCES[source_name] = make_source(source_name, seed=seed)
    r = trial_fn(env, _WORKER_SOURCES[source_name], 0, trial, seed, policy, source_name,
                 wall_limit_s)
    r.timing["build_s"] = env.build_s
    return r.to_dict()


def run_protocol(objects_arg="household", trials: int = 10, policies=("top1",), source="oracle",
                 seed: int = 0, workers: int = 1, config_dict: dict | None = None,
                 wall_limit_s: float = 120.0, object_filter=None, progress=True,
                 meshcat=None, closed_loop: bool = False, record=None) -> list[dict]:
    """Every (policy, object, trial) job; results in job order whatever the number of workers."""
    specs = object_set(objects_arg, seed)
    jobs = []
    for policy in policies:
        for i, spec in enumerate(specs):
            if object_filter and not any(f in spec.name for f in object_filter):
                continue
            for k in range(trials):
                jobs.append((i, k, seed, policy, source, objects_arg, config_dict, wall_limit_s,
                             closed_loop))
    # Group a worker's jobs by object (fewer station builds); results are re-ordered afterwards.
    results: list[dict] = []
    t0 = time.perf_counter()
    if workers <= 1 or meshcat is not None:
        from planning.grasp_source import make_source
        from station.config import StationConfig

        env_cls, trial_fn = _env_and_trial(closed_loop)
        src = make_source(source, seed=seed)
        cfg = StationConfig.from_dict(config_dict) if config_dict else StationConfig()
        env, env_index = None, None
        for (i, k, _, policy, *_rest) in jobs:
            if env_index != i:
                env, env_index = env_cls(cfg, [specs[i]], meshcat), i
            if record is not None and not results:   # --record: the first trial
                from station.meshcat_tools import start_recording

                start_recording(env.station)
            r = trial_fn(env, src, 0, k, seed, policy, source, wall_limit_s)
            if record is not None and not results:
                from station.meshcat_tools import save_recording

                print(f"recording: {save_recording(env.station, record)}", file=sys.stderr)
            r.timing["build_s"] = env.build_s
            results.append(r.to_dict())
            if progress:
                _progress(results[-1], len(results), len(jobs), t0)
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        order = sorted(range(len(jobs)), key=lambda j: (jobs[j][0], jobs[j][3], jobs[j][1]))
        out: dict[int, dict] = {}
        with ctx.Pool(workers) as pool:
            for j, r in zip(order, pool.imap(_job, [jobs[j] for j in order], chunksize=1)):
                out[j] = r
                if progress:
                    _progress(r, len(out), len(jobs), t0)
        results = [out[j] for j in range(len(jobs))]
    return results


def _progress(r: dict, n: int, total: int, t0: float) -> None:
    msg = r["reason"] + ("" if r["success"] else f" ({r['message'].splitlines()[0][:90]})"
                         if r["message"] else "")
    print(f"[{n}/{total} {time.perf_counter() - t0:6.1f}s] {r['policy']:6s} {r['object_name']:24s} "
          f"trial {r['trial']:2d}: {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- label validation
class LabelGraspSource:
    """Issue 3's check that the labels are real: one labelled image grasp of the scene, executed
    as it is (a positive, or a negative with the reason the labeller gave it), chosen at random
    from the fresh labels of the placement (seeded by the trial seed)."""

    def __init__(self, negative: bool = False):
        self.negative = bool(negative)
        self.name = "label_negative" if negative else "label_positive"
        self.last_reason = None

    def grasps(self, observation) -> list:
        extra = observation.extra or {}
        labels = extra["labels"]
        pool = []
        for ol in labels.objects:
            if self.negative:
                pool += [(g, g3.reason) for g, g3 in zip(ol.negatives, ol.negative_grasps)]
            else:
                pool += [(g, "ok") for g in ol.positives]
        self.last_reason = None
        if not pool:
            return []
        rng = np.random.default_rng([int(extra.get("seed", 0)), int(self.negative)])
        g, self.last_reason = pool[int(rng.integers(len(pool)))]
        return [g]


VALIDATION_TRIAL_OFFSET = 1000   # placements disjoint from the protocol's (trials 0..N-1)


def validate_labels(n_per_object: int = 3, objects_arg="household", seed: int = 0,
                    object_filter=None, wall_limit_s: float = 120.0, progress: bool = True,
                    config_dict: dict | None = None) -> list[dict]:
    """Execute labelled grasps open loop with the arm and gripper (issue 3).

    For each object and each of ``n_per_object`` placements (trial numbers from
    ``VALIDATION_TRIAL_OFFSET``, so not the protocol's placements) the scene is labelled afresh and
    one random positive and one random negative image rectangle are executed exactly like a
    detector's grasp (back-projection, planning, the same judge). Returns trial dicts with
    ``label`` = "positive" / "negative" and ``label_reason``."""
    from station.config import StationConfig

    specs = object_set(objects_arg, seed)
    cfg = StationConfig.from_dict(config_dict) if config_dict else StationConfig()
    out: list[dict] = []
    t0 = time.perf_counter()
    total = sum(1 for s in specs if not object_filter or any(f in s.name for f in object_filter))
    total *= 2 * n_per_object
    for spec in specs:
        if object_filter and not any(f in spec.name for f in object_filter):
            continue
        env = PickEnvironment(cfg, [spec])
        for k in range(n_per_object):
            for negative in (False, True):
                src = LabelGraspSource(negative)
                r = run_trial(env, src, 0, VALIDATION_TRIAL_OFFSET + k, seed, "top1", src.name,
                              wall_limit_s).to_dict()
                r["label"] = "negative" if negative else "positive"
                r["label_reason"] = src.last_reason
                out.append(r)
                if progress:
                    _progress(r, len(out), total, t0)
    return out


def summarize_validation(results: list[dict]) -> dict:
    """Per object and overall: executed positives / negatives and how many lifted the object."""
    def frac(rs):
        rs = [r for r in rs if r["reason"] != "no_grasp"]
        return (100.0 * sum(r["success"] for r in rs) / len(rs)) if rs else None, len(rs)

    rows = []
    names = list(dict.fromkeys(r["object_name"] for r in results))
    for name in names + ["all"]:
        rs = [r for r in results if name == "all" or r["object_name"] == name]
        pp, npos = frac([r for r in rs if r["label"] == "positive"])
        pn, nneg = frac([r for r in rs if r["label"] == "negative"])
        rows.append({"object": name.split("/")[-1], "positives lifted %": pp, "positives": npos,
                     "negatives lifted %": pn, "negatives": nneg})
    by_reason = {}
    for r in results:
        if r["label"] == "negative" and r["label_reason"]:
            d = by_reason.setdefault(r["label_reason"], {"negative reason": r["label_reason"],
                                                         "executed": 0, "lifted": 0})
            d["executed"] += 1
            d["lifted"] += int(r["success"])
    pos_fail = {}
    for r in results:
        if r["label"] == "positive" and not r["success"] and r["reason"] != "no_grasp":
            pos_fail[r["reason"]] = pos_fail.get(r["reason"], 0) + 1
    return {"table": rows, "negatives_by_reason": list(by_reason.values()),
            "positive_failures": pos_fail}


def print_validation(summary: dict) -> None:
    print_table("Label validation with the arm (open loop; lifted = the pick judge's success)",
                summary["table"])
    if summary["negatives_by_reason"]:
        print()
        print_table("Negatives by the labeller's reason", summary["negatives_by_reason"])
    print(f"\npositive failures: {summary['positive_failures'] or 'none'}")


# ---------------------------------------------------------------------- summaries
def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(statistics.median(xs)) if xs else None


def summarize(results: list[dict]) -> dict:
    policies = list(dict.fromkeys(r["policy"] for r in results))
    names = list(dict.fromkeys(r["object_name"] for r in results))
    table = []
    for name in names:
        row = {"object": name.split("/")[-1]}
        for pol in policies:
            rs = [r for r in results if r["object_name"] == name and r["policy"] == pol]
            det = [bool(r["detected"]) for r in rs]
            row[f"{pol} detected %"] = 100.0 * sum(det) / len(rs) if rs else None
            row[f"{pol} physical %"] = 100.0 * sum(r["success"] for r in rs) / len(rs) if rs else None
        row["trials"] = sum(1 for r in results if r["object_name"] == name) // max(len(policies), 1)
        table.append(row)
    avg = {"object": "average"}
    for pol in policies:
        rs = [r for r in results if r["policy"] == pol]
        avg[f"{pol} detected %"] = 100.0 * sum(bool(r["detected"]) for r in rs) / len(rs) if rs else None
        avg[f"{pol} physical %"] = 100.0 * sum(r["success"] for r in rs) / len(rs) if rs else None
    avg["trials"] = len(results) // max(len(policies), 1)
    table.append(avg)
    failures = {reason: sum(1 for r in results if r["reason"] == reason) for reason in REASONS}
    tm = [r["timing"] for r in results]
    timing = {
        "detect_ms": _median(t.get("detect_ms") for t in tm),
        "plan_ms": _median(t.get("plan_ms") for t in tm),
        "plan_committed_ms": _median(t.get("plan_committed_ms") for t in tm),
        "plan_cpu_ms": _median(t.get("plan_cpu_ms") for t in tm),
        "label_ms": _median(t.get("label_ms") for t in tm),
        "capture_ms": _median(t.get("capture_ms") for t in tm),
        "trial_wall_s": _median(t.get("wall_s") for t in tm),
        "trial_sim_s": _median(t.get("sim_s") for t in tm),
        "wall_over_sim": _median((t["wall_s"] / t["sim_s"]) if t.get("sim_s") else None for t in tm),
        "trial_cpu_s": _median(t.get("cpu_s") for t in tm),
        "cpu_over_sim": _median((t["cpu_s"] / t["sim_s"]) if t.get("sim_s") else None for t in tm),
        "station_build_s": _median(t.get("build_s") for t in tm),
    }
    return {"table": table, "failures": failures, "timing": timing}


def print_summary(summary: dict, source: str) -> None:
    print_table(f"Physical grasping (source: {source}; detected = vision correct, physical = "
                f"picked and held)", summary["table"])
    print()
    print_table("Failure reasons", [{"reason": k, "trials": v} for k, v in summary["failures"].items()])
    print()
    t = summary["timing"]
    print_table("Timing (medians per trial)", [
        {"step": "detect (grasp source)", "value": t["detect_ms"], "unit": "ms"},
        {"step": "plan (select + back-project + IK + diff IK, all candidates tried)",
         "value": t["plan_ms"], "unit": "ms"},
        {"step": "plan, committed grasp only", "value": t["plan_committed_ms"], "unit": "ms"},
        {"step": "plan, CPU time of this process", "value": t["plan_cpu_ms"], "unit": "ms"},
        {"step": "ground-truth labelling (judge only)", "value": t["label_ms"], "unit": "ms"},
        {"step": "RGB-D capture", "value": t["capture_ms"], "unit": "ms"},
        {"step": "trial wall time", "value": t["trial_wall_s"], "unit": "s"},
        {"step": "trial simulated time", "value": t["trial_sim_s"], "unit": "s"},
        {"step": "wall / simulated", "value": t["wall_over_sim"], "unit": "x"},
        {"step": "trial CPU time (this process)", "value": t["trial_cpu_s"], "unit": "s"},
        {"step": "CPU / simulated", "value": t["cpu_over_sim"], "unit": "x"},
    ])


# ---------------------------------------------------------------------- command line
def _parser(prog="grasp-station pick") -> argparse.ArgumentParser:
    from planning.grasp_source import source_names

    p = argparse.ArgumentParser(prog=prog, description="Pick trials: the paper's physical-grasping "
                                "protocol (each object alone on the table, random placements).")
    p.add_argument("--source", default="detector", choices=source_names(),
                   help="grasp source (default: detector = the shipped weights)")
    p.add_argument("--sources", default=None,
                   help="comma-separated sources compared in one run on the same seeds, e.g. "
                        "detector,oracle,geometric (overrides --source)")
    p.add_argument("--objects", nargs="+", default=["household"],
                   help="'household', 'random' or mesh paths")
    p.add_argument("--only", nargs="*", default=None, help="only objects whose name contains these")
    p.add_argument("--trials", type=int, default=10, help="placements per object (default 10)")
    p.add_argument("--policy", default="both", choices=("top1", "center", "both"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None,
                   help="parallel processes, same results (default: the CPU count, at most 4; "
                        "1 with --meshcat / --record)")
    p.add_argument("--json", default="out/pick.json", help="write every trial and the summary here (default out/pick.json)")
    p.add_argument("--config", default=None, help="StationConfig YAML")
    p.add_argument("--meshcat", action="store_true", help="watch in Meshcat (localhost, serial)")
    p.add_argument("--record", default=None, metavar="FILE.html",
                   help="static HTML Meshcat recording of the first trial (serial)")
    p.add_argument("--open-loop", action="store_true",
                   help="execute with trajectory sources instead of the closed-loop diagram")
    p.add_argument("--wall-limit", type=float, default=120.0, help="seconds per trial (timeout)")
    p.add_argument("--validate-labels", type=int, default=None, metavar="N",
                   help="issue 3: instead of the protocol, execute one random labelled positive and "
                        "one negative on each of N fresh placements per object (open loop)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.workers is None:
        args.workers = 1 if (args.meshcat or args.record) else max(1, min(4, os.cpu_count() or 1))
    objects_arg = args.objects[0] if args.objects in (["household"], ["random"]) else args.objects
    config_dict = None
    if args.config:
        from station.config import StationConfig

        config_dict = StationConfig.from_yaml(args.config).to_dict()
    if args.validate_labels:
        t0 = time.perf_counter()
        rs = validate_labels(args.validate_labels, objects_arg, args.seed, args.only,
                             args.wall_limit, True, config_dict)
        summary = summarize_validation(rs)
        print_validation(summary)
        print(f"\n{len(rs)} executions in {time.perf_counter() - t0:.1f} s")
        if args.json:
            write_json(args.json, {"command": "pick --validate-labels", "args": vars(args),
                                   "summary": summary, "trials": rs})
            print(f"wrote {args.json}")
        return 0
    sources = [s.strip() for s in args.sources.split(",")] if args.sources else [args.source]
    if "detector" in sources:
        from perception.detector import DEFAULT_WEIGHTS

        if not DEFAULT_WEIGHTS.is_file():
            print(f"grasp-station pick: the shipped detector weights are missing ({DEFAULT_WEIGHTS});"
                  " train them ('grasp-station train') or use --source oracle|geometric",
                  file=sys.stderr)
            return 2
    meshcat = None
    if args.meshcat or args.record:
        from station.meshcat_tools import start_meshcat

        meshcat = start_meshcat("localhost")
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
    policies = ("top1", "center") if args.policy == "both" else (args.policy,)
    t0 = time.perf_counter()
    results, summaries = [], {}
    for source in sources:
        rs = run_protocol(objects_arg, args.trials, policies, source, args.seed, args.workers,
                          config_dict, args.wall_limit, args.only, True, meshcat,
                          closed_loop=not args.open_loop,
                          record=args.record if source == sources[0] else None)
        summaries[source] = summarize(rs)
        print_summary(summaries[source], source)
        print()
        results += rs
    summary = summaries[sources[0]]
    if len(sources) > 1:
        from station.pick_system import source_comparison, timing_by_source

        print_table("Grasp sources compared (same seeds)", source_comparison(results))
        print()
        print_table("Timing by source (medians per trial)", timing_by_source(results))
    print(f"\n{len(results)} trials in {time.perf_counter() - t0:.1f} s with {args.workers} worker(s)")
    if args.json:
        write_json(args.json, {"command": "pick", "args": vars(args), "summary": summary,
                               "summaries": summaries, "trials": results})
        print(f"wrote {args.json}")
    return 0


def bench_main(argv: list[str] | None = None) -> int:
    """``grasp-station bench planning``: planning ms per grasp (no simulation) and a few trials."""
    p = argparse.ArgumentParser(prog="grasp-station bench planning")
    p.add_argument("--grasps", type=int, default=100, help="random reachable grasps to plan")
    p.add_argument("--trials", type=int, default=2, help="oracle pick trials (wall vs sim time)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    from planning.backprojection import GraspPose, top_down_rotation
    from planning.motion import MotionPlanner, Unreachable
    from station.config import StationConfig

    cfg = StationConfig()
    planner = MotionPlanner()
    rng = np.random.default_rng(args.seed)
    cx, cy = cfg.workspace_center
    half = cfg.workspace_size_m / 2
    times, cpu_times, unreachable = [], [], 0
    for _ in range(args.grasps):
        yaw = rng.uniform(-math.pi, math.pi)
        X = np.eye(4)
        X[:3, :3] = top_down_rotation(np.array([math.cos(yaw), math.sin(yaw), 0.0]))
        z = rng.uniform(0.026, 0.08)
        X[:3, 3] = [rng.uniform(cx - half, cx + half), rng.uniform(cy - half, cy + half), z]
        gp = GraspPose(X, 0.07, z + 0.02, 0.0, z + 0.02)
        t, c = time.perf_counter(), time.process_time()
        try:
            planner.plan(gp, planner.arm.nominal_q)
        except Unreachable:
            unreachable += 1
        times.append(1000 * (time.perf_counter() - t))
        cpu_times.append(1000 * (time.process_time() - c))
    rows = [{"measure": "plan ms per grasp (median)", "value": float(np.median(times))},
            {"measure": "plan ms per grasp (p90)", "value": float(np.percentile(times, 90))},
            {"measure": "plan CPU ms per grasp (median)", "value": float(np.median(cpu_times))},
            {"measure": "unreachable grasps", "value": unreachable},
            {"measure": "load average (1 min)", "value": os.getloadavg()[0]}]
    results = []
    if args.trials > 0:
        results = run_protocol("household", args.trials, ("top1",), "oracle", args.seed,
                               object_filter=["banana"], progress=False)
        s = summarize(results)["timing"]
        rows += [{"measure": "trial plan ms (median)", "value": s["plan_ms"]},
                 {"measure": "trial wall s (median)", "value": s["trial_wall_s"]},
                 {"measure": "trial sim s (median)", "value": s["trial_sim_s"]},
                 {"measure": "wall / sim (median)", "value": s["wall_over_sim"]}]
    print_table(f"Planning benchmark ({os.cpu_count()} CPUs)", rows)
    if args.json:
        write_json(args.json, {"bench": "planning", "rows": rows, "plan_ms": times,
                               "trials": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
