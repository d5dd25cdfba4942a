"""Scale-out with Ray (``--ray``): a local Ray instance of 2 CPUs writes what ``--workers 1`` writes.

One Ray instance for the module (started here; ``map_jobs`` joins it instead of starting its own).
Checked: the dataset's files byte for byte, pick trials and table clearings result for result
(timings aside), a worker process that dies is retried and, dying every time, reported; a job's
own exception is raised as locally; and without ``--ray`` Ray is never imported.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")   # installed by the dev extra (pyproject.toml): runs in CI

from station import cli
from station.runtime.jobs import JobLostError, map_jobs

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    import ray.cloudpickle

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning",
             object_store_memory=128 * 2**20)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])   # the tiny jobs below
    yield
    ray.shutdown()


def _files(root: Path) -> dict[str, bytes]:
    """Every file but the generation log and the card (wall times: they differ run to run)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name not in ("generation_runs.json", "CARD.md")}


def _run_in(monkeypatch, where: Path, argv: list[str]) -> None:
    where.mkdir(parents=True)
    monkeypatch.chdir(where)
    assert cli.main(argv) == 0


def test_dataset_on_ray_writes_the_same_bytes(tmp_path, monkeypatch):
    args = ["dataset", "--scenes", "2", "--views", "2", "--objects", "random", "--seed", "3",
            "--out", "data", "--no-progress"]
    _run_in(monkeypatch, tmp_path / "local", [*args, "--workers", "1"])
    _run_in(monkeypatch, tmp_path / "ray", [*args, "--ray", "local"])
    local, remote = _files(tmp_path / "local" / "data"), _files(tmp_path / "ray" / "data")
    assert sorted(local) == sorted(remote) and len(local) == 4 * 4 + 1 + 1 + 4 + 1   # images, manifest, generator, splits, classes
    # the recorded command leaves out how the work was spread: every file is the same bytes
    assert "--workers" not in json.loads(local["manifest.json"])["command"]
    for name in local:
        assert local[name] == remote[name], name


def _without_timing(x):
    if isinstance(x, dict):
        return {k: _without_timing(v) for k, v in x.items()
                if k not in ("timing", "timing_ms", "wall_s") and not k.endswith("_ms")}
    if isinstance(x, list):
        return [_without_timing(v) for v in x]
    return x


def test_pick_on_ray_gives_the_same_trials(tmp_path, monkeypatch):
    args = ["pick", "--source", "oracle", "--only", "stapler", "--trials", "2", "--policy", "top1",
            "--json", "pick.json"]
    _run_in(monkeypatch, tmp_path / "local", [*args, "--workers", "1"])
    _run_in(monkeypatch, tmp_path / "ray", [*args, "--ray", "local"])
    local, remote = (json.loads((tmp_path / d / "pick.json").read_text())["trials"] for d in ("local", "ray"))
    assert [(r["reason"], r["detected"], r["lift_height_m"]) for r in local] == \
           [(r["reason"], r["detected"], r["lift_height_m"]) for r in remote]
    assert _without_timing(local) == _without_timing(remote)
    assert [r["trial"] for r in remote] == [0, 1]


def test_clear_seeds_on_ray_gives_the_same_tables(tmp_path, monkeypatch):
    args = ["clear", "--count", "1", "--source", "oracle", "--seeds", "1", "2", "--json", "clear.json"]
    _run_in(monkeypatch, tmp_path / "local", [*args, "--workers", "1"])
    _run_in(monkeypatch, tmp_path / "ray", [*args, "--ray", "local"])
    local, remote = (json.loads((tmp_path / d / "clear.json").read_text()) for d in ("local", "ray"))
    assert [r["seed"] for r in remote["results"]] == [1, 2]
    assert _without_timing(local["results"]) == _without_timing(remote["results"])
    assert local["total"] == remote["total"]


# ------------------------------------------------------------------ map_jobs: crashes, errors
def _crash_first_time(job):
    marker, value = job
    if not os.path.exists(marker):
        Path(marker).touch()
        os._exit(1)                  # the worker process dies mid-job
    return value * 10


def _always_crash(job):
    os._exit(3)


def _raise(job):
    raise ValueError(f"job says no: {job}")


def test_a_dead_worker_is_retried(tmp_path):
    jobs = [(str(tmp_path / f"m{i}"), i) for i in range(3)]
    assert sorted(map_jobs(_crash_first_time, jobs, 2, ray_address="local")) == [(0, 0), (1, 10), (2, 20)]
    assert all((tmp_path / f"m{i}").exists() for i in range(3))   # each job's worker died once


def test_a_worker_dying_every_time_is_reported(tmp_path):
    with pytest.raises(JobLostError, match=r"job 0: its worker died 2 time"):
        list(map_jobs(_always_crash, [0], 2, ray_address="local", retries=1))


def test_a_jobs_exception_is_raised_not_retried():
    with pytest.raises(ValueError, match="job says no: 7"):
        list(map_jobs(_raise, [7], 2, ray_address="local"))


def test_ordered_results_come_in_job_order():
    assert list(map_jobs(abs, [-3, -1, -2, -5], 2, ordered=True, ray_address="local")) == \
        [(0, 3), (1, 1), (2, 2), (3, 5)]


# ------------------------------------------------------------------ the CLI
def test_ray_with_the_viewer_is_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (["pick", "--source", "oracle", "--ray", "--meshcat"],
                 ["clear", "--source", "oracle", "--ray", "--record", "x.html"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--ray cannot be combined with" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_without_ray_option_ray_is_not_imported():
    code = ("import sys; from station.runtime.jobs import map_jobs; "
            "import station.commands.pick, station.commands.clear, station.commands.dataset_generate; "
            "from station.commands import common; common.ray_address(None); "
            "assert list(map_jobs(abs, [-1, -2], 1)) == [(0, 1), (1, 2)]; "
            "assert 'ray' not in sys.modules, 'ray imported'")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=120)
