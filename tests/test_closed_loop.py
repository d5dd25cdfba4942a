"""Closed loop: the detector LeafSystem, the pick FSM in one Simulator, no-grasp trials."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

# Import torch (via the detector) at collection, before any test renders: loading torch._dynamo /
# triton after Drake's VTK renderer has rendered segfaults (see station/loop/detector_system.py).
import station.loop.detector_system  # noqa: F401
from perception.grasp import Grasp
from planning.grasp_source import StaticGraspSource


@pytest.fixture(scope="module")
def box_scene():
    """Camera + table + one box (no robot) with a GraspDetectorSystem on the camera ports."""
    from pydrake.systems.framework import DiagramBuilder

    from station.loop.detector_system import add_detector
    from station.sim.builder import BoxSpec, build_station
    from station.sim.config import StationConfig

    station = build_station(StationConfig().with_robot(include=False), [BoxSpec("box", 1, (0.05, 0.04, 0.04))])
    b = DiagramBuilder()
    sd = b.AddSystem(station.diagram)
    det = add_detector(b, sd, station, StaticGraspSource([]))
    b.ExportInput(det.get_capture_request_input_port(), "capture_request")
    return station, b.Build(), det


def _detector_diagram(box_scene, source):
    from pydrake.math import RigidTransform

    station, diagram, det = box_scene
    context = diagram.CreateDefaultContext()
    det.set_source(det.GetMyMutableContextFromRoot(context), source)
    pc = station.plant_context(context)
    station.plant.SetFreeBodyPose(pc, station.objects[0].body, RigidTransform([0.55, 0.0, 0.02]))
    return diagram, det, context


def test_detector_system_ports_and_capture(box_scene):
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import PortDataType
    from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

    from perception.detector import Detector
    from station.loop.detector_system import Detection, as_grasp_source

    detector = Detector.from_config("default")  # untrained: plumbing only
    diagram, det, context = _detector_diagram(box_scene, as_grasp_source(detector))
    assert det.get_rgb_input_port().get_data_type() == PortDataType.kAbstractValued
    assert det.get_depth_input_port().get_data_type() == PortDataType.kAbstractValued
    assert det.get_capture_request_input_port().size() == 1
    assert isinstance(det.get_rgb_input_port().Allocate().get_value(), ImageRgba8U)
    assert isinstance(det.get_depth_input_port().Allocate().get_value(), ImageDepth32F)
    assert det.get_grasps_output_port().get_data_type() == PortDataType.kAbstractValued
    assert isinstance(det.get_grasps_output_port().Allocate(), AbstractValue)

    dctx = det.GetMyMutableContextFromRoot(context)
    assert det.get_grasps_output_port().Eval(dctx) == []          # nothing captured yet
    d = det.detect_now(dctx)
    assert isinstance(d, Detection) and d.index == 1
    assert d.observation.rgb.shape == (480, 640, 3) and d.observation.depth_m.dtype == np.float32
    # the box is seen: the depth at the image centre is the box top (0.8 - 0.04 m away)
    assert abs(float(d.observation.depth_m[240, 320]) - 0.76) < 0.01
    assert d.capture_ms > 0 and d.detect_ms > 0 and d.latency_ms == d.capture_ms + d.detect_ms
    out = det.get_grasps_output_port().Eval(dctx)
    assert isinstance(out, list) and all(isinstance(g, Grasp) for g in out)
    assert [g.score for g in out] == sorted((g.score for g in out), reverse=True)
    assert d.observation.ground_truth is None                      # no ground truth for a detector


def test_detector_runs_only_when_a_capture_is_requested(box_scene):
    from pydrake.systems.analysis import Simulator

    g = Grasp((320.0, 240.0), 0.0, 40.0, 20.0, score=0.9)
    diagram, det, context = _detector_diagram(box_scene, StaticGraspSource([g]))
    port = diagram.GetInputPort("capture_request")
    port.FixValue(context, [0.0])
    sim = Simulator(diagram, context)
    dctx = det.GetMyContextFromRoot(context)
    sim.AdvanceTo(0.05)
    assert det.history(dctx) == ()                                 # no request: no render, no detect
    port.FixValue(context, [1.0])
    sim.AdvanceTo(0.10)
    assert len(det.history(dctx)) == 1 and det.history(dctx)[0].index == 1
    assert det.get_detection_output_port().Eval(dctx).grasps == (g,)
    assert det.get_grasps_output_port().Eval(dctx) == [g]
    sim.AdvanceTo(0.15)
    assert len(det.history(dctx)) == 1                             # served once
    port.FixValue(context, [2.0])
    sim.AdvanceTo(0.20)
    assert len(det.history(dctx)) == 2 and det.history(dctx)[-1].time_s <= 0.20
    # the log is state in the context: a fresh context starts empty
    assert det.history(det.GetMyContextFromRoot(diagram.CreateDefaultContext())) == ()


def test_detector_source_built_by_name_loads_a_checkpoint(tmp_path):
    import station.loop.sources as gs
    from perception.detector import Detector
    from station.loop.detector_source import DetectorGraspSource

    assert "detector" in gs.source_names()
    path = tmp_path / "tiny.pt"
    Detector.from_config("default", seed=1).save(path)      # an untrained checkpoint: plumbing only
    src = gs.make_source("detector", weights=str(path), seed=0, table_z=0.0)
    assert isinstance(src, DetectorGraspSource) and src.name == "detector"
    rgb = np.full((480, 640, 3), 120, np.uint8)
    depth = np.full((480, 640), 0.8, np.float32)
    depth[200:280, 280:360] = np.nan                          # holes are "missing", not an error
    from perception.camera import CameraIntrinsics
    from planning.grasp_source import Observation

    out = src.grasps(Observation(rgb, depth, CameraIntrinsics(), np.eye(4)))
    assert all(isinstance(g, Grasp) for g in out)


# ---------------------------------------------------------------------- closed-loop pick trials
@pytest.fixture(scope="module")
def stapler_loop():
    from station.objects import household_object
    from station.trials.executors import ClosedLoopExecutor

    return ClosedLoopExecutor(None, [household_object("stapler")])


@pytest.mark.slow
def test_closed_loop_oracle_pick_succeeds(stapler_loop):
    from station.loop.sources import make_source
    from station.trials.driver import run_trial

    r = run_trial(stapler_loop, make_source("oracle"), 0, trial=0, seed=0)
    assert r.reason == "success", r.message
    assert r.success and r.detected and r.lift_height_m >= 0.10
    tm = r.timing
    assert tm["image_to_plan_ms"] == pytest.approx(tm["detect_ms"] + tm["select_ms"] + tm["plan_ms"])
    assert tm["sim_s"] > 5.0
    json.dumps(r.to_dict())


def test_trial_with_nothing_detected_is_no_grasp(stapler_loop):
    from station.trials.driver import run_trial

    r = run_trial(stapler_loop, StaticGraspSource([]), 0, trial=1, seed=0)
    assert not r.success and r.reason == "no_grasp", r.message
    assert r.n_grasps == 0 and r.timing["sim_s"] < 5.0


def test_failing_source_is_no_grasp_not_an_exception(stapler_loop):
    from station.trials.driver import run_trial

    class Broken:
        name = "broken"

        def grasps(self, observation):
            raise RuntimeError("camera unplugged")

    r = run_trial(stapler_loop, Broken(), 0, trial=1, seed=0)
    assert r.reason == "no_grasp" and "camera unplugged" in r.message


def test_untrained_detector_thresholded_to_nothing_is_no_grasp(stapler_loop):
    from perception.detector import Detector
    from station.loop.detector_source import DetectorGraspSource
    from station.trials.driver import run_trial

    src = DetectorGraspSource(Detector.from_config("default"), score_threshold=1.01)
    r = run_trial(stapler_loop, src, 0, trial=2, seed=0)
    assert r.reason == "no_grasp", r.message


@pytest.mark.slow
def test_closed_loop_pick_with_shipped_detector(stapler_loop):
    from station.loop.detector_source import DetectorGraspSource, default_weights_available
    from station.trials.driver import run_trial

    if not default_weights_available():
        pytest.skip("models/detector/default.pt is absent (the shipped detector weights are not "
                    "trained yet): the closed-loop pick with the learned detector cannot run")
    r = run_trial(stapler_loop, DetectorGraspSource(), 0, trial=0, seed=0, policy="center")
    # the trial must run end to end; success is a benchmark figure (grasp-station pick), not a test
    assert r.reason in ("success", "no_grasp", "unreachable", "missed", "slipped", "collision"), r.message
    assert r.timing["detect_ms"] > 0


@pytest.mark.slow
def test_clear_one_object_into_the_bin():
    from station.trials.clearing import clear_table, make_clear_environment

    env = make_clear_environment(1, "oracle", "household", seed=1)   # the screwdriver
    res = clear_table(env, seed=1)
    assert res.stop_reason == "nothing graspable left", (res.stop_reason, res.message, res.picks)
    assert res.cleared == res.objects and res.n_picks >= 1
    json.dumps(res.to_dict())


def _fsm_holding(yaw_deg: float, hang_m: float = 0.02):
    """A clearing FSM and the plan of a pick holding an object: lifted at the workspace centre,
    closing axis at ``yaw_deg``, the object ``hang_m`` below the grasp frame; and the lift's arm
    configuration."""
    from types import SimpleNamespace

    from planning.backprojection import top_down_rotation
    from planning.motion import ArmModel, MotionPlanner
    from station.loop.pick_fsm import PickStateMachine
    from station.sim.bin import BinSpec
    from station.sim.config import StationConfig

    home = np.asarray(StationConfig().robot.iiwa_home_q, float)
    planner = MotionPlanner(ArmModel(nominal_q=home))
    fsm = PickStateMachine(planner, home, 0.1, bin_spec=BinSpec())
    yaw = math.radians(yaw_deg)
    X_WG_lift = np.eye(4)
    X_WG_lift[:3, :3] = top_down_rotation(np.array([math.cos(yaw), math.sin(yaw), 0.0]))
    X_WG_lift[:3, 3] = [0.55, 0.0, 0.28]
    X_WG_grasp = X_WG_lift.copy()
    X_WG_grasp[2, 3] = hang_m
    return fsm, SimpleNamespace(X_WG_lift=X_WG_lift, X_WG_grasp=X_WG_grasp), planner.arm.ik(X_WG_lift, home)


@pytest.mark.parametrize("yaw_deg", [0, 45, 90, 135, -45])
def test_the_carry_to_the_bin_turns_the_object_with_the_base_not_the_wrist(yaw_deg):
    """Above the bin the gripper keeps the lift's closing axis, turned by the base's swing, so the
    wrist barely turns; a fixed bin orientation spun it by up to 207 degrees with the object held."""
    from station.sim.bin import BinSpec

    fsm, plan, q_lift = _fsm_holding(yaw_deg, hang_m=0.02 + 0.002 * yaw_deg / 45)
    q_bin = fsm._transfer_q(q_lift, plan)[1]
    assert abs(math.degrees(q_bin[6] - q_lift[6])) < 30.0
    X_WG_bin = fsm.planner.arm.fk(q_bin)
    b = BinSpec()
    release_z = b.wall_height_m + 0.08 + plan.X_WG_grasp[2, 3]   # its bottom 8 cm above the rim
    assert np.all(np.abs(X_WG_bin.translation() - [*b.center_xy, release_z]) < 0.0101)  # IK's box
    assert X_WG_bin.rotation().matrix()[2, 2] < -0.98             # still pointing down


@pytest.mark.parametrize("yaw_deg", [0, 90, -45])
def test_the_carry_crosses_the_bin_wall_at_the_lift_height_and_lowers_inside(yaw_deg):
    """A held object goes over the bin's wall as high as it was lifted, then down to the release:
    one move straight to the release height crossed the wall 7 cm lower (13 cm above the rim), and
    a screwdriver that hung 13 cm below the fingers caught the wall and fell beside the bin."""
    from station.loop.pick_fsm import PickStatus
    from station.sim.bin import BinSpec

    fsm, plan, q_lift = _fsm_holding(yaw_deg)
    q_over, q_bin = fsm._transfer_q(q_lift, plan)
    move = fsm._move(PickStatus(q_end=tuple(q_lift), w_end=0.02), 0.0, "transfer", q_bin, 0.02,
                     via=(q_over,))
    b = BinSpec()
    wall_y = b.center_xy[1] + b.inner_size_m[1] / 2 + b.wall_thickness_m     # the near wall's outside
    path = [fsm.planner.arm.fk(move.iiwa_traj.value(s).ravel()).translation()
            for s in np.linspace(0.0, move.t_end, 400)]
    z_at_wall = next(p[2] for p in path if p[1] < wall_y)
    assert z_at_wall > plan.X_WG_lift[2, 3] - 0.015                      # no lower than the lift
    assert np.allclose(move.iiwa_traj.value(move.t_end).ravel(), q_bin)   # ends at the release
    assert np.all(np.abs(path[-1] - [*b.center_xy, fsm._release_z(plan)]) < 0.0101)
    # at rest over the bin before it lowers: the via point is a knot of the trajectory
    t_over = move.iiwa_traj.get_segment_times()[1]
    assert np.allclose(move.iiwa_traj.value(t_over).ravel(), q_over)
    assert np.allclose(move.iiwa_traj.EvalDerivative(t_over, 1).ravel(), 0.0, atol=1e-9)


def test_a_tall_object_is_released_higher_above_the_bin():
    from station.sim.bin import BinSpec

    b = BinSpec()
    assert b.release_height_m(0.15) - b.release_height_m(0.02) == pytest.approx(0.13)
    assert b.release_height_m(0.02) - 0.02 == pytest.approx(b.wall_height_m + 0.08)  # 8 cm above the rim


def test_a_deeper_bin_releases_nearer_its_rim_and_never_below_it():
    """The bin grown for seven scanned YCB objects (12 cm deep) releases 3 cm above its rim, the
    same 15 cm above its floor as the default bin; a deeper one still 3 cm above the rim."""
    from dataclasses import replace

    from station.sim.bin import BinSpec

    b = BinSpec()
    grown, deep = replace(b, wall_height_m=0.12), replace(b, wall_height_m=0.20)
    assert grown.release_height_m(0.05) == pytest.approx(b.release_height_m(0.05))
    assert grown.release_height_m(0.05) - 0.05 == pytest.approx(0.12 + 0.03)
    assert deep.release_height_m(0.05) - 0.05 == pytest.approx(0.20 + 0.03)


def test_an_object_resting_on_the_pile_in_the_bin_is_in_the_bin():
    from station.sim.bin import BinSpec

    b = BinSpec()
    cx, cy = b.center_xy
    assert b.contains([cx + 0.05, cy - 0.05, 0.147])       # the bowl on a 4-object pile
    assert not b.contains([cx + 0.15, cy, 0.0])             # on the table beside the bin
    assert not b.contains([cx, cy, 0.30])                   # above it (still in the fingers)


@pytest.mark.slow
def test_a_new_closed_loop_environment_draws_its_first_capture_like_every_later_one():
    """The render engine's first frame in this diagram differed from later ones on a few edge
    pixels (6 px of the household scissors, pick seed 0, trial 1), which flipped a near-tie
    grasp: a trial's result depended on whether it was the first its worker ran."""
    from station.loop.environment import ClosedLoopPickEnvironment
    from station.loop.pick_fsm import PickMode
    from station.objects import household_object
    from station.trials.judge import trial_seed

    spec = household_object("scissors")
    env = ClosedLoopPickEnvironment(objects=[spec], source=StaticGraspSource([]))

    def capture():
        simulator, context, _ = env.reset(trial_seed(0, spec.object_id, 1))
        env.start(context)
        env.run_until(simulator, lambda s: s.mode == PickMode.DONE, 1.0, chunk_s=0.01)
        return env.detections(context)[-1].observation

    first, again = capture(), capture()
    assert np.array_equal(first.rgb, again.rgb)
    assert np.array_equal(first.depth_m, again.depth_m, equal_nan=True)



def _fsm_picks_after_a_miss(grasps, retry) -> list:
    """The grasps a clearing FSM executes when every pick misses: its input ports fixed (the
    fingers always come back closed; a selection of ``grasps`` over a synthetic depth image of a
    table with a 4 cm block under each grasp), the FSM alone simulated through two picks."""
    from pydrake.systems.analysis import Simulator

    from perception.camera import depth_at
    from planning.motion import ArmModel, MotionPlanner
    from planning.observation import Observation
    from station.loop.detector_system import Detection
    from station.loop.pick_fsm import PickParams, PickStateMachine
    from station.loop.selector import Selection
    from station.sim.bin import BinSpec
    from station.sim.config import StationConfig

    cfg = StationConfig()
    home = np.asarray(cfg.robot.iiwa_home_q, float)
    K = cfg.intrinsics
    table_depth = float(cfg.X_WC[2, 3])
    depth = np.full((K.height, K.width), table_depth, np.float32)
    for g in grasps:                                       # a block under each grasp centre
        u, v = (int(round(c)) for c in g.center_px)
        depth[v - 12:v + 13, u - 12:u + 13] = table_depth - 0.04
    assert depth_at(depth, grasps[0].center_px) < table_depth
    obs = Observation(rgb=np.zeros((K.height, K.width, 3), np.uint8), depth_m=depth, intrinsics=K,
                      X_WC=cfg.X_WC)
    sel = Selection(Detection(index=10**6, grasps=tuple(grasps), observation=obs), tuple(grasps))
    fsm = PickStateMachine(MotionPlanner(ArmModel(nominal_q=home)), home, 0.1,
                           PickParams(place=True, max_picks=2, retry=retry), BinSpec())
    sim = Simulator(fsm)
    ctx = sim.get_mutable_context()
    fsm.GetInputPort("candidates").FixValue(ctx, sel)
    fsm.GetInputPort("iiwa.state_estimated").FixValue(ctx, np.r_[home, np.zeros(7)])
    fsm.GetInputPort("wsg.state_measured").FixValue(ctx, [0.0, 0.0])       # closed: nothing held
    fsm.start(ctx)
    while fsm.status(ctx).mode != "done" and ctx.get_time() < 60.0:
        sim.AdvanceTo(ctx.get_time() + 0.5)
    st = fsm.status(ctx)
    assert [p.held for p in st.picks if p.plan is not None] == [False, False], st.picks
    return [grasps.index(p.grasp) for p in st.picks if p.plan is not None]


def test_failed_grasp_memory_does_not_repeat_a_miss():
    """Two grasps of one spot 35 px apart with openings of 100 px (as the detector gives on a 20 cm
    scanned box), then another. The old fixed 12 px radius repeats the miss at the second pick;
    the opening-scaled memory goes elsewhere."""
    from perception.camera import invert_pose, transform_points
    from station.loop.grasp_memory import RetryRule
    from station.sim.config import StationConfig

    cfg = StationConfig()
    u, v = cfg.intrinsics.project(transform_points(invert_pose(cfg.X_WC), np.array([[0.55, 0.0, 0.04]])))[0]
    same_spot = [Grasp((u + 60.0, v), 0.0, 100.0, 20.0, score=0.9),
                 Grasp((u + 60.0, v + 35.0), 0.0, 100.0, 20.0, score=0.8)]
    elsewhere = Grasp((u - 90.0, v - 60.0), 0.0, 60.0, 20.0, score=0.5)
    grasps = same_spot + [elsewhere]
    assert _fsm_picks_after_a_miss(grasps, RetryRule(opening_fraction=0.0, angle_deg=20.0)) == [0, 1]
    assert _fsm_picks_after_a_miss(grasps, RetryRule()) == [0, 2]


def test_the_bin_grows_to_hold_large_objects_and_not_for_household_tables():
    import itertools
    from types import SimpleNamespace

    import trimesh

    from station.objects import household_objects
    from station.sim.bin import BinSpec

    for five in itertools.combinations(household_objects(), 5):
        assert BinSpec.for_objects(five) == BinSpec()
    big = [SimpleNamespace(visual_mesh=trimesh.creation.box(extents=e))
           for e in ((0.16, 0.12, 0.19), (0.10, 0.10, 0.14), (0.33, 0.13, 0.03))]
    b = BinSpec.for_objects(big)
    need = sum(float(np.prod(o.visual_mesh.extents)) for o in big)
    assert b.inner_size_m[0] * b.inner_size_m[1] * b.wall_height_m == pytest.approx(need)
    assert b.inner_size_m[1] == BinSpec().inner_size_m[1]      # its edge near the camera's view stays
    assert b.wall_height_m > BinSpec().wall_height_m


def test_a_table_the_simulator_cannot_place_is_an_error_row_not_a_traceback(monkeypatch):
    from station.trials import clearing

    def fails(*_, **__):
        raise RuntimeError("Cannot instantiate plane from normal n_F = [0 0 0]")

    monkeypatch.setattr(clearing, "clear_table", fails)
    job = clearing.ClearJob(1, "oracle", "household", 1, "center", None, None, 60.0)
    d = clearing.clear_job(job)
    assert d["stop_reason"] == "error" and "while placing" in d["message"] and d["n_objects"] == 1
