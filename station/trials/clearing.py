"""Clearing a table: pick objects one at a time into a bin in one closed loop, judged per pick.

``count`` objects (3-5 in our protocol; 1-10 allowed) are placed by the seed on the table,
settled, and the closed-loop diagram of station/loop/environment.py (camera -> detector system ->
selector -> pick state machine -> arm and gripper) picks and drops them into a bin beside the
workspace (outside the camera's view) until the source finds nothing graspable, nothing is
reachable, or ``max_picks`` (default 2 x count) picks were made. The FSM checks the gripper after
each lift (fingers fully closed = nothing held: go home and look again).

Judging (ground truth, here only): after each pick, objects newly inside the bin are "cleared";
otherwise the pick failed: ``missed`` (nothing held after the lift), ``dropped`` (held, but nothing
reached the bin), and an object that left the table elsewhere is counted as ``lost`` (one that
bounces out of the bin after it reached it stays cleared). Reported:
objects cleared / placed, picks per cleared object, failures, why it stopped, and the timing medians
(image-to-plan = detect + select + plan, per pick). Every rate comes with its Wilson 95 % interval
(station/trials/report.py), and pick attempts (picks that were planned and executed) are grouped by
how many objects were on the table when the attempt was planned (``n_on_table``: 1, 2-3, 4+).
"""

from __future__ import annotations

import sys
import time
import traceback
from dataclasses import dataclass, field
from enum import StrEnum

from perception.reporting import median, print_table
from station.loop.environment import ClosedLoopPickEnvironment
from station.loop.pick_fsm import DoneReason, PickMode, PickParams, PlanOutcome
from station.objects import resolve_objects
from station.runtime.jobs import map_jobs
from station.sim.bin import BinSpec
from station.sim.config import StationConfig
from station.sim.ground_truth import object_state
from station.trials.report import format_rate, rate_record

ATTEMPT_OUTCOMES = ("cleared", "dropped", "missed")      # a pick that was planned and executed
# (label, fewest, most) objects on the table when the attempt was planned
ON_TABLE_GROUPS = (("1", 1, 1), ("2-3", 2, 3), ("4+", 4, None))


def by_objects_on_table(picks: list[dict]) -> list[dict]:
    """Pick attempts grouped by the number of objects on the table when each was planned: per
    group the attempts, the successes (an object cleared) and the rate with its Wilson interval."""
    out = []
    for label, lo, hi in ON_TABLE_GROUPS:
        rs = [p for p in picks if p["outcome"] in ATTEMPT_OUTCOMES and p.get("n_on_table") is not None
              and lo <= p["n_on_table"] and (hi is None or p["n_on_table"] <= hi)]
        r = rate_record(sum(1 for p in rs if p["outcome"] == "cleared"), len(rs))
        out.append({"objects_on_table": label, "attempts": r["n"], "successes": r["successes"],
                    "rate": r["rate"], "ci_low": r["ci_low"], "ci_high": r["ci_high"]})
    return out


def _on_table_rows(groups: list[dict]) -> list[dict]:
    return [{"objects on table": g["objects_on_table"], "attempts": g["attempts"],
             "successes": g["successes"],
             "success rate [95 % CI]": format_rate({"n": g["attempts"], **g})} for g in groups]


class ClearOutcome(StrEnum):
    """What one pick of a clearing did, judged from ground truth."""

    CLEARED = "cleared"          # an object newly lies in the bin
    DROPPED = "dropped"          # held after the lift, but nothing reached the bin
    MISSED = "missed"            # nothing held after the lift
    NO_GRASP = "no_grasp"
    UNREACHABLE = "unreachable"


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
    bin: dict = field(default_factory=dict)        # the bin it cleared into (BinSpec.for_objects)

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
    def cleared_rate(self) -> dict:
        """Objects cleared / placed, with its Wilson interval."""
        return rate_record(len(self.cleared), len(self.objects))

    @property
    def pick_success(self) -> dict:
        """Pick attempts that cleared an object / pick attempts, with its Wilson interval."""
        return rate_record(sum(1 for p in self.picks if p["outcome"] == "cleared"), self.n_picks)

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
                "cleared_fraction": self.cleared_fraction, "cleared_rate": self.cleared_rate,
                "n_picks": self.n_picks, "pick_success": self.pick_success,
                "by_objects_on_table": by_objects_on_table(self.picks),
                "picks_per_object": self.picks_per_object, "failures": self.failures,
                "stop_reason": self.stop_reason, "message": self.message, "picks": self.picks,
                "timing": self.timing, "bin": self.bin}


def make_clear_environment(count: int = 5, source="detector", objects="household", seed: int = 0,
                           policy: str = "center", max_picks: int | None = None, config=None,
                           meshcat=None, realtime_rate: float | None = None, source_options=None,
                           bin_spec=None):
    cfg = config or StationConfig()
    cfg = cfg.with_scene(count=int(count), seed=int(seed))
    specs = resolve_objects(objects, int(count), int(seed), scale=cfg.scene.object_scale)
    params = PickParams(place=True, max_picks=int(max_picks or 2 * count))
    return ClosedLoopPickEnvironment(cfg, specs, source, policy=policy, params=params,
                                     bin_spec=bin_spec or BinSpec.for_objects(specs), meshcat=meshcat,
                                     realtime_rate=realtime_rate, source_options=source_options)


def clear_table(env, seed: int = 0, max_sim_s: float | None = None, wall_limit_s: float = 600.0,
                progress: bool = False) -> ClearResult:
    """Place (seeded), settle, run the closed loop until it stops; judge every pick."""
    w0 = time.perf_counter()
    objs = env.station.objects
    simulator, context, _ = env.reset(seed)
    res = ClearResult(env.source_name(context), env.policy(context), int(seed), [o.name for o in objs],
                      bin={"inner_size_m": list(env.bin.inner_size_m), "wall_height_m": env.bin.wall_height_m})
    t_start = context.get_time()
    max_sim_s = max_sim_s or 15.0 * env.params.max_picks + 5.0

    def where(o):
        p = object_state(env.station, context, o).X_WO[:3, 3]
        if env.bin.contains(p):
            return "bin"
        return "lost" if p[2] < -0.02 else "table"

    before = {o.object_id: where(o) for o in objs}
    env.start(context)
    judged = 0
    on_table: list[int] = []        # per pick: objects on the table when it was first seen (planned)
    deadline = w0 + wall_limit_s
    try:
        while True:
            st = env.status(context)
            finished = st.mode == PickMode.DONE
            # a pick is over when the FSM looks again (or stops)
            n_over = len(st.picks) if (finished or st.mode in (PickMode.CAPTURE, PickMode.DETECT)) else len(st.picks) - 1
            if len(on_table) < len(st.picks):     # a new attempt: count what it was planned on
                n_table = sum(1 for o in objs if where(o) == "table")
                on_table += [n_table] * (len(st.picks) - len(on_table))
            while judged < n_over:
                rec = st.picks[judged]
                now = {o.object_id: where(o) for o in objs}
                new = [o.name for o in objs if now[o.object_id] == "bin" and before[o.object_id] != "bin"]
                # off the table (an object that bounces out of the bin later stays cleared)
                lost = [o.name for o in objs if now[o.object_id] == "lost" and before[o.object_id] == "table"]
                if rec.outcome in (PlanOutcome.NO_GRASP, PlanOutcome.UNREACHABLE):
                    outcome = ClearOutcome(rec.outcome)
                elif new:
                    outcome = ClearOutcome.CLEARED
                elif rec.held:
                    outcome = ClearOutcome.DROPPED
                else:
                    outcome = ClearOutcome.MISSED
                d = rec.to_dict()
                d.update(outcome=str(outcome), planner_outcome=str(rec.outcome), cleared=new, lost=lost,
                         n_on_table=on_table[judged], t_end=context.get_time() - t_start)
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
                res.stop_reason = ("nothing graspable left" if st.done_reason == DoneReason.NO_GRASP
                                   else str(st.done_reason))
                break
            if context.get_time() - t_start > max_sim_s:
                res.stop_reason = "sim time limit"
                break
            if time.perf_counter() > deadline:
                res.stop_reason = "wall time limit"
                break
            simulator.AdvanceTo(context.get_time() + 0.1)
    except Exception as e:  # noqa: BLE001 - report, do not crash the command
        res.stop_reason = "error"
        res.message = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=4)}"
    planned = [p for p in res.picks if p["planner_outcome"] == "planned"]
    tms = [p["timing_ms"] for p in res.picks if p["n_grasps"]]
    res.timing = {
        "capture_ms": median(t["capture"] for t in tms),
        "detect_ms": median(t["detect"] for t in tms),
        "select_ms": median(t["select"] for t in tms),
        "plan_ms": median(p["timing_ms"]["plan"] for p in planned),
        "image_to_plan_ms": median(p["timing_ms"]["image_to_plan"] for p in planned),
        "sim_s": context.get_time() - t_start,
        "wall_s": time.perf_counter() - w0,
    }
    return res


# ---------------------------------------------------------------------------------------------
# Several tables (one per seed), as jobs
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ClearJob:
    """One table clearing: only settings and the seed (the diagram is built where it runs)."""

    count: int
    source: str
    objects_arg: object
    seed: int
    policy: str
    max_picks: int | None
    config_yaml: str | None
    wall_limit_s: float
    source_options: dict | None = None


def clear_job(job: ClearJob) -> dict:
    """One table in a worker: build its environment, clear it, the result as a dict."""
    cfg = StationConfig() if job.config_yaml is None else StationConfig.from_yaml_text(job.config_yaml)
    env = make_clear_environment(job.count, job.source, job.objects_arg, job.seed, job.policy,
                                 job.max_picks, cfg, source_options=job.source_options)
    try:
        return clear_table(env, job.seed, wall_limit_s=job.wall_limit_s).to_dict()
    except RuntimeError as e:        # the simulator gave up while placing (a table of its own)
        names = [o.name for o in env.station.objects]
        return ClearResult(job.source, job.policy, job.seed, names, stop_reason="error",
                           message=f"{type(e).__name__} while placing the objects: {e}").to_dict()


def result_from_dict(d: dict) -> ClearResult:
    return ClearResult(**{k: d[k] for k in ClearResult.__dataclass_fields__})


def clear_tables(jobs: list[ClearJob], workers: int = 1, ray_address: str | None = None,
                 progress: bool = True) -> list[ClearResult]:
    """Every table of ``jobs`` (serially, in ``workers`` processes or as Ray tasks); results in
    job order, the same whatever the number of workers or where they ran."""
    t0 = time.perf_counter()
    out: list[ClearResult | None] = [None] * len(jobs)
    # Each table in a fresh worker process: one process clearing table after table of scanned
    # objects grew by about 1.5 GB a table (13 GB after seven, then the kernel killed it).
    for n, (i, d) in enumerate(map_jobs(clear_job, jobs, workers, ray_address=ray_address,
                                        maxtasksperchild=1, isolate=len(jobs) > 1), 1):
        out[i] = r = result_from_dict(d)
        if progress:
            print(f"[clear {n}/{len(jobs)} {time.perf_counter() - t0:6.1f}s] seed {r.seed}: "
                  f"{len(r.cleared)}/{len(r.objects)} cleared in {r.n_picks} picks, stopped: "
                  f"{r.stop_reason}", file=sys.stderr, flush=True)
    return out


def clear_total(results: list[ClearResult]) -> dict:
    """Totals over several tables."""
    placed = sum(len(r.objects) for r in results)
    cleared = sum(len(r.cleared) for r in results)
    picks = sum(r.n_picks for r in results)
    failures: dict[str, int] = {}
    stops: dict[str, int] = {}
    for r in results:
        for k, v in r.failures.items():
            failures[k] = failures.get(k, 0) + v
        stops[r.stop_reason] = stops.get(r.stop_reason, 0) + 1
    all_picks = [p for r in results for p in r.picks]
    return {"tables": len(results), "seeds": [r.seed for r in results], "n_objects": placed,
            "n_cleared": cleared, "cleared_fraction": cleared / max(placed, 1),
            "cleared_rate": rate_record(cleared, placed), "n_picks": picks,
            "pick_success": rate_record(sum(1 for p in all_picks if p["outcome"] == "cleared"), picks),
            "by_objects_on_table": by_objects_on_table(all_picks),
            "picks_per_object": picks / cleared if cleared else None, "failures": failures,
            "lost": sum(len(r.lost) for r in results), "stop_reasons": stops}


def print_clear_total(results: list[ClearResult]) -> None:
    print_table(f"Clearing {len(results)} tables (per seed)", [
        {"seed": r.seed, "cleared": f"{len(r.cleared)} / {len(r.objects)}", "picks": r.n_picks,
         "pick success [95 % CI]": format_rate(r.pick_success),
         "failed picks": ", ".join(f"{k}: {v}" for k, v in r.failures.items()) or "none",
         "lost": len(r.lost), "stopped because": r.stop_reason} for r in results])
    print()
    t = clear_total(results)
    print_table("Total (rates: Wilson 95 % interval)", [
        {"measure": "objects cleared", "value": f"{t['n_cleared']} / {t['n_objects']}: "
                                                  f"{format_rate(t['cleared_rate'])}"},
        {"measure": "picks", "value": t["n_picks"]},
        {"measure": "picks that cleared an object", "value": _count_rate(t["pick_success"])},
        {"measure": "picks per cleared object",
         "value": "-" if t["picks_per_object"] is None else f"{t['picks_per_object']:.2f}"},
        {"measure": "failed picks", "value": ", ".join(f"{k}: {v}" for k, v in t["failures"].items()) or "none"},
        {"measure": "objects lost (off the table)", "value": t["lost"]},
        {"measure": "stopped because", "value": ", ".join(f"{k}: {v}" for k, v in t["stop_reasons"].items())},
    ])
    print()
    print_table("Pick attempts by objects on the table (when planned)",
                _on_table_rows(t["by_objects_on_table"]))


def _count_rate(rec: dict) -> str:
    return f"{rec['successes']} / {rec['n']}: {format_rate(rec)}"


def print_clear(res: ClearResult) -> None:
    print_table(f"Clearing the table (source: {res.source}, policy: {res.policy}, seed {res.seed}; "
                "rates: Wilson 95 % interval)", [
        {"measure": "objects cleared", "value": f"{len(res.cleared)} / {len(res.objects)}: "
                                                  f"{format_rate(res.cleared_rate)}"},
        {"measure": "picks", "value": res.n_picks},
        {"measure": "picks that cleared an object", "value": _count_rate(res.pick_success)},
        {"measure": "picks per cleared object",
         "value": "-" if res.picks_per_object is None else f"{res.picks_per_object:.2f}"},
        {"measure": "failed picks", "value": ", ".join(f"{k}: {v}" for k, v in res.failures.items()) or "none"},
        {"measure": "objects lost (off the table)", "value": ", ".join(res.lost) or "none"},
        {"measure": "stopped because", "value": res.stop_reason},
    ])
    print()
    print_table("Pick attempts by objects on the table (when planned)",
                _on_table_rows(by_objects_on_table(res.picks)))
    print()
    print_table("Picks", [{"pick": i + 1, "outcome": p["outcome"], "object": ", ".join(p["cleared"]),
                           "on table": p.get("n_on_table"),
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
