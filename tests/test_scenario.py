"""The scenario in Drake's form: the default file is today's station, Drake's own iiwa and WSG load
from a local drake_models (their grasp frame and geometry read from the model), bad scenarios
are one line each."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception import MODELS_DIR
from planning.gripper import WSG50
from station.cli import main as cli
from station.sim.builder import BoxSpec, build_station
from station.sim.config import StationConfig

SCENARIOS = MODELS_DIR / "scenarios"
DRAKE_MODELS = Path(__file__).resolve().parents[2] / "shared" / "drake_models"
if not DRAKE_MODELS.is_dir():
    DRAKE_MODELS = Path("/work/shared/drake_models")
needs_drake_models = pytest.mark.skipif(
    not (DRAKE_MODELS / "package.xml").is_file(),
    reason=f"Drake's drake_models subset is not at {DRAKE_MODELS} (../shared/drake_models, SOURCE.md)")


def drake_config() -> StationConfig:
    return StationConfig.from_yaml(SCENARIOS / "drake_models.yaml").with_package_paths(
        {"drake_models": str(DRAKE_MODELS)})


def test_default_scenario_file_is_the_default_station():
    assert StationConfig.from_yaml(SCENARIOS / "default.yaml").to_yaml() == StationConfig().to_yaml()


def test_our_gripper_model_gives_the_planners_geometry():
    st = build_station(StationConfig(), objects=[])
    for name in ("max_opening_m", "min_opening_m", "finger_length_m", "finger_thickness_m",
                 "finger_width_m", "pad_center_from_tip_m", "max_force_n"):
        assert getattr(st.gripper, name) == pytest.approx(getattr(WSG50, name), abs=1e-9), name
    np.testing.assert_allclose(st.gripper.palm_size_m, WSG50.palm_size_m, atol=1e-9)


@needs_drake_models
def test_drake_models_scenario_follows_the_loaded_gripper():
    st = build_station(drake_config(), objects=[])
    g = st.gripper
    # schunk_wsg_50_with_tip.sdf: 2 x 55 mm stroke, point studs 2.5 mm inside each finger box at
    # q = 0 (a 5 mm gap closed), 82 mm fingers in front of a 146 x 72.5 x 50 mm body
    assert g.min_opening_m == pytest.approx(0.005, abs=1e-6)
    assert g.closed_gap_m == pytest.approx(0.005, abs=1e-6)
    assert g.max_opening_m == pytest.approx(0.115, abs=1e-6)
    assert g.finger_length_m == pytest.approx(0.0829, abs=1e-3)
    assert sorted(g.palm_size_m) == pytest.approx(sorted((0.146, 0.0725, 0.05)), abs=1e-6)
    # G: between the studs, pointing out of the palm; at home the gripper looks down
    ctx = st.plant.CreateDefaultContext()
    X_WG = st.grasp_frame().CalcPoseInWorld(ctx)
    assert X_WG.rotation().matrix()[2, 2] < -0.98
    plant = st.plant
    left = plant.GetBodyByName("left_finger", st.wsg).EvalPoseInWorld(ctx).translation()
    right = plant.GetBodyByName("right_finger", st.wsg).EvalPoseInWorld(ctx).translation()
    closing = X_WG.rotation().matrix()[:, 0]
    assert abs(abs(closing @ (right - left) / np.linalg.norm(right - left)) - 1) < 1e-6
    assert np.linalg.norm(np.cross(X_WG.translation() - left, right - left)) / np.linalg.norm(right - left) < 0.045


@needs_drake_models
def test_drake_models_station_picks_with_the_oracle():
    from station.loop.sources import make_source
    from station.objects import household_object
    from station.trials.driver import run_trial
    from station.trials.executors import ClosedLoopExecutor

    executor = ClosedLoopExecutor(drake_config(), [household_object("stapler")])
    r = run_trial(executor, make_source("oracle"), 0, trial=0, seed=0)
    assert r.reason == "success", r.message
    assert r.success and r.lift_height_m >= 0.10


def _default_with_arm(url: str) -> str:
    return (SCENARIOS / "default.yaml").read_text().replace("package://grasp_station/iiwa14.sdf", url)


@pytest.mark.parametrize("yaml, words", [
    ("cameras: {camera: {widht: 320}}", "widht"),
    (_default_with_arm("package://grasp_station/nope.sdf"), "nope.sdf"),
    (_default_with_arm("package://nowhere/arm.sdf"), "unknown package 'nowhere'"),
    ("model_drivers: {gripper: !SchunkWsgDriver {}}", "model_drivers.gripper"),
    ("detector_camera: overhead", "detector_camera"),
    (_default_with_arm("package://drake_models/iiwa_description/sdf/iiwa14_no_collision.sdf"),
     "--package-path drake_models"),
], ids=["unknown field", "no such file", "unknown package", "driver without model",
        "unknown camera", "remote package"])
def test_a_bad_scenario_is_one_line_and_exit_2(tmp_path, capsys, yaml, words):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml + "\n")
    rc = cli(["scene", "--config", str(p), "--count", "1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(p) in err or "directives" in err, err
    assert words in err, err
    assert not (tmp_path / "o").exists()


def test_package_path_flag_is_checked(tmp_path, capsys):
    assert cli(["scene", "--package-path", "drake_models", "--out", str(tmp_path / "o")]) == 2
    assert "NAME=DIR" in capsys.readouterr().err
    assert cli(["scene", "--package-path", f"x={tmp_path / 'none'}", "--out", str(tmp_path / "o")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_the_scenario_names_the_detector_weights_and_weights_overrides_it(tmp_path, capsys):
    from station.commands import common

    assert common.sources_weights(["detector", "oracle"], None) == {"detector": {"weights": None}}
    assert common.sources_weights(["detector"], None, "cornell_rgb") == {"detector": {"weights": "cornell_rgb"}}
    assert common.sources_weights(["detector"], "default", "cornell_rgb") == {"detector": {"weights": None}}
    p = tmp_path / "cell.yaml"
    p.write_text("detector_weights: runs/none/model.pt\n")
    assert cli(["pick", "--config", str(p), "--trials", "1", "--json", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "runs/none/model.pt" in err, err
    assert not (tmp_path / "r.json").exists()


def test_the_drake_models_scenario_names_the_detector_of_its_hand():
    from perception.weights import SHIPPED, resolve_weights

    cfg = StationConfig.from_yaml(SCENARIOS / "drake_models.yaml")
    assert cfg.detector_weights == "drake_wsg" and resolve_weights(cfg.detector_weights) == SHIPPED["drake_wsg"].path
    assert StationConfig().detector_weights == "default"
