"""Faults: ``dataset`` and ``train`` killed with SIGKILL and resumed give what an uninterrupted run
gives; a job whose worker process dies or hangs is recorded, and the pool goes on.

The kills are real (``kill -9`` of a ``python -m station.cli ...`` subprocess at a moment drawn
by a seeded RNG, after it wrote something and before it finished)."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _cli(args, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "station.cli", *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=timeout)


def _kill_when(args, cwd: Path, ready, done, rng: random.Random, timeout: float = 120,
               sig: int = signal.SIGKILL) -> str:
    """Start the command, wait until ``ready()`` (it wrote something), wait a random moment more,
    send ``sig`` (SIGKILL, or SIGINT: Ctrl-C, exit status 130); fails if it finished (``done()``)
    first. Its stdout."""
    p = subprocess.Popen([sys.executable, "-m", "station.cli", *args], cwd=cwd, env=_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + timeout
    try:
        while not ready():
            assert p.poll() is None, f"exited ({p.returncode}) before the kill: {p.stderr.read()}"
            assert time.monotonic() < t_end, "nothing written in time"
            time.sleep(0.02)
        time.sleep(rng.uniform(0.0, 0.4))
        assert not done(), "it finished before the kill"
        os.kill(p.pid, sig)
        out, _ = p.communicate(timeout=60)
        assert p.returncode == (-signal.SIGKILL if sig == signal.SIGKILL else 130)
        return out
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def _tree(root: Path) -> dict[str, bytes]:
    """Every file but the card's wall times (generation_runs.json, CARD.md: they differ run to run)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name not in ("generation_runs.json", "CARD.md")}


# ---- (a) dataset ------------------------------------------------------------------------------
def test_dataset_killed_and_resumed_is_byte_identical(tmp_path):
    # explicit options (the generator's defaults may change); the same relative --out in two
    # working directories, so the recorded command and generator settings are the same text
    args = ["dataset", "--scenes", "3", "--views", "2", "--objects", "random", "--seed", "5",
            "--workers", "1", "--out", "X", "--no-progress"]
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    r = _cli(args, a)
    assert r.returncode == 0, r.stderr
    whole = _tree(a / "X")
    n_images = sum(1 for k in whole if k.startswith("images/") and k.endswith("_rgb.png"))
    assert n_images == 6

    images = b / "X" / "images"
    count = lambda: len(list(images.glob("*_rgb.png"))) if images.is_dir() else 0
    _kill_when(args, b, lambda: count() >= 1, lambda: (b / "X" / "manifest.json").is_file(),
               random.Random(5))
    assert 1 <= count() < n_images and not (b / "X" / "manifest.json").exists()
    r = _cli(args, b)
    assert r.returncode == 0, r.stderr
    resumed = _tree(b / "X")
    assert sorted(resumed) == sorted(whole), set(resumed) ^ set(whole)   # no stray temp files
    differ = [k for k in whole if whole[k] != resumed[k]]
    assert not differ, differ


# ---- (b) train ---------------------------------------------------------------------------------
def _log_rows(run: Path) -> list[dict]:
    with open(run / "log.csv", newline="") as f:
        return list(csv.DictReader(f))


def _train_whole(tmp_path: Path) -> tuple[list, list, Path, Path]:
    """A toy run trained without interruption: (its command, its log rows, its folder, the folder
    for the interrupted run)."""
    from perception.datasets.toy import write_toy_dataset

    toy = write_toy_dataset(tmp_path / "toy", n_images=10, seed=3)
    common = ["train", "--data", str(toy), "--split", "image", "--input-size", "128",
              "--batch-size", "2", "--workers", "0", "--threads", "1", "--log-every", "1",
              "--no-eval", "--no-augment", "--epochs", "3", "--warmup", "4", "--seed", "1"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    r = _cli(common + ["--out", str(whole)], tmp_path)
    assert r.returncode == 0, r.stderr
    ref = _log_rows(whole)
    assert len(ref) >= 8
    return common, ref, whole, cut


def _logged_steps(cut: Path) -> int:
    return len((cut / "log.csv").read_text().splitlines()) - 1 if (cut / "log.csv").is_file() else 0


def test_train_killed_and_resumed_goes_on_where_it_was(tmp_path):
    common, ref, whole, cut = _train_whole(tmp_path)
    # a checkpoint after every step (--ckpt-minutes 0); killed once a few steps are logged
    _kill_when(common + ["--out", str(cut), "--ckpt-minutes", "0"], tmp_path,
               lambda: (cut / "last.pt").is_file() and _logged_steps(cut) >= len(ref) // 3,
               lambda: (cut / "model.pt").is_file(), random.Random(7))
    _resumed_run_matches(cut, common, ref, whole, tmp_path)


def test_train_interrupted_with_ctrl_c_saves_and_resumes_where_it_was(tmp_path):
    """No periodic checkpoint is due (the default --ckpt-minutes 5): Ctrl-C itself writes last.pt,
    at the end of the step it interrupted."""
    common, ref, whole, cut = _train_whole(tmp_path)
    out = _kill_when(common + ["--out", str(cut)], tmp_path, lambda: _logged_steps(cut) >= 3,
                     lambda: (cut / "model.pt").is_file(), random.Random(3), sig=signal.SIGINT)
    assert "written; --resume continues from it" in out
    assert not (cut / "model.pt").exists()
    _resumed_run_matches(cut, common, ref, whole, tmp_path)


def test_an_epoch_of_batches_leaves_the_global_rng_alone():
    """The proposal samplers draw from torch's global RNG; an epoch's loader must not, or a run
    resumed mid-epoch (which opens its loader there) differs from the uninterrupted one."""
    from types import SimpleNamespace

    import torch

    from perception.train import epoch_loader

    class Items(list):
        def set_epoch(self, epoch):
            pass

    data = SimpleNamespace(train_set=Items((torch.tensor(i), i) for i in range(8)), n=8, batch_size=2)
    opts = SimpleNamespace(seed=1, workers=0)
    torch.manual_seed(0)
    before = torch.get_rng_state()
    batches = [ids for _, ids in epoch_loader(data, opts, epoch=1, offset=1)]
    assert torch.equal(torch.get_rng_state(), before)
    assert len(batches) == 3 and len(set(sum(batches, []))) == 6   # resumed after one batch


def _resumed_run_matches(cut: Path, common: list, ref: list, whole: Path, tmp_path: Path) -> None:
    """Resume ``cut``: its log and final weights are the uninterrupted run's (``whole``)."""
    import torch

    n = len(ref)
    at_kill = torch.load(cut / "last.pt", weights_only=True)["step"]
    assert 0 < at_kill < n
    r = _cli(common + ["--out", str(cut), "--ckpt-minutes", "0", "--resume"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"resuming {cut / 'last.pt'} at step {at_kill}/" in r.stdout

    rows = {}
    for row in _log_rows(cut):              # steps logged twice (after the checkpoint): the last
        rows[int(row["step"])] = row
    assert sorted(rows) == [int(x["step"]) for x in ref]
    keys = ["loss", "loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_box_reg", "lr"]
    for x in ref:
        y = rows[int(x["step"])]
        assert [x[k] for k in keys] == [y[k] for k in keys], (x["step"], at_kill)

    a = torch.load(whole / "last.pt", weights_only=True)
    b = torch.load(cut / "last.pt", weights_only=True)
    assert a["step"] == b["step"] == n
    for k, v in a["state_dict"].items():
        assert torch.equal(v, b["state_dict"][k]), k
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert all(torch.equal(sa[i]["exp_avg_sq"], sb[i]["exp_avg_sq"]) for i in sa)


# ---- (c) a worker that dies or hangs -----------------------------------------------------------
CRASHY = textwrap.dedent("""
    import os, signal, time

    def job(x):
        if x == "segv":
            os.kill(os.getpid(), signal.SIGSEGV)      # a segfault in native code
        if x == "oom":
            os.kill(os.getpid(), signal.SIGKILL)      # what the out-of-memory killer does
        if x == "hang":
            time.sleep(3600)
        if x == "pid":
            return os.getpid()
        return x
""")


def _run_pool(tmp_path, body: str, timeout: float = 120.0) -> dict:
    """``body`` in a fresh interpreter (its own session: a hung pool and its workers are killed
    at ``timeout``); returns the JSON it prints last. The timeout only has to tell a hang from a
    slow start: every worker imports ``station`` (torchvision first, 3-6 s idle), and on 2 cores
    shared with two trainings and a clearing run one pool of these took 24-38 s (2026-12-21)."""
    (tmp_path / "crashy.py").write_text(CRASHY)
    script = "import json, sys\nimport crashy\nfrom station.runtime import jobs\n" + textwrap.dedent(body)
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env["PYTHONPATH"]])
    p = subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        pytest.fail(f"map_jobs hung for {timeout:.0f} s after a worker died")
    assert p.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def test_a_dead_worker_never_hangs_the_pool(tmp_path):
    res = _run_pool(tmp_path, """
        try:
            out = dict(jobs.map_jobs(crashy.job, ["a", "segv", "b"], workers=2))
            print(json.dumps({"raised": None, "out": out}))
        except Exception as e:
            print(json.dumps({"raised": type(e).__name__, "message": str(e)}))
    """)
    assert res["raised"] == "JobLostError", res
    assert "job 1" in res["message"] and "SIGSEGV" in res["message"]


def test_dead_and_hung_jobs_are_recorded_and_the_rest_run(tmp_path):
    res = _run_pool(tmp_path, """
        out = {}
        for i, r in jobs.map_jobs(crashy.job, ["a", "segv", "b", "oom", "hang", "c"], workers=2,
                                  failures="yield", job_timeout_s=5.0):
            out[i] = r if isinstance(r, str) else {"kind": r.kind, "message": r.message}
        print(json.dumps(out))
    """)
    assert [res[k] for k in ("0", "2", "5")] == ["a", "b", "c"]
    assert res["1"]["kind"] == "error" and "SIGSEGV" in res["1"]["message"]
    assert res["3"]["kind"] == "error" and "SIGKILL" in res["3"]["message"]
    assert res["4"]["kind"] == "timeout" and "5" in res["4"]["message"]


def test_a_terminated_command_stops_its_workers(tmp_path):
    """SIGTERM to a command running a pool (as `kill` or a scheduler sends it): exit status 143,
    one line, and no worker process left running its job."""
    (tmp_path / "crashy.py").write_text(CRASHY)
    script = textwrap.dedent("""
        import sys
        import crashy
        from station.commands import common
        from station.runtime import jobs

        def body():
            for i, r in jobs.map_jobs(crashy.job, ["pid", "pid", "hang", "hang"], workers=2):
                print(r, flush=True)
        sys.exit(common.run("t", body))
    """)
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env["PYTHONPATH"]])
    p = subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        pids = {int(p.stdout.readline()), int(p.stdout.readline())}   # both workers are up
        time.sleep(1.0)                                                # and in their hung job
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=20)
        time.sleep(0.5)
        alive = [pid for pid in pids if os.path.exists(f"/proc/{pid}") and
                 "zombie" not in open(f"/proc/{pid}/status").read().lower()]
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)       # whatever is left of the group (a failed run)
        except ProcessLookupError:
            pass
    assert p.returncode == 143 and err.strip() == "t: terminated", err
    assert not alive, f"worker processes {alive} outlived the terminated command"


# ---- soak bookkeeping (the trials themselves are stubbed: a real soak is `grasp-station soak`) ---
def test_soak_plan_is_per_index_and_resume_skips_done_trials(tmp_path, monkeypatch):
    from station.trials import soak

    calls = []

    def fake_run(self, t):          # what SoakRunner.run returns: a record, failures included
        calls.append(t.index)
        reason = "error" if t.index == 3 else ("success" if t.index % 2 else "missed")
        return {"trial": t.index, "kind": t.kind, "count": t.count, "mode": t.mode,
                "source": t.source, "policy": t.policy, "seed": t.seed, "objects": [],
                "reason": reason, "message": "boom" if reason == "error" else "", "wall_s": t.index}

    monkeypatch.setattr(soak.SoakRunner, "run", fake_run)
    opts = soak.SoakOptions(trials=4, seed=3, kinds=("household", "random"), jsonl=str(tmp_path / "s.jsonl"),
                            json=str(tmp_path / "s.json"), progress=False, workers=0)
    a = soak.plan_trial(opts, 7, 0)
    assert a == soak.plan_trial(opts, 7, 0)            # a pure function of (seed, k)
    assert 1 <= a.count <= 10 and a.policy in soak.POLICIES and a.source in soak.DEFAULT_SOURCES
    soak.run_soak(opts)
    # killed mid-write: a torn last line is dropped, the trial runs again
    with open(opts.jsonl, "a") as f:
        f.write('{"trial": 4, "kind"')
    calls.clear()
    s = soak.run_soak(dataclasses.replace(opts, trials=6, resume=True))
    assert calls == [4, 5]
    assert s["trials"] == 6 and s["outcomes"] == {"missed": 3, "success": 2, "error": 1}
    assert s["failure_reasons"]["error"] == 1 and s["errors"][0]["trial"] == 3
    assert [r["trial"] for r in s["slowest"]][:2] == [5, 4]
    assert json.loads((tmp_path / "s.json").read_text())["summary"]["trials"] == 6
    with pytest.raises(ValueError, match="other settings"):
        soak.run_soak(dataclasses.replace(opts, seed=4, resume=True))


def test_soak_workers_are_recycled_and_a_lost_trial_is_recorded(tmp_path):
    """Real trials in spawned workers, each replaced after 2: trials 0-1 share a process, 2 gets a
    new one, and the memory summary is per worker. A worker's death becomes the trial's record."""
    from station.runtime.jobs import JobFailure
    from station.trials import soak

    opts = soak.SoakOptions(trials=3, seed=0, kinds=("random",), sources=("oracle",), max_count=1,
                            jsonl=str(tmp_path / "s.jsonl"), json=str(tmp_path / "s.json"),
                            progress=False, workers=1, recycle_every=2)
    s = soak.run_soak(opts)
    _, recs = soak.read_jsonl(tmp_path / "s.jsonl")
    recs.sort(key=lambda r: r["trial"])
    assert [r["worker_trial"] for r in recs] == [1, 2, 1]
    assert recs[0]["worker"] == recs[1]["worker"] != recs[2]["worker"] != os.getpid()
    assert s["trials"] == 3 and "error" not in s["outcomes"], s["errors"]
    assert s["memory"]["workers"] == 2 and s["memory"]["longest_worker_trials"] == 2
    t = soak.SoakRunner(opts).plan(1)
    lost = soak.lost_record(t, JobFailure("error", "worker process died of SIGSEGV"))
    assert lost["reason"] == "error" and "SIGSEGV" in lost["message"] and lost["trial"] == 1
    assert soak.summary([*recs[:1], lost], opts)["errors"][0]["trial"] == 1
