"""The pick-trial harness: the trial driver with the open-loop executor, the summary, label checks."""

from __future__ import annotations

import json

import pytest

from planning.grasp_source import StaticGraspSource
from station.loop.sources import make_source, source_names


@pytest.fixture(scope="module")
def stapler_env():
    from station.objects import household_object
    from station.trials.executors import OpenLoopExecutor

    return OpenLoopExecutor(None, [household_object("stapler")])


def test_source_table():
    assert {"oracle", "detector", "geometric"} <= set(source_names())
    assert make_source("oracle").name == "oracle"
    with pytest.raises(ValueError):
        make_source("nope")


@pytest.mark.slow
def test_seeded_oracle_pick_succeeds(stapler_env):
    from station.trials.driver import run_trial

    r = run_trial(stapler_env, make_source("oracle"), 0, trial=0, seed=0, policy="top1")
    assert r.reason == "success", r.message
    assert r.success and r.detected and r.detected_by == "labels"
    assert r.lift_height_m >= 0.10
    assert r.timing["plan_ms"] > 0 and r.timing["sim_s"] > 5.0
    json.dumps(r.to_dict())  # every field serialises


def test_no_grasp_is_a_result_not_an_exception(stapler_env):
    from station.trials.driver import run_trial

    r = run_trial(stapler_env, StaticGraspSource([]), 0, trial=1, seed=0, source_name="static")
    assert not r.success and r.reason == "no_grasp"


@pytest.mark.slow
def test_a_grasp_across_the_stapler_at_45_degrees_is_not_detected_at_any_resolution(stapler_env):
    """The judge's second look (the labeller at full resolution) finds no positive at an angle
    where the stapler's parallel sides lie outside the friction cone."""
    from perception.grasp import Grasp
    from station.trials.driver import run_trial

    g = Grasp(**run_trial(stapler_env, make_source("oracle"), 0, trial=0, seed=0).grasp)
    turned = Grasp(g.center_px, g.angle_deg + 45.0, g.opening_px, g.jaw_px)
    r = run_trial(stapler_env, StaticGraspSource([turned]), 0, trial=0, seed=0, source_name="static")
    assert r.grasp is not None, r.message                # planned and executed ...
    assert r.detected is False and r.detected_by is None  # ... and no labeller positive there
    assert r.timing["judge_detected_ms"] > 0


def test_summary_layout():
    from station.trials.report import summarize

    def fake(name, policy, ok, det, reason, by=None):
        return {"object_name": name, "policy": policy, "success": ok, "detected": det,
                "detected_by": by if by else ("labels" if det else None),
                "reason": reason, "timing": {"plan_ms": 10.0, "wall_s": 5.0, "sim_s": 6.0,
                                             "cpu_s": 4.0, "detect_ms": 1.0}}

    rs = [fake("household/ball", "top1", True, True, "success"),
          fake("household/ball", "top1", False, True, "slipped", "full_resolution"),
          fake("household/mouse", "top1", True, True, "success"),
          fake("household/mouse", "top1", False, False, "missed")]
    s = summarize(rs)
    assert s["detected_at_full_resolution"] == 1
    assert [row["object"] for row in s["table"]] == ["ball", "mouse", "average"]
    assert s["table"][-1]["top1 physical"]["rate"] == 0.5
    assert s["table"][-1]["top1 detected"]["rate"] == 0.75
    assert s["table"][-1]["top1 physical"]["ci_low"] < 0.5 < s["table"][-1]["top1 physical"]["ci_high"]
    assert s["failures"]["slipped"] == 1 and s["failures"]["missed"] == 1
    assert abs(s["timing"]["wall_over_sim"] - 5.0 / 6.0) < 1e-12


def test_label_source_picks_a_labelled_grasp_deterministically():
    from types import SimpleNamespace

    from perception.grasp import Grasp
    from station.labels.oracle import GroundTruth
    from station.trials.label_validation import LabelGraspSource, summarize_label_validation

    pos = [Grasp((10.0 + i, 20.0), 0.0, 30.0, 10.0, 1.0, 1) for i in range(5)]
    neg = [Grasp((50.0, 20.0 + i), 90.0, 30.0, 10.0, 0.0, 1) for i in range(3)]
    ol = SimpleNamespace(positives=pos, negatives=neg,
                         negative_grasps=[SimpleNamespace(reason=r) for r in ("collision", "too_wide", "off_object")])
    obs = SimpleNamespace(ground_truth=GroundTruth((), SimpleNamespace(objects=[ol]), 7))
    a, b = LabelGraspSource(False), LabelGraspSource(True)
    assert a.grasps(obs)[0] in pos and a.last_reason == "ok"
    assert b.grasps(obs)[0] in neg and b.last_reason in ("collision", "too_wide", "off_object")
    assert a.grasps(obs) == LabelGraspSource(False).grasps(obs)          # seeded by the trial
    s = summarize_label_validation([
        {"object_name": "household/x", "label": "positive", "label_reason": "ok", "reason": "success", "success": True},
        {"object_name": "household/x", "label": "negative", "label_reason": "collision", "reason": "collision", "success": False}])
    assert s["table"][-1]["positives lifted %"] == 100.0 and s["table"][-1]["negatives lifted %"] == 0.0


def test_oracle_needs_ground_truth_and_gets_nothing_else():
    import numpy as np

    from perception.camera import CameraIntrinsics
    from planning.grasp_source import Observation, needs_ground_truth
    from station.labels.oracle import OracleGraspSource

    oracle = OracleGraspSource()
    assert needs_ground_truth(oracle) and not needs_ground_truth(StaticGraspSource([]))
    obs = Observation(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32),
                      CameraIntrinsics(), np.eye(4))
    with pytest.raises(ValueError, match="ground_truth"):
        oracle.grasps(obs)


def test_pick_weights_option_reaches_the_detector(tmp_path, monkeypatch):
    """``pick --weights F``: the trials' detector is loaded from F (not the shipped file)."""
    import shutil

    from perception.detector import DEFAULT_WEIGHTS, Detector
    from station import cli

    mine = tmp_path / "mine.pt"
    shutil.copy(DEFAULT_WEIGHTS, mine)
    loaded = []
    real = Detector.from_pretrained.__func__

    def spy(cls, path=None, *a, **kw):
        loaded.append(str(path))
        return real(cls, path, *a, **kw)

    monkeypatch.setattr(Detector, "from_pretrained", classmethod(spy))
    out = tmp_path / "pick.json"
    code = cli.main(["pick", "--source", "detector", "--weights", str(mine), "--only", "stapler",
                     "--trials", "1", "--policy", "top1", "--workers", "1", "--json", str(out)])
    assert code == 0
    assert loaded == [str(mine)]
    written = json.loads(out.read_text())
    trials = written["trials"]
    assert len(trials) == 1 and trials[0]["source"] == "detector"
    # where it ran: outcomes change with the CPU and the packages' arithmetic
    env = written["environment"]
    assert env["packages"]["drake"] and env["packages"]["torch"] and env["cpu_count"] >= 1


def test_only_a_source_that_reads_negatives_pays_for_their_planner_pose_check(stapler_env, monkeypatch):
    import station.trials.driver as driver
    from station.trials.label_validation import LabelGraspSource

    assert not driver.trial_label_params(make_source("oracle")).judge_at_planner_pose
    assert not driver.trial_label_params(LabelGraspSource(False)).judge_at_planner_pose
    assert driver.trial_label_params(LabelGraspSource(True)).judge_at_planner_pose
    seen = []
    real = driver.label_scene

    def spy(*args):
        seen.append(args[-1])
        return real(*args)

    monkeypatch.setattr(driver, "label_scene", spy)
    driver.run_trial(stapler_env, StaticGraspSource([]), 0, trial=1, seed=0, source_name="static")
    assert seen and not seen[0].judge_at_planner_pose


def test_the_oracle_labels_for_its_positives_only(monkeypatch):
    import numpy as np

    import station.labels.oracle as oracle
    from perception.camera import CameraIntrinsics
    from planning.grasp_source import Observation

    seen = []
    monkeypatch.setattr(oracle, "label_scene", lambda *args: seen.append(args[-1]) or oracle.SceneLabels([]))
    obs = Observation(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), CameraIntrinsics(), np.eye(4),
                      ground_truth=oracle.GroundTruth(()))
    assert oracle.OracleGraspSource().grasps(obs) == []
    assert seen and not seen[0].judge_at_planner_pose


def test_the_oracle_keeps_an_object_to_its_grasps_near_the_centre_of_mass():
    """An object's grasps under MIN_QUALITY (the centre of mass ~5 cm or more off the jaw line)
    are dropped when it has better ones, and kept when they are all it has."""
    import numpy as np

    from perception.grasp import Grasp
    from station.labels.label_types import Grasp3D, ObjectLabels, SceneLabels
    from station.labels.oracle import MIN_QUALITY, ranked_positives

    def obj(oid, qualities):
        grasps = [Grasp3D(np.eye(4), 0.03, 0.05, oid, q) for q in qualities]
        positives = [Grasp((10.0 * i, 5.0), 0.0, 20.0, 10.0, object_id=oid) for i, _ in enumerate(qualities)]
        return ObjectLabels(oid, f"o{oid}", grasps, positives)

    drill, pen = obj(1, [0.8, MIN_QUALITY - 0.1, 0.4]), obj(2, [0.2, 0.1])
    kept = ranked_positives(SceneLabels([drill, pen]))
    assert [(g.object_id, round(g.score, 2)) for g in kept] == [(1, 0.8), (1, 0.4), (2, 0.2), (2, 0.1)]
    everything = ranked_positives(SceneLabels([drill, pen]), min_quality=0.0)
    assert len(everything) == 5
