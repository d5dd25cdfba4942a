"""``grasp-station clear``: clear a table, one object at a time, into a bin, in one closed loop.

    grasp-station clear --count 5 [--source detector|oracle|geometric] [--objects household|random|PATH...]
                        [--seed S] [--policy center|top1] [--max-picks N] [--json out.json]
                        [--meshcat] [--record FILE.html]

``count`` objects (3-5 is the issue's protocol; 1-10 allowed) are placed by the seed on the table,
settled, and the closed-loop diagram of station/pick_system.py (camera -> detector system ->
selector -> pick state machine -> arm and gripper) picks and drops them into a bin beside the
workspace (outside the camera's view) until the source finds nothing graspable, nothing is
reachable, or ``max_picks`` (default 2 x count) picks were made. The FSM checks the gripper after
each lift (fingers fully closed = nothing held: go home and look again).

Judging (ground truth, here only): after each pick, objects newly inside the bin are "cleared";
otherwise the pick failed: ``missed`` (nothing held after the lift), ``dropped`` (held, but nothing
reached the bin), and an object that left the table elsewhere is counted as ``lost``. Reported:
objects cleared / placed, picks per cleared object, failures, why it stopped, and the timing medians
(image-to-plan = detect + select + plan, per pick).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from perception.reporting import print_table, write_json


@dataclass
class ClearResult:
    source: str
    policy: str
    seed: int
    objects: list[str]
    cleared: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)
    picks: list[dict] = field(default_factory=list)
    stop_reason: str = ""
    message: str = ""
    timing: dict = field(default_factory=dict)

    @property
    def n_picks(self) -> int:
        return sum(1 for p in self.picks if p["outcome"] not in ("no_grasp", "unreachable"))

    @property
    def cleared_fraction(self) -> float:
        return len(self.cleared) / max(len(self.objects), 1)

    @property
    def picks_per_object(self) -> float | None:
        return self.n_picks / len(self.cleared) if self.cleared else None

    @property
    def failures(self) -> dict:
        out: dict[str, int] = {}
        for p in self.picks:
            if p["outcome"] not in ("cleared", "no_grasp"):
                out[p["outcome"]] = out.get(p["outcome"], 0) + 1
        return out

    def to_dict(self) -> dict:
        return {"source": self.source, "policy": self.policy, "seed": self.seed,
                "objects": self.objects, "cleared": self.cleared, "lost": self.lost,
                "n_objects": len(self.objects), "n_cleared": len(self.cleared),
                "cleared_fraction": self.cleared_fraction, "n_picks": self.n_picks,
                "picks_per_object": self.picks_per_object, "failures": self.failures,
                "stop_reason": self.stop_reason, "message": self.message, "picks": self.picks,
                "timing": self.timing}


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(statistics.median(xs)) if xs else None


def make_clear_environment(count: int = 5, source="detector", objects="household", seed: int = 0,
                           policy: str = "center", max_picks: int | None = None, config=None,
                           meshcat=None, realtime_rate: float | None = None, source_options=None,
                           bin_spec=None):
    from station.config import StationConfig
    from station.objects import resolve_objects
    from station.pick_system import BinSpec, ClosedLoopPickEnvironment, PickParams

    cfg = config or StationConfig()
    cfg = cfg.replace(count=int(count), seed=int(seed))
    specs = resolve_objects(objects, int(count), int(seed), scale=cfg.object_scale)
    params = PickParams(place=True, max_picks=int(max_picks or 2 * count))
    return ClosedLoopPickEnvironment(cfg, specs, source, policy=policy, params=params,
                                     bin_spec=bin_spec or BinSpec(), meshcat=meshcat,
                                     realtime_rate=realtime_rate, source_options=source_options)


def clear_table(env, seed: int = 0, max_sim_s: float | None = None, wall_limit_s: float = 600.0,
                progress: bool = False) -> ClearResult:
    """Place (seeded), settle, run the closed loop until it stops; judge every pick."""
    w0 = time.perf_counter()
    objs = env.station.objects
    res = ClearResult(env.source_name, env.policy, int(seed), [o.name for o in objs])
    simulator, context, _ = env.reset(seed)
    t_start = context.get_time()
    max_sim_s = max_sim_s or 15.0 * env.params.max_picks + 5.0

    def where(o):
        p = env.object_position(context, o)
        if env.bin.contains(p):
            return "bin"
        return "lost" if p[2] < -0.02 else "table"

    before = {o.object_id: where(o) for o in objs}
    env.start(context)
    judged = 0
    deadline = w0 + wall_limit_s
    try:
        while True:
            st = env.status(context)
            finished = st.mode == "done"
            # a pick is over when the FSM looks again (or stops)
            n_over = len(st.picks) if (finished or st.mode in ("capture", "detect")) else len(st.picks) - 1
            while judged < n_over:
                rec = st.picks[judged]
                now = {o.object_id: where(o) for o in objs}
                new = [o.name for o in objs if now[o.object_id] == "bin" and before[o.object_id] != "bin"]
                lost = [o.name for o in objs if now[o.object_id] == "lost" and before[o.object_id] != "lost"]
                if rec.outcome in ("no_grasp", "unreachable"):
                    outcome = rec.outcome
                elif new:
                    outcome = "cleared"
                elif rec.held:
                    outcome = "dropped"
                else:
                    outcome = "missed"
                d = rec.to_dict()
                d.update(outcome=outcome, planner_outcome=rec.outcome, cleared=new, lost=lost,
                         t_end=context.get_time() - t_start)
                res.picks.append(d)
                res.cleared += new
                res.lost += lost
                before = now
                judged += 1
                if progress:
                    print(f"[clear {time.perf_counter() - w0:6.1f}s] pick {judged}: {outcome}"
                          f"{' ' + ', '.join(new) if new else ''}"
                          f"{' (' + rec.message[:80] + ')' if rec.message else ''}",
                          file=sys.stderr, flush=True)
            if finished:
                res.stop_reason = {"no_grasp": "nothing graspable left"}.get(st.done_reason,
                                                                              st.done_reason)
                break
            if context.get_time() - t_start > max_sim_s:
                res.stop_reason = "sim time limit"
                break
            if time.perf_counter() > deadline:
                res.stop_reason = "wall time limit"
                break
            simulator.AdvanceTo(context.get_time() + 0.1)
    except Exception as e:  # noqa: BLE001 - report, do not crash the command
        import traceback

        res.stop_reason = "error"
        res.message = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=4)}"
    planned = [p for p in res.picks if p["planner_outcome"] == "planned"]
    tms = [p["timing_ms"] for p in res.picks if p["n_grasps"]]
    res.timing = {
        "capture_ms": _median(t["capture"] for t in tms),
        "detect_ms": _median(t["detect"] for t in tms),
        "select_ms": _median(t["select"] for t in tms),
        "plan_ms": _median(p["timing_ms"]["plan"] for p in planned),
        "image_to_plan_ms": _median(p["timing_ms"]["image_to_plan"] for p in planned),
        "sim_s": context.get_time() - t_start,
        "wall_s": time.perf_counter() - w0,
    }
    return res


def print_clear(res: ClearResult) -> None:
    print_table(f"Clearing the table (source: {res.source}, policy: {res.policy}, seed {res.seed})", [
        {"measure": "objects cleared", "value": f"{len(res.cleared)} / {len(res.objects)} "
                                                  f"({100 * res.cleared_fraction:.0f} %)"},
        {"measure": "picks", "value": res.n_picks},
        {"measure": "picks per cleared object",
         "value": "-" if res.picks_per_object is None else f"{res.picks_per_object:.2f}"},
        {"measure": "failed picks", "value": ", ".join(f"{k}: {v}" for k, v in res.failures.items()) or "none"},
        {"measure": "objects lost (off the table)", "value": ", ".join(res.lost) or "none"},
        {"measure": "stopped because", "value": res.stop_reason},
    ])
    print()
    print_table("Picks", [{"pick": i + 1, "outcome": p["outcome"], "object": ", ".join(p["cleared"]),
                           "grasps": p["n_grasps"], "candidate": p["candidate_index"],
                           "image_to_plan_ms": p["timing_ms"]["image_to_plan"]}
                          for i, p in enumerate(res.picks)])
    print()
    t = res.timing
    print_table("Timing (medians per pick)", [
        {"step": "RGB-D capture (render)", "value": t["capture_ms"], "unit": "ms"},
        {"step": "detect (grasp source)", "value": t["detect_ms"], "unit": "ms"},
        {"step": "select (policy)", "value": t["select_ms"], "unit": "ms"},
        {"step": "plan (back-project + IK + diff IK, candidates tried)", "value": t["plan_ms"], "unit": "ms"},
        {"step": "image-to-plan (detect + select + plan)", "value": t["image_to_plan_ms"], "unit": "ms"},
        {"step": "simulated time", "value": t["sim_s"], "unit": "s"},
        {"step": "wall time", "value": t["wall_s"], "unit": "s"},
    ])
    if res.message:
        print(f"\n{res.message}")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grasp-station clear", description="Clear a table: pick the "
                                "objects one at a time and drop them into a bin (closed loop).")
    p.add_argument("--count", type=int, default=5, help="objects on the table (default 5)")
    p.add_argument("--source", default="detector", help="grasp source: detector (default, the "
                   "shipped weights), oracle, geometric")
    p.add_argument("--weights", default=None, help="detector checkpoint (default models/detector/default.pt)")
    p.add_argument("--objects", nargs="+", default=["household"], help="'household', 'random' or mesh paths")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default="center", choices=("center", "top1"))
    p.add_argument("--max-picks", type=int, default=None, help="default 2 x count")
    p.add_argument("--json", default=None)
    p.add_argument("--config", default=None, help="StationConfig YAML")
    p.add_argument("--meshcat", action="store_true", help="watch in Meshcat (localhost, real time)")
    p.add_argument("--record", default=None, metavar="FILE.html", help="static HTML Meshcat recording")
    p.add_argument("--wall-limit", type=float, default=900.0, help="seconds (default 900)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not 1 <= args.count <= 10:
        print("grasp-station clear: --count must be 1..10 (the protocol uses 3-5)", file=sys.stderr)
        return 2
    from station.config import StationConfig

    cfg = StationConfig.from_yaml(args.config) if args.config else StationConfig()
    objects = args.objects[0] if args.objects in (["household"], ["random"]) else args.objects
    source_options = {}
    if args.source == "detector":
        import station.detector_source  # noqa: F401 - registers "detector"
        from perception.detector import DEFAULT_WEIGHTS

        if args.weights is None and not DEFAULT_WEIGHTS.is_file():
            print(f"grasp-station clear: the shipped detector weights are missing ({DEFAULT_WEIGHTS}); "
                  "train them, pass --weights, or use --source oracle|geometric", file=sys.stderr)
            return 2
        source_options["weights"] = args.weights
    meshcat = None
    if args.meshcat or args.record:
        from station.meshcat_tools import start_meshcat

        meshcat = start_meshcat()
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr, flush=True)
    env = make_clear_environment(args.count, args.source, objects, args.seed, args.policy,
                                 args.max_picks, cfg, meshcat,
                                 realtime_rate=1.0 if args.meshcat else None,
                                 source_options=source_options)
    if args.record:
        from station.meshcat_tools import start_recording

        start_recording(env.station)
    res = clear_table(env, args.seed, wall_limit_s=args.wall_limit, progress=True)
    print_clear(res)
    if args.record:
        from station.meshcat_tools import save_recording

        print(f"recording: {save_recording(env.station, args.record)}")
    if args.json:
        write_json(args.json, {"command": "clear", "args": vars(args), "result": res.to_dict()})
        print(f"wrote {args.json}")
    return 0 if res.stop_reason != "error" else 1


if __name__ == "__main__":
    sys.exit(main())
