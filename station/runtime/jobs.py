"""``map_jobs``: run picklable jobs through a function, serially, in spawned worker processes, or
as Ray tasks on a cluster.

The one place where the station fans work out (dataset scenes, pick trials, table clearings).
Results come back as an iterator of ``(index, result)`` in completion order; callers that need job
order sort by index, so what they write does not depend on the number of workers or on where the
jobs ran. Local workers are spawned (not forked: Drake and VTK state must not be shared) and keep
module-level caches between jobs (a worker reuses its station), ``maxtasksperchild`` bounds their
memory. A local worker that dies (segfault, out-of-memory kill) or runs a job past
``job_timeout_s`` is replaced and the other jobs go on; the lost job raises ``JobLostError`` or,
with ``failures="yield"``, comes back as a ``JobFailure`` (kind "error" or "timeout", the cause).

``ray_address`` sends each job as a Ray task instead (Ray is imported only then: the optional
extra ``cluster``): ``"local"`` starts a Ray instance on this machine with ``workers`` CPUs,
``"auto"`` joins the cluster this node belongs to (``ray start``), ``"ray://HOST:10001"`` connects
to a head node as a Ray client. Only the function's name and the job (seeds and config) travel;
the worker builds what it needs and keeps its module-level caches, since Ray reuses its worker
processes. A task whose worker process died (crash, out of memory, node lost) is retried
``retries`` times; an exception raised by the job itself is not retried and is raised here, as in
the local path. Jobs run in the driver's working directory where the node has it (relative paths
mean the same as locally; on a cluster that needs shared storage mounted at the same path).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Literal

RAY_RETRIES = 3


class JobLostError(RuntimeError):
    """A job's worker process died (crash, out of memory, node lost) or hung past its limit."""


@dataclass(frozen=True)
class JobFailure:
    """A job that did not return: its worker died (``error``) or ran past the limit (``timeout``)."""

    kind: Literal["error", "timeout"]
    message: str


def map_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int = 1, *,
             ordered: bool = False, maxtasksperchild: int | None = None,
             ray_address: str | None = None, retries: int = RAY_RETRIES,
             failures: Literal["raise", "yield"] = "raise",
             job_timeout_s: float | None = None, isolate: bool = False) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(jobs[index]))`` for every job.

    ``workers <= 1`` runs in this process (no pickling, a debugger works; no protection from a
    crash or a hang) unless ``isolate``: then even one job runs in a spawned worker. ``ordered``
    yields in job order; otherwise in completion order. An exception raised by a job is raised
    here. A lost job (its worker died or ran past ``job_timeout_s``) raises ``JobLostError``, or
    with ``failures="yield"`` is yielded as a ``JobFailure``. With ``ray_address`` every job is a
    Ray task, whatever ``workers`` (see the module docstring).
    """
    indexed: list[tuple[int, Any]] = list(enumerate(jobs))
    if ray_address:
        yield from _ray_map(fn, indexed, workers, ordered, maxtasksperchild, ray_address, retries)
        return
    if not isolate and (workers <= 1 or len(indexed) <= 1):
        for i, job in indexed:
            yield i, fn(job)
        return
    results = _pool_map(fn, indexed, max(1, workers), maxtasksperchild, failures, job_timeout_s)
    yield from (_in_order(results) if ordered else results)


def _in_order(results: Iterable[tuple[int, Any]]) -> Iterator[tuple[int, Any]]:
    waiting: dict[int, Any] = {}
    next_out = 0
    for i, r in results:
        waiting[i] = r
        while next_out in waiting:
            yield next_out, waiting.pop(next_out)
            next_out += 1


# ---------------------------------------------------------------------------------------------
# The local pool: one spawned process per slot, one job at a time, watched by the parent
# ---------------------------------------------------------------------------------------------
def _worker_main(conn, fn: Callable[[Any], Any]) -> None:
    while True:
        msg = conn.recv()
        if msg is None:
            return
        i, job = msg
        conn.send(("started", i, None))     # the job's clock starts now (not at the spawn)
        try:
            out = (True, fn(job))
        except BaseException as e:  # noqa: BLE001 - sent to the parent, raised there
            out = (False, e)
        try:
            conn.send(("done", i, out))
        except Exception as e:  # noqa: BLE001 - an unpicklable result or exception
            conn.send(("done", i, (False, RuntimeError(f"{type(e).__name__}: {e}"))))


class _Slot:
    """One worker process and the job it runs."""

    def __init__(self, ctx, fn):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, fn), daemon=True)
        self.proc.start()
        child.close()
        self.job: int | None = None
        self.t0 = 0.0
        self.done = 0

    def start(self, i: int, job: Any) -> None:
        self.job, self.t0 = i, float("inf")       # running from its "started" message on
        self.conn.send((i, job))

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.proc.kill()
        else:
            try:
                self.conn.send(None)
            except OSError:
                pass
        self.proc.join(5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def _death(proc) -> str:
    code = proc.exitcode
    if code is not None and code < 0:
        try:
            return f"its worker process died of {signal.Signals(-code).name}"
        except ValueError:
            pass
    return f"its worker process exited with status {code}"


def _pool_map(fn, indexed, workers: int, maxtasksperchild, failures, job_timeout_s):
    ctx = mp.get_context("spawn")
    todo = deque(indexed)
    slots = [_Slot(ctx, fn) for _ in range(min(workers, len(indexed)))]

    def lost(slot: _Slot, failure: JobFailure):
        i = slot.job
        slot.job = None
        if failures == "raise":
            raise JobLostError(f"job {i}: {failure.message}")
        return i, failure

    try:
        while True:
            for k, slot in enumerate(slots):
                if slot.job is None and todo:
                    if maxtasksperchild and slot.done >= maxtasksperchild:
                        slot.stop()
                        slots[k] = slot = _Slot(ctx, fn)
                    slot.start(*todo.popleft())
            busy = [s for s in slots if s.job is not None]
            if not busy:
                return
            limit = None
            if job_timeout_s:
                limit = min(1.0, max(0.0, min(s.t0 + job_timeout_s for s in busy) - time.monotonic()))
            ready = set(wait([s.conn for s in busy] + [s.proc.sentinel for s in busy], limit))
            for k, slot in enumerate(slots):
                if slot.job is None:
                    continue
                if slot.conn in ready:
                    try:
                        what, i, out = slot.conn.recv()
                    except (EOFError, OSError):
                        what = None
                    if what == "started":
                        slot.t0 = time.monotonic()
                        continue
                    if what == "done":
                        slot.job, slot.done = None, slot.done + 1
                        ok, value = out
                        if not ok:
                            raise value
                        yield i, value
                        continue
                if slot.proc.sentinel in ready or not slot.proc.is_alive():
                    slot.proc.join()
                    failure = JobFailure("error", _death(slot.proc))
                elif job_timeout_s and time.monotonic() - slot.t0 > job_timeout_s:
                    slot.stop(kill=True)
                    failure = JobFailure("timeout", f"ran past {job_timeout_s:g} s wall time")
                else:
                    continue
                slot.conn.close()
                slots[k] = _Slot(ctx, fn)
                yield lost(slot, failure)
    finally:
        for slot in slots:
            slot.stop(kill=slot.job is not None)


def in_job_order(results: Iterable[tuple[int, Any]], n: int) -> list[Any]:
    """Results of ``map_jobs`` as a list in job order."""
    out: list[Any] = [None] * n
    for i, r in results:
        out[i] = r
    return out


# ---------------------------------------------------------------------------------------------
# Ray
# ---------------------------------------------------------------------------------------------
def _run_job(fn: Callable[[Any], Any], job: Any, cwd: str) -> Any:
    """One job inside a Ray worker, in the driver's working directory if this node has it."""
    if cwd and os.getcwd() != cwd and os.path.isdir(cwd):
        os.chdir(cwd)
    return fn(job)


def connect_ray(address: str, workers: int = 1):
    """Ray, initialised once per process: ``local`` (a local instance of ``workers`` CPUs),
    ``auto`` or ``ray://HOST:PORT``. One line on stderr says where; worker output stays quiet."""
    import logging

    import ray

    if ray.is_initialized():
        return ray
    kw: dict = {"include_dashboard": False, "log_to_driver": False,
                "logging_level": logging.WARNING, "configure_logging": True}
    if address == "local":
        ray.init(num_cpus=max(1, int(workers)), object_store_memory=256 * 2**20, **kw)
    else:
        ray.init(address=address, **kw)
    cpus = int(ray.cluster_resources().get("CPU", 0))
    where = "a local Ray instance" if address == "local" else f"Ray at {address}"
    print(f"ray: connected to {where} ({cpus} CPUs, {len(ray.nodes())} node(s))",
          file=sys.stderr, flush=True)
    return ray


def _ray_map(fn, indexed, workers, ordered, maxtasksperchild, address, retries):
    ray = connect_ray(address, workers)
    from ray.exceptions import RayTaskError

    remote = ray.remote(num_cpus=1, max_retries=int(retries), retry_exceptions=False,
                        max_calls=int(maxtasksperchild or 0))(_run_job)
    cwd = os.getcwd()
    fn_ref = ray.put(fn)
    # a bounded window of tasks in flight (10^6 jobs are not all submitted at once), in job order
    window = max(16, 4 * int(ray.cluster_resources().get("CPU", 1)))
    todo = iter(indexed)
    pending: dict = {}                    # ObjectRef -> job index
    done: dict[int, Any] = {}             # ordered: finished results waiting for their turn
    next_out = 0

    def submit() -> None:
        for i, job in todo:
            pending[remote.remote(fn_ref, job, cwd)] = i
            if len(pending) >= window:
                return

    submit()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                i = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayTaskError as e:        # the job raised: its own exception, as locally
                    cause = getattr(e, "cause", None)
                    raise (cause if isinstance(cause, BaseException) else e) from None
                except ray.exceptions.RayError as e:   # the worker died more than `retries` times
                    raise JobLostError(f"job {i}: its worker died {int(retries) + 1} time(s) "
                                       f"({type(e).__name__}: {str(e).splitlines()[0][:200]})") from None
                if ordered:
                    done[i] = result
                else:
                    yield i, result
            while ordered and next_out in done:
                yield next_out, done.pop(next_out)
                next_out += 1
            submit()
    finally:
        for ref in pending:                      # stopped early (error, Ctrl-C): cancel the rest
            ray.cancel(ref, force=True)
