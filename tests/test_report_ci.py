"""Success rates with Wilson 95 % intervals (pick and clearing reports) and the peer grasp sources."""

from __future__ import annotations

import json
import sys
import types

import pytest

from station.trials.report import (
    format_rate,
    rate_record,
    source_comparison,
    source_pairs,
    summarize,
    wilson_interval,
)


@pytest.mark.parametrize("k, n, low, high", [
    (8, 10, 0.490, 0.943),
    (0, 10, 0.0, 0.278),
    (10, 10, 0.722, 1.0),
    (1, 2, 0.095, 0.905),
    (87, 100, 0.790, 0.922),
    (50, 100, 0.404, 0.596),
])
def test_wilson_interval_known_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=5e-4) and hi == pytest.approx(high, abs=5e-4)


def test_wilson_interval_ends_and_bad_input():
    assert wilson_interval(0, 7)[0] == 0.0 and wilson_interval(7, 7)[1] == 1.0   # exact, not -1e-17
    assert wilson_interval(0, 0) == (0.0, 1.0)                                    # no information
    for k, n in ((3, 2), (-1, 4), (0, -1)):
        with pytest.raises(ValueError):
            wilson_interval(k, n)


def test_rate_record_and_its_format():
    r = rate_record(8, 10)
    assert r["successes"] == 8 and r["n"] == 10 and r["rate"] == 0.8
    assert (r["ci_low"], r["ci_high"]) == wilson_interval(8, 10)
    assert format_rate(r) == "80.0 % [49.0, 94.3]"
    assert format_rate(rate_record(0, 0)) == "-" and rate_record(0, 0)["rate"] is None
    json.dumps(r)


def _trial(name, policy, ok, det, source="detector", reason=None):
    return {"object_name": name, "policy": policy, "success": ok, "detected": det, "source": source,
            "reason": reason or ("success" if ok else "missed"),
            "timing": {"wall_s": 5.0, "sim_s": 6.0, "cpu_s": 4.0}}


def test_summary_rates_carry_intervals():
    rs = [_trial("household/ball", "top1", True, True), _trial("household/ball", "top1", False, True),
          _trial("household/mouse", "top1", True, True), _trial("household/mouse", "top1", False, False)]
    avg = summarize(rs)["table"][-1]
    assert avg["top1 physical"] == rate_record(2, 4) and avg["top1 detected"] == rate_record(3, 4)


def test_source_pairs_say_whether_the_intervals_overlap(capsys):
    from station.trials.report import print_source_comparison

    rs = ([_trial("household/ball", "top1", i < 9, True, "a") for i in range(10)]
          + [_trial("household/ball", "top1", i < 7, True, "b") for i in range(10)]
          + [_trial("household/ball", "top1", i < 2, False, "c") for i in range(30)])
    pairs = {(p["a"], p["b"], p["measure"]): p for p in source_pairs(rs)}
    assert pairs["a", "b", "physical"]["overlap"]
    assert pairs["a", "b", "physical"]["verdict"] == "intervals overlap: not separated at these trial counts"
    assert not pairs["a", "c", "physical"]["overlap"] and "a is higher" in pairs["a", "c", "physical"]["verdict"]
    assert not pairs["b", "c", "detected"]["overlap"]
    rows = source_comparison(rs)
    assert rows[-1]["a top1 phys"] == rate_record(9, 10)
    print_source_comparison(rs)
    out = capsys.readouterr().out
    assert "90.0 % [59.6, 98.2]" in out and "not separated at these trial counts" in out


def test_pick_seeds_pools_the_trials_of_every_seed_set(tmp_path, monkeypatch, capsys):
    """``pick --seeds 0 1 2``: every seed set runs, the tables pool all trials (one Wilson
    interval over them, not an average of rates), and a row per seed set keeps them apart."""
    import station.commands.pick as pick_cmd
    from station import cli

    ran = []

    def fake_protocol(objects, trials, policies, source, seed, *args, **kwargs):
        ran.append((source, seed))
        return [_trial("household/ball", "center", k < 8 + seed, True, source) for k in range(10)]

    monkeypatch.setattr(pick_cmd, "run_protocol", fake_protocol)
    out = tmp_path / "pick.json"
    assert cli.main(["pick", "--sources", "detector,oracle", "--policy", "center", "--seeds", "0", "1",
                     "2", "--json", str(out)]) == 0
    assert ran == [("detector", 0), ("detector", 1), ("detector", 2),
                   ("oracle", 0), ("oracle", 1), ("oracle", 2)]
    body = json.loads(out.read_text())
    assert len(body["trials"]) == 60 and {t["seed_set"] for t in body["trials"]} == {0, 1, 2}
    assert body["summary"]["table"][-1]["center physical"] == rate_record(27, 30)    # 8 + 9 + 10
    rows = {row["seed"]: row for row in body["by_seed"]}
    assert rows[1]["detector center phys"] == rate_record(9, 10)
    assert rows["pooled"]["oracle center phys"] == rate_record(27, 30)
    assert "seed sets 0, 1, 2 pooled" in capsys.readouterr().out

    before = out.read_text()
    assert cli.main(["pick", "--seeds", "3", "3", "--json", str(out)]) == 2     # one line, nothing written
    assert "given twice" in capsys.readouterr().err and out.read_text() == before


# ---------------------------------------------------------------------- clearing
def _pick(outcome, n_on_table):
    return {"outcome": outcome, "n_on_table": n_on_table, "cleared": ["x"] if outcome == "cleared" else [],
            "n_grasps": 3, "candidate_index": 0, "timing_ms": {"image_to_plan": 1.0}}


def test_clearing_groups_attempts_by_objects_on_the_table(capsys):
    from station.trials.clearing import (
        ClearResult,
        by_objects_on_table,
        clear_total,
        print_clear,
        print_clear_total,
    )

    picks = [_pick("cleared", 5), _pick("missed", 4), _pick("cleared", 4), _pick("cleared", 3),
             _pick("dropped", 2), _pick("cleared", 2), _pick("cleared", 1), _pick("no_grasp", 0)]
    groups = {g["objects_on_table"]: g for g in by_objects_on_table(picks)}
    assert [g for g in groups] == ["1", "2-3", "4+"]
    assert (groups["1"]["attempts"], groups["1"]["successes"]) == (1, 1)
    assert (groups["2-3"]["attempts"], groups["2-3"]["successes"]) == (3, 2)
    assert (groups["4+"]["attempts"], groups["4+"]["successes"]) == (3, 2)
    assert (groups["4+"]["ci_low"], groups["4+"]["ci_high"]) == wilson_interval(2, 3)
    res = ClearResult("oracle", "center", 3, [f"o{i}" for i in range(5)], cleared=["a", "b", "c", "d", "e"],
                      picks=picks, stop_reason="nothing graspable left",
                      timing={k: 1.0 for k in ("capture_ms", "detect_ms", "select_ms", "plan_ms",
                                                "image_to_plan_ms", "sim_s", "wall_s")})
    d = json.loads(json.dumps(res.to_dict()))
    assert d["pick_success"] == rate_record(5, 7) and d["cleared_rate"] == rate_record(5, 5)
    assert d["by_objects_on_table"] == by_objects_on_table(picks)
    t = clear_total([res, res])
    assert t["pick_success"] == rate_record(10, 14)
    assert [g["attempts"] for g in t["by_objects_on_table"]] == [2, 6, 6]
    print_clear(res)
    print_clear_total([res, res])
    out = capsys.readouterr().out
    assert "Pick attempts by objects on the table" in out and "2-3" in out and "4+" in out
    assert "5 / 7: 71.4 % [35.9, 91.8]" in out


# ---------------------------------------------------------------------- peer sources
class _FakeMapDetector:
    def __init__(self, spec):
        self.spec = spec
        self.calls = []

    def detect(self, rgb, depth_m, top_k=None, score_threshold=None, nan_as_missing=False):
        self.calls.append((top_k, score_threshold, nan_as_missing))
        return []


@pytest.fixture
def fake_peers(monkeypatch):
    mod = types.ModuleType("perception.peers")
    mod.load_map_detector = _FakeMapDetector
    monkeypatch.setitem(sys.modules, "perception.peers", mod)
    return mod


def test_peer_sources_are_in_the_table_like_the_detector(fake_peers):
    import numpy as np

    from planning.grasp_source import Observation
    from station.loop.detector_source import DetectorGraspSource
    from station.loop.sources import make_source, source_names

    assert {"ggcnn", "grconvnet", "detector"} <= set(source_names())
    for name in ("ggcnn", "grconvnet"):
        src = make_source(name, seed=0)
        assert isinstance(src, DetectorGraspSource) and src.name == name
        assert src.detector.spec == name                        # the shipped name by default
    src = make_source("ggcnn", seed=0, weights="/some/ggcnn.pt", top_k=3, score_threshold=0.5)
    assert src.detector.spec == "/some/ggcnn.pt"
    obs = Observation(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), None, np.eye(4))
    assert src.grasps(obs) == [] and src.detector.calls == [(3, 0.5, True)]


def test_peer_weights_default_to_the_shipped_names(tmp_path):
    from station.loop.sources import peer_weights

    assert peer_weights("ggcnn").as_posix().endswith("models/detector/ggcnn.pt")
    assert peer_weights("grconvnet").as_posix().endswith("models/detector/grconvnet.pt")
    assert peer_weights("ggcnn", tmp_path / "mine.pt") == tmp_path / "mine.pt"


@pytest.mark.parametrize("argv", [["pick", "--source", "ggcnn"], ["pick", "--sources", "oracle,grconvnet"],
                                  ["clear", "--source", "ggcnn"]])
def test_missing_peer_weights_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, argv):
    import perception.weights
    from station import cli

    monkeypatch.setattr(perception.weights, "WEIGHTS_DIR", tmp_path / "detector")
    (tmp_path / "old.json").write_text("{}")
    code = cli.main([*argv, "--json", str(tmp_path / "old.json")])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    name = "grconvnet" if "oracle,grconvnet" in argv else "ggcnn"
    assert code == 2 and len(lines) == 1, err
    assert str(tmp_path / "detector" / f"{name}.pt") in lines[0] and "Traceback" not in err
    assert (tmp_path / "old.json").read_text() == "{}"
