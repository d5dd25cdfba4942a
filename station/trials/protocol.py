"""The paper's physical-grasping protocol: each object alone on the table, N seeded placements.

``run_protocol`` makes every (policy, object, trial) job and runs them in this process or in
``workers`` processes (spawned; each builds its own station per object and reuses it), or as Ray
tasks (``ray_address``, see station/runtime/jobs.py); results come back in job order whatever the
number of workers or where they ran, and are the same.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

from planning.grasp_source import GraspSource
from station.loop.sources import make_source
from station.objects import ObjectSpec, resolve_objects
from station.objects.resolve import SCENE_CATEGORIES
from station.runtime.jobs import JobFailure, map_jobs
from station.sim.config import StationConfig
from station.sim.meshcat import save_recording, start_recording
from station.trials.driver import run_trial
from station.trials.executors import ClosedLoopExecutor, OpenLoopExecutor
from station.trials.judge import PickOutcome, PickTrialResult, trial_seed


def object_set(objects_arg, seed: int, scale: float = 1.0) -> list[ObjectSpec]:
    """The protocol's objects: 'household' (all ten), 'random' (ten, by seed), 'categories' (one
    new instance of each of the 16 classes) or mesh paths (scaled by ``scale``: the config's
    ``scene.object_scale``)."""
    if isinstance(objects_arg, str) and objects_arg in ("household", "random"):
        return resolve_objects(objects_arg, 10, seed)
    if objects_arg == "categories":
        return resolve_objects(objects_arg, len(SCENE_CATEGORIES), seed)
    paths = [objects_arg] if isinstance(objects_arg, str) else list(objects_arg)
    return resolve_objects(paths, len(paths), seed, scale=scale)


def make_executor(closed_loop: bool, config: StationConfig, spec: ObjectSpec, meshcat=None):
    cls = ClosedLoopExecutor if closed_loop else OpenLoopExecutor
    return cls(config, [spec], meshcat)


@dataclass(frozen=True)
class TrialJob:
    obj_index: int
    trial: int
    seed: int
    policy: str
    source: str
    objects_arg: object
    config_yaml: str | None
    wall_limit_s: float
    closed_loop: bool
    source_options: dict | None = None      # e.g. {"weights": path} for a detector source


def _config(config_yaml: str | None) -> StationConfig:
    """The station config a run was given (as YAML text: it crosses process boundaries)."""
    return StationConfig() if config_yaml is None else StationConfig.from_yaml_text(config_yaml)


JOB_STARTUP_S = 120.0    # a fresh worker imports torch + Drake and builds its station first

_WORKER_EXECUTORS: dict = {}
_WORKER_SOURCES: dict[tuple, GraspSource] = {}


def _source_key(job: TrialJob) -> tuple:
    return job.source, tuple(sorted((job.source_options or {}).items()))


def _job(job: TrialJob) -> dict:
    """One trial in a worker process (station per object and source per name kept)."""
    if job.obj_index not in _WORKER_EXECUTORS:
        _WORKER_EXECUTORS.clear()  # one station per worker at a time: memory stays flat
        cfg = _config(job.config_yaml)
        spec = object_set(job.objects_arg, job.seed, cfg.scene.object_scale)[job.obj_index]
        _WORKER_EXECUTORS[job.obj_index] = make_executor(job.closed_loop, cfg, spec)
    executor = _WORKER_EXECUTORS[job.obj_index]
    key = _source_key(job)
    if key not in _WORKER_SOURCES:
        _WORKER_SOURCES[key] = make_source(job.source, seed=job.seed, **(job.source_options or {}))
    r = run_trial(executor, _WORKER_SOURCES[key], 0, job.trial, job.seed, job.policy,
                  job.source, job.wall_limit_s)
    r.timing["build_s"] = executor.build_s
    return r.to_dict()


def run_protocol(objects_arg="household", trials: int = 10, policies=("top1",), source="oracle",
                 seed: int = 0, workers: int = 1, config_yaml: str | None = None,
                 wall_limit_s: float = 120.0, object_filter=None, progress=True,
                 meshcat=None, closed_loop: bool = False, record=None,
                 ray_address: str | None = None, source_options: dict | None = None) -> list[dict]:
    """Every (policy, object, trial) job; results in job order whatever the number of workers.
    ``source_options``: passed to the source's factory (``make_source``), e.g. ``weights``."""
    specs = object_set(objects_arg, seed, _config(config_yaml).scene.object_scale)
    options = {k: v for k, v in (source_options or {}).items() if v is not None} or None
    jobs = [TrialJob(i, k, seed, policy, source, objects_arg, config_yaml, wall_limit_s, closed_loop,
                     options)
            for policy in policies for i, spec in enumerate(specs)
            if not object_filter or any(f in spec.name for f in object_filter)
            for k in range(trials)]
    results: list[dict] = []
    t0 = time.perf_counter()
    if (workers <= 1 and not ray_address) or meshcat is not None:
        src = make_source(source, seed=seed, **(options or {}))
        cfg = _config(config_yaml)
        executor, index = None, None
        for job in jobs:
            if index != job.obj_index:
                executor, index = make_executor(closed_loop, cfg, specs[job.obj_index], meshcat), job.obj_index
            recording = record is not None and not results      # --record: the first trial
            if recording:
                start_recording(executor.station)
            r = run_trial(executor, src, 0, job.trial, seed, job.policy, source, wall_limit_s)
            if recording:
                print(f"recording: {save_recording(executor.station, record)}", file=sys.stderr)
            r.timing["build_s"] = executor.build_s
            results.append(r.to_dict())
            if progress:
                print_progress(results[-1], len(results), len(jobs), t0)
    else:
        # a worker's jobs grouped by object (fewer station builds); re-ordered afterwards
        order = sorted(range(len(jobs)), key=lambda j: (jobs[j].obj_index, jobs[j].policy, jobs[j].trial))
        out: dict[int, dict] = {}
        # a worker that dies (segfault, out of memory) or hangs past the trial's wall-clock limit
        # (plus start-up) loses only its trial: recorded as error / timeout, the run goes on
        for k, r in map_jobs(_job, [jobs[j] for j in order], workers, ordered=True,
                             ray_address=ray_address, failures="yield",
                             job_timeout_s=wall_limit_s + JOB_STARTUP_S):
            if isinstance(r, JobFailure):
                r = lost_trial(jobs[order[k]], specs, r)
            out[order[k]] = r
            if progress:
                print_progress(r, len(out), len(jobs), t0)
        results = [out[j] for j in range(len(jobs))]
    return results


def lost_trial(job: TrialJob, specs: list[ObjectSpec], failure: JobFailure) -> dict:
    """The record of a trial whose worker process died or hung."""
    spec = specs[job.obj_index]
    res = PickTrialResult(spec.name, int(spec.object_id), job.trial,
                          trial_seed(job.seed, spec.object_id, job.trial), job.policy, job.source,
                          reason=PickOutcome.TIMEOUT if failure.kind == "timeout" else PickOutcome.ERROR,
                          message=f"the trial's {failure.message}")
    return res.to_dict()


def print_progress(r: dict, n: int, total: int, t0: float) -> None:
    msg = r["reason"] + ("" if r["success"] else f" ({r['message'].splitlines()[0][:90]})"
                         if r["message"] else "")
    print(f"[{n}/{total} {time.perf_counter() - t0:6.1f}s] {r['policy']:6s} {r['object_name']:24s} "
          f"trial {r['trial']:2d}: {msg}", file=sys.stderr, flush=True)
