"""``grasp-station bench planning``: planning time per grasp, and trial wall vs simulated time."""

from __future__ import annotations

import math
import os
import time

import numpy as np

from perception.reporting import print_table, write_json
from station.commands import common

PROG = "grasp-station bench planning"


def parser() -> common.Parser:
    p = common.Parser(prog=PROG, description="planning time per grasp (no simulation) and a few "
                      "oracle trials (wall vs simulated time)")
    p.add_argument("--grasps", type=common.positive_int, default=100, help="random reachable grasps to plan")
    p.add_argument("--trials", type=common.non_negative_int, default=2,
                   help="oracle pick trials (wall vs sim time)")
    common.add_seed(p)
    common.add_json(p)
    return p


def main(argv: list[str] | None = None) -> int:
    """``grasp-station bench planning``: planning ms per grasp (no simulation) and a few trials."""
    args = parser().parse_args(argv)
    return common.run(PROG, lambda: _run(args))


def _run(args) -> int:
    if args.json:
        common.output_file(args.json)
    # Drake only now: --help and the checks above answer at once
    from planning.backprojection import GraspPose, top_down_rotation
    from planning.motion import MotionPlanner, Unreachable
    from station.sim.config import StationConfig
    from station.trials.protocol import run_protocol
    from station.trials.report import summarize

    cfg = StationConfig()
    planner = MotionPlanner()
    rng = np.random.default_rng(args.seed)
    cx, cy = cfg.scene.workspace_center
    half = cfg.scene.workspace_size_m / 2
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
