"""The soak run: many randomised closed-loop trials in long-lived worker processes, every failure recorded.

``run_soak(SoakOptions(trials=1000, seed=0))``: trial ``k`` draws its parameters from
``default_rng([seed, k])`` only (so a resumed run draws the same trials): the object kind
(household, random shapes, user mesh files (station/objects/sample_meshes.py), category instances
when station.objects has them), the count (1-``max_count``), the grasp source and the policy, and
the placement seed. One object: a closed-loop pick trial (station/trials/driver.py with the
closed-loop executor); more: a table clearing into the bin (station/trials/clearing.py). Nothing a
trial does ends the run: an exception anywhere (objects, build, trial) becomes the trial's
``error`` record with its traceback.

Where trials run: ``workers`` spawned processes (station/runtime/jobs.py), each replaced after
``recycle_every`` trials. pydrake never frees a diagram that holds a Python ``LeafSystem`` (about
9 MB per closed-loop diagram, Drake issues #22515 / #23161), so one process running 1,000 trials
would grow by gigabytes; a recycled worker stays bounded. A worker that dies (segfault, out of
memory) loses only its trial, recorded as ``error`` with the signal; one that hangs past the
trial's wall limit (plus start-up) is killed, the trial recorded as ``timeout``. ``workers=0``
runs every trial in this process (a debugger works; nothing is isolated or recycled).

Results: one JSON line per trial appended to ``jsonl`` (resumed by trial index), and a summary
(``summary(...)``: outcome histogram, failure reasons, per-mode timing, the slowest trials, the
process's resident memory: first, last, peak and growth) written to ``json``.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import resource
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

OBJECT_KINDS = ("household", "random", "user", "category")
POLICIES = ("top1", "center")
DEFAULT_SOURCES = ("oracle", "geometric")
USER_MESH_VARIANTS = 3            # seeds of write_user_mesh_files: 5 kinds x 3 = 15 files


def category_maker():
    """(category_object, the classes of scenes and pick trials): a resumed soak draws what it drew."""
    from station.objects import category_object
    from station.objects.resolve import SCENE_CATEGORIES

    return category_object, tuple(SCENE_CATEGORIES)


@dataclass
class SoakOptions:
    trials: int = 1000
    seed: int = 0
    max_count: int = 10
    kinds: tuple = OBJECT_KINDS
    sources: tuple = DEFAULT_SOURCES
    policies: tuple = POLICIES
    multi_fraction: float = 0.5          # chance a trial is a table of 2..max_count (else 1)
    wall_limit_s: float = 300.0          # per object on the table (a pick trial: one object)
    mesh_dir: str | None = None          # user mesh files (default: <cache>/soak-meshes)
    jsonl: str = "out/soak.jsonl"
    json: str | None = "out/soak.json"
    resume: bool = False
    rss_every: int = 1                   # sample the resident memory every N trials
    workers: int = 1                     # spawned worker processes (0: run in this process)
    recycle_every: int = 50              # trials per worker process before it is replaced
    progress: bool = True
    config_yaml: str | None = None


@dataclass(frozen=True)
class SoakTrial:
    """What trial ``index`` runs: drawn from ``default_rng([seed, index])`` only."""
    index: int
    kind: str
    count: int
    source: str
    policy: str
    seed: int                            # placement (and object) seed
    picks: tuple = ()                    # user: file numbers; category: (category, instance)

    @property
    def mode(self) -> str:
        return "pick" if self.count == 1 else "clear"

    def record(self, reason: str, message: str, phase: str) -> dict:
        """The start of this trial's JSONL record (what it was, and how it ended so far)."""
        return {"trial": self.index, "kind": self.kind, "count": self.count, "mode": self.mode,
                "source": self.source, "policy": self.policy, "seed": self.seed, "objects": [],
                "reason": reason, "message": message, "phase": phase}


def plan_trial(opts: SoakOptions, index: int, n_user_files: int,
               categories: tuple = ()) -> SoakTrial:
    rng = np.random.default_rng([int(opts.seed), int(index)])
    kind = str(opts.kinds[rng.integers(len(opts.kinds))])
    max_count = max(1, min(int(opts.max_count), 10))
    count = 1 if (max_count == 1 or rng.random() >= opts.multi_fraction) else int(rng.integers(2, max_count + 1))
    source = str(opts.sources[rng.integers(len(opts.sources))])
    policy = str(opts.policies[rng.integers(len(opts.policies))])
    seed = int(rng.integers(2**31 - 1))
    picks: tuple = ()
    if kind == "user":
        count = min(count, n_user_files)
        picks = tuple(int(i) for i in rng.choice(n_user_files, size=count, replace=False))
    elif kind == "category":
        picks = tuple((str(categories[rng.integers(len(categories))]), int(rng.integers(0, 200)))
                      for _ in range(count))
        seen, uniq = set(), []
        for p in picks:                          # distinct instances (their ids must differ)
            if p not in seen:
                seen.add(p)
                uniq.append(p)
        picks, count = tuple(uniq), len(uniq)
    return SoakTrial(index, kind, count, source, policy, seed, picks)


def rss_mb() -> float:
    """This process's resident memory now (VmRSS), MB; the peak (ru_maxrss) where /proc is not."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class SoakRunner:
    """The long-lived worker: user mesh files, grasp sources and the config, kept across trials."""

    def __init__(self, opts: SoakOptions):
        from station.sim.config import StationConfig

        self.opts = opts
        self.config = (StationConfig() if opts.config_yaml is None
                       else StationConfig.from_yaml_text(opts.config_yaml))
        self.category_object, self.categories = (category_maker() if "category" in opts.kinds
                                                 else (None, ()))
        self.user_files: list[Path] = []
        if "user" in opts.kinds:
            from station.objects import cache_root
            from station.objects.sample_meshes import write_user_mesh_files

            d = Path(opts.mesh_dir) if opts.mesh_dir else cache_root() / "soak-meshes"
            for v in range(USER_MESH_VARIANTS):
                self.user_files += list(write_user_mesh_files(d, seed=v).values())
        self._sources: dict = {}

    def plan(self, index: int) -> SoakTrial:
        return plan_trial(self.opts, index, len(self.user_files), self.categories)

    def source(self, name: str):
        from station.loop.sources import make_source

        if name not in self._sources:
            self._sources[name] = make_source(name, seed=self.opts.seed)
        return self._sources[name]

    def specs(self, t: SoakTrial) -> list:
        from station.objects import load_user_meshes, resolve_objects

        if t.kind in ("household", "random"):
            return resolve_objects(t.kind, t.count, t.seed)
        if t.kind == "user":
            return load_user_meshes([self.user_files[i] for i in t.picks])
        if t.kind == "category":
            return [self.category_object(c, i, seed=0) for c, i in t.picks]
        raise ValueError(f"unknown object kind {t.kind!r}")

    def run(self, t: SoakTrial) -> dict:
        rec = t.record("error", "", "objects")
        w0 = time.perf_counter()
        try:
            specs = self.specs(t)
            rec["objects"] = [s.name for s in specs]
            rec["phase"] = "build"
            if t.mode == "pick":
                self._pick(t, specs, rec, w0)
            else:
                self._clear(t, specs, rec, w0)
            rec["phase"] = "done"
        except Exception as e:  # noqa: BLE001 - the soak records every failure and goes on
            rec["reason"] = "timeout" if isinstance(e, TimeoutError) else "error"
            rec["message"] = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}"
        rec["wall_s"] = time.perf_counter() - w0
        return rec

    def _pick(self, t: SoakTrial, specs, rec: dict, w0: float) -> None:
        from station.trials.driver import run_trial
        from station.trials.executors import ClosedLoopExecutor

        ex = ClosedLoopExecutor(self.config, specs, source=self.source(t.source), policy=t.policy)
        rec["build_s"] = ex.build_s
        rec["phase"] = "trial"
        left = max(1.0, self.opts.wall_limit_s - (time.perf_counter() - w0))
        r = run_trial(ex, self.source(t.source), 0, trial=t.index, seed=self.opts.seed,
                      policy=t.policy, source_name=t.source, wall_limit_s=left,
                      placement_seed=t.seed)
        rec.update(reason=str(r.reason), success=bool(r.success), detected=r.detected,
                   message=r.message, n_grasps=r.n_grasps,
                   sim_s=float(r.timing.get("sim_s", 0.0)), trial_wall_s=float(r.timing.get("wall_s", 0.0)))

    def _clear(self, t: SoakTrial, specs, rec: dict, w0: float) -> None:
        from station.loop.environment import ClosedLoopPickEnvironment
        from station.loop.pick_fsm import PickParams
        from station.sim.bin import BinSpec
        from station.trials.clearing import clear_table

        cfg = self.config.with_scene(count=t.count, seed=t.seed)
        env = ClosedLoopPickEnvironment(cfg, specs, self.source(t.source), policy=t.policy,
                                        params=PickParams(place=True, max_picks=2 * t.count),
                                        bin_spec=BinSpec())
        rec["build_s"] = env.build_s
        rec["phase"] = "trial"
        left = max(1.0, self.opts.wall_limit_s * t.count - (time.perf_counter() - w0))
        r = clear_table(env, t.seed, wall_limit_s=left)
        n = len(r.objects)
        if r.stop_reason == "error":
            reason = "error"
        elif r.stop_reason == "wall time limit":
            reason = "timeout"
        elif len(r.cleared) == n:
            reason = "cleared"
        else:
            reason = "partly cleared" if r.cleared else "none cleared"
        rec.update(reason=reason, stop_reason=r.stop_reason, message=r.message,
                   n_cleared=len(r.cleared), n_picks=r.n_picks, pick_failures=r.failures,
                   lost=list(r.lost), sim_s=float(r.timing.get("sim_s", 0.0)))


# ---- worker processes ---------------------------------------------------------------------------
WORKER_STARTUP_S = 120.0                  # a fresh worker imports torch + Drake first
_WORKER: dict = {}                        # this process's SoakRunner and trial count


def soak_job(job: tuple[SoakOptions, int]) -> dict:
    """One trial in a worker process (``map_jobs``); the runner is kept across the worker's trials.
    The record carries the worker's pid, how many trials it has run and its resident memory."""
    import os

    opts, index = job
    if _WORKER.get("opts") != opts:
        _WORKER.update(opts=opts, runner=SoakRunner(opts), n=0)
    runner = _WORKER["runner"]
    rec = runner.run(runner.plan(index))
    _WORKER["n"] += 1
    gc.collect()
    rec.update(worker=os.getpid(), worker_trial=_WORKER["n"], rss_mb=rss_mb())
    return rec


def lost_record(t: SoakTrial, failure) -> dict:
    """The record of trial ``t`` whose worker process died or hung (a ``JobFailure``)."""
    return t.record(failure.kind, f"the trial's {failure.message}", "worker") | {"wall_s": 0.0}


def _trials(opts: SoakOptions, runner: SoakRunner, todo: list[int]):
    """``(trial, record)`` for every index of ``todo``, in completion order."""
    if opts.workers <= 0:
        for n, k in enumerate(todo, 1):
            rec = runner.run(runner.plan(k))
            if n % max(1, opts.rss_every) == 0 or n == len(todo):
                gc.collect()
                rec["rss_mb"] = rss_mb()
            yield k, rec
        return
    from station.runtime.jobs import JobFailure, map_jobs

    for i, rec in map_jobs(soak_job, [(opts, k) for k in todo], opts.workers, isolate=True,
                           maxtasksperchild=opts.recycle_every, failures="yield",
                           job_timeout_s=opts.wall_limit_s * opts.max_count + WORKER_STARTUP_S):
        k = todo[i]
        yield k, (lost_record(runner.plan(k), rec) if isinstance(rec, JobFailure) else rec)


# ---- records, resume, summary ------------------------------------------------------------------
def _header(opts: SoakOptions) -> dict:
    keep = ("seed", "max_count", "kinds", "sources", "policies", "multi_fraction", "config_yaml")
    return {"soak": 1, **{k: (list(v) if isinstance(v, tuple) else v)
                          for k, v in dataclasses.asdict(opts).items() if k in keep}}


def read_jsonl(path: Path) -> tuple[dict | None, list[dict]]:
    """(header, trial records) of a soak's JSONL; a torn last line (killed mid-write) is dropped."""
    if not path.is_file():
        return None, []
    header, recs = None, []
    for line in path.read_text().splitlines():
        try:
            d = json.loads(line)
        except ValueError:
            continue
        if "soak" in d and header is None:
            header = d
        elif "trial" in d:
            recs.append(d)
    return header, recs


def _stats(xs) -> dict:
    xs = sorted(float(x) for x in xs)
    if not xs:
        return {"n": 0}
    q = lambda p: xs[min(len(xs) - 1, int(round(p * (len(xs) - 1))))]
    return {"n": len(xs), "mean": sum(xs) / len(xs), "median": q(0.5), "p90": q(0.9),
            "max": xs[-1], "total": sum(xs)}


def memory_summary(recs: list[dict]) -> dict:
    """Resident memory per worker process (records in trial order; one group without workers):
    each worker's first and last sample, its growth, and the growth per 100 trials of one worker."""
    by_worker: dict = {}
    for r in sorted(recs, key=lambda r: (r.get("worker_trial", 0), r["trial"])):
        if r.get("rss_mb") is not None:
            by_worker.setdefault(r.get("worker", "this process"), []).append(float(r["rss_mb"]))
    vals = [v for vs in by_worker.values() for v in vs]
    info: dict = {"samples": len(vals), "workers": len(by_worker)}
    if not vals:
        return info
    lives = list(by_worker.values())
    growth = [vs[-1] - vs[0] for vs in lives]
    slopes = [100.0 * (vs[-1] - vs[0]) / (len(vs) - 1) for vs in lives if len(vs) > 1]
    info.update(first_mb=lives[0][0], last_mb=lives[-1][-1], peak_mb=max(vals),
                growth_mb=max(growth), growth_mean_per_worker_mb=sum(growth) / len(growth),
                longest_worker_trials=max(len(vs) for vs in lives),
                growth_per_100_trials_mb=sum(slopes) / len(slopes) if slopes else 0.0)
    return info


def summary(recs: list[dict], opts: SoakOptions, wall_s: float | None = None) -> dict:
    hist: dict[str, int] = {}
    by_mode: dict[str, dict[str, int]] = {}
    pick_failures: dict[str, int] = {}
    for r in recs:
        hist[r["reason"]] = hist.get(r["reason"], 0) + 1
        m = by_mode.setdefault(f"{r['mode']}/{r['kind']}", {})
        m[r["reason"]] = m.get(r["reason"], 0) + 1
        for k, v in (r.get("pick_failures") or {}).items():
            pick_failures[k] = pick_failures.get(k, 0) + v
    ok = {"success", "cleared"}
    failures = {k: v for k, v in hist.items() if k not in ok}
    rss_info = memory_summary(recs)
    slow = sorted(recs, key=lambda r: -r.get("wall_s", 0.0))[:10]
    return {
        "trials": len(recs), "seed": opts.seed, "requested": opts.trials,
        "outcomes": dict(sorted(hist.items(), key=lambda kv: -kv[1])),
        "failure_reasons": dict(sorted(failures.items(), key=lambda kv: -kv[1])),
        "by_mode_and_kind": by_mode,
        "clearing_pick_failures": pick_failures,
        "errors": [{"trial": r["trial"], "phase": r.get("phase"), "kind": r["kind"],
                    "objects": r["objects"], "message": r["message"].splitlines()[0][:300]
                    if r["message"] else ""} for r in recs if r["reason"] in ("error", "timeout")],
        "wall_s_per_trial": {m: _stats(r["wall_s"] for r in recs if r["mode"] == m) for m in ("pick", "clear")}
        | {"all": _stats(r["wall_s"] for r in recs)},
        "build_s": _stats(r["build_s"] for r in recs if "build_s" in r),
        "slowest": [{k: r.get(k) for k in ("trial", "mode", "kind", "count", "source", "policy",
                                           "seed", "objects", "reason", "wall_s", "sim_s")} for r in slow],
        "memory": rss_info,
        "wall_s": wall_s,
    }


def print_progress(rec: dict, n: int, total: int, t0: float) -> None:
    msg = rec["message"].splitlines()[0][:80] if rec["message"] and rec["reason"] not in ("success", "cleared") else ""
    extra = f" {rec.get('n_cleared', 0)}/{rec['count']}" if rec["mode"] == "clear" else ""
    print(f"[soak {n}/{total} {time.perf_counter() - t0:7.1f}s] #{rec['trial']} "
          f"{rec['mode']:5s} {rec['kind']:9s} x{rec['count']:<2d} {rec['source']:9s} {rec['policy']:6s}: "
          f"{rec['reason']}{extra} ({rec['wall_s']:.1f} s"
          f"{', rss %.0f MB' % rec['rss_mb'] if 'rss_mb' in rec else ''})"
          f"{' ' + msg if msg else ''}", file=sys.stderr, flush=True)


def run_soak(opts: SoakOptions) -> dict:
    """Run (or, with ``opts.resume``, finish) the soak; returns the summary (also to opts.json)."""
    from perception.reporting import write_json

    jsonl = Path(opts.jsonl)
    jsonl.parent.mkdir(parents=True, exist_ok=True)
    header, done = read_jsonl(jsonl) if opts.resume else (None, [])
    if opts.resume and header is not None and header != _header(opts):
        raise ValueError(f"{jsonl} was written by a soak with other settings; use another "
                         "--jsonl or the same settings to resume")
    done = [r for r in done if r["trial"] < opts.trials]
    have = {r["trial"] for r in done}
    t0 = time.perf_counter()
    runner = SoakRunner(opts)
    mode = "a" if (opts.resume and jsonl.is_file()) else "w"
    recs = list(done)
    with open(jsonl, mode) as f:
        if mode == "w" or header is None:
            f.write(json.dumps(_header(opts)) + "\n")
        todo = [k for k in range(opts.trials) if k not in have]
        if opts.progress and have:
            print(f"soak: resuming, {len(have)} trials done, {len(todo)} to go", file=sys.stderr)
        for k, rec in _trials(opts, runner, todo):
            f.write(json.dumps(rec, default=str) + "\n")
            f.flush()
            recs.append(rec)
            if opts.progress:
                print_progress(rec, len(recs), opts.trials, t0)
    res = summary(sorted(recs, key=lambda r: r["trial"]), opts, time.perf_counter() - t0)
    if opts.json:
        write_json(opts.json, {"command": "soak", "options": dataclasses.asdict(opts), "summary": res})
    return res
