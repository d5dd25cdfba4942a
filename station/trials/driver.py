"""One pick trial, whichever executor runs it: place, label, look, plan, execute, judge.

Trial ``k`` of object ``o`` uses the placement seed ``trial_seed(seed, object_id, k)``, so results
do not depend on the order or the process a trial runs in. The ground truth (the labeller's
rectangles for the settled scene) is computed once per trial: the judge's "detected" rule uses it
(and looks again at full resolution only when it finds no match), and a source that needs ground
truth (the oracle) gets the same labels. Only a source that reads the negatives
(``reads_negative_labels``: label validation) pays for the labeller's planner-pose check of them
(``LabellerParams.for_positives`` says why that is safe).
"""

from __future__ import annotations

import time

from planning.grasp_source import GraspSource
from station.labels.label_types import LabellerParams
from station.labels.matching import matching_positive
from station.labels.oracle import GroundTruth, label_scene
from station.loop.pick_fsm import PlanOutcome
from station.sim.config import TABLE_Z
from station.sim.placement import object_poses
from station.trials.executors import TrialExecutor
from station.trials.judge import (
    PickOutcome,
    PickTrialResult,
    detection,
    judge_pick,
    judged_object_id,
    record_failure,
    trial_seed,
)


def trial_label_params(source: GraspSource) -> LabellerParams:
    """The labeller's settings for a trial with ``source`` (the module docstring says why)."""
    return LabellerParams() if getattr(source, "reads_negative_labels", False) else LabellerParams.for_positives()


def run_trial(executor: TrialExecutor, source: GraspSource, obj_index: int, trial: int,
              seed: int, policy: str = "top1", source_name: str | None = None,
              wall_limit_s: float = 120.0, label_params: LabellerParams | None = None,
              placement_seed: int | None = None) -> PickTrialResult:
    """One seeded pick trial of ``executor.station.objects[obj_index]`` alone on the table.

    ``placement_seed`` replays a recorded trial (its ``seed`` field) instead of deriving the seed.
    One bad trial never ends a run: an exception becomes ``error``, the wall-clock limit ``timeout``.
    """
    station = executor.station
    obj = station.objects[obj_index]
    ts = trial_seed(seed, obj.object_id, trial) if placement_seed is None else int(placement_seed)
    name = source_name or getattr(source, "name", type(source).__name__)
    res = PickTrialResult(obj.name, obj.object_id, trial, ts, policy, name)
    tm = res.timing
    w_start, c_start = time.perf_counter(), time.process_time()
    deadline = w_start + wall_limit_s
    context = None
    sim_t0 = 0.0
    try:
        t = time.perf_counter()
        simulator, context = executor.reset(ts, source, policy)
        tm["settle_ms"] = 1000 * (time.perf_counter() - t)
        poses = object_poses(station, context)
        scene = tuple((o.spec, poses[o.object_id]) for o in station.objects)
        t = time.perf_counter()
        params = label_params or trial_label_params(source)
        labels = label_scene(scene, station.intrinsics, station.X_WC, station.gripper, ts, TABLE_Z, params)
        tm["label_ms"] = 1000 * (time.perf_counter() - t)
        truths = {ol.object_id: ol.positives for ol in labels.objects}

        started = executor.start_pick(simulator, context, source, policy,
                                      GroundTruth(scene, labels, ts, station.gripper), deadline)
        tm.update(started.timing)
        res.n_grasps = started.n_grasps
        res.attempts = started.attempts
        if started.outcome == PlanOutcome.NO_GRASP:
            n_truth = sum(len(v) for v in truths.values())
            res.reason = PickOutcome.NO_GRASP
            res.message = f"{started.message} (ground truth has {n_truth})"
            return res
        if started.outcome == PlanOutcome.UNREACHABLE:
            res.reason, res.message = PickOutcome.UNREACHABLE, started.message
            return res
        plan, g = started.plan, started.grasp
        tm["plan_committed_ms"] = plan.plan_ms
        res.candidate_index = started.candidate_index
        res.grasp = g.to_dict()
        res.plan = plan.to_dict()
        res.grasp_pose = plan.grasp_pose.to_dict() if plan.grasp_pose is not None else None
        oid = judged_object_id(g, started.label, truths, obj.object_id)
        t = time.perf_counter()
        res.detected_by = detection(g, truths.get(oid, []), lambda: matching_positive(
            scene, oid, g, station.intrinsics, station.X_WC, station.gripper, ts, TABLE_Z, params) is not None)
        res.detected = res.detected_by is not None
        tm["judge_detected_ms"] = 1000 * (time.perf_counter() - t)

        sim_t0 = started.t_start

        def advance(t_rel: float) -> None:
            simulator.AdvanceTo(sim_t0 + t_rel)
            if time.perf_counter() > deadline:
                raise TimeoutError(f"trial ran past {wall_limit_s:.0f} s wall time")

        judge_pick(station, context, obj, plan, advance, res)
        return res
    except Exception as e:  # noqa: BLE001 - one bad trial must not end the run
        record_failure(res, e)
        return res
    finally:
        tm["wall_s"] = time.perf_counter() - w_start
        tm["cpu_s"] = time.process_time() - c_start
        tm["sim_s"] = context.get_time() if context is not None else 0.0
        tm["motion_sim_s"] = (context.get_time() - sim_t0) if (context is not None and sim_t0) else 0.0
