"""The station diagram: arm control, grasp-and-lift, camera geometry, seeded scenes, config errors."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from planning.backprojection import BackprojectionParams
from planning.gripper import WSG50
from planning.motion import MotionParams
from station.objects import household_object
from station.sim.builder import BoxSpec, build_station, fix_default_inputs
from station.sim.config import TABLE_Z, StationConfig
from station.sim.placement import capture, new_scene, sample_placement, set_object_poses


def _boxes(n=3, seed=0):
    rng = np.random.default_rng(seed)
    return [BoxSpec(f"box{i}", i + 1, tuple(rng.uniform(0.03, 0.07, 3)), mass_kg=0.1,
                    rgba=(*rng.uniform(0, 1, 3), 1.0)) for i in range(n)]


def _ik(station, plant_context, p_WG, q_guess, R_WG=RotationMatrix(RollPitchYaw(np.pi, 0, 0))):
    plant = station.plant
    ik = InverseKinematics(plant, plant_context, with_joint_limits=True)
    G = station.grasp_frame()
    ik.AddPositionConstraint(G, np.zeros(3), plant.world_frame(), np.asarray(p_WG) - 1e-4,
                             np.asarray(p_WG) + 1e-4)
    ik.AddOrientationConstraint(G, RotationMatrix(), plant.world_frame(), R_WG, 1e-3)
    q_full = plant.GetPositions(plant_context).copy()
    iq = plant.GetJointByName("iiwa_joint_1", station.iiwa).position_start()
    q_full[iq:iq + 7] = q_guess
    prog = ik.prog()
    prog.AddQuadraticErrorCost(np.eye(len(q_full)), q_full, ik.q())
    prog.SetInitialGuess(ik.q(), q_full)
    result = Solve(prog)
    q = result.GetSolution(ik.q())
    plant.SetPositions(plant_context, q)
    err = np.linalg.norm(plant.CalcRelativeTransform(plant_context, plant.world_frame(), G)
                         .translation() - p_WG)
    assert err < 2e-3, f"IK failed for {p_WG}: error {err}"
    return plant.GetPositions(plant_context, station.iiwa)


def _robot_station(contact_model=None):
    cfg = StationConfig()
    if contact_model is not None:
        cfg.plant.contact_model = contact_model
    return build_station(cfg, objects=[BoxSpec("box", 1, (0.04, 0.06, 0.05), 0.15,
                                               (0.2, 0.4, 0.9, 1.0))])


@pytest.fixture(scope="module")
def robot_station():
    return _robot_station()


def test_ports_exported(robot_station):
    d = robot_station.diagram
    sizes_in = {"iiwa.position": 7, "wsg.position": 1, "wsg.force_limit": 1}
    for name, n in sizes_in.items():
        assert d.GetInputPort(name).size() == n
    assert d.GetOutputPort("iiwa.state_estimated").size() == 14
    assert d.GetOutputPort("wsg.state_measured").size() == 2
    for name in ("camera.rgb_image", "camera.depth_image", "camera.label_image", "body_poses",
                 "contact_results", "iiwa.position_measured", "wsg.force_measured"):
        d.GetOutputPort(name)
    # grasp frame readable from the plant
    ctx = robot_station.plant.CreateDefaultContext()
    X_WG = robot_station.plant.CalcRelativeTransform(ctx, robot_station.plant.world_frame(),
                                                     robot_station.grasp_frame())
    assert X_WG.rotation().matrix()[2, 2] < -0.99  # home pose: gripper pointing down


def test_arm_reaches_commanded_joint_positions(robot_station):
    st = robot_station
    ctx = st.diagram.CreateDefaultContext()
    q_target = np.asarray(st.config.robot.iiwa_home_q) + np.array([0.3, 0.2, -0.2, 0.25, 0.3, -0.2, 0.4])
    fix_default_inputs(st, ctx, q=q_target)
    sim = Simulator(st.diagram, ctx)
    sim.Initialize()
    sim.AdvanceTo(2.0)
    state = st.diagram.GetOutputPort("iiwa.state_estimated").Eval(ctx)
    assert np.abs(state[:7] - q_target).max() < 0.01
    assert np.abs(state[7:]).max() < 0.02


def _play(st, arm_traj, wsg_traj, X_WO_by_id: dict, force_limit_n: float):
    """The station driven by an arm and a gripper trajectory, objects placed: (simulator, the
    station system, its context), initialised at t = 0."""
    builder = DiagramBuilder()
    station = builder.AddSystem(st.diagram)
    arm_src = builder.AddSystem(TrajectorySource(arm_traj))
    wsg_src = builder.AddSystem(TrajectorySource(wsg_traj))
    builder.Connect(arm_src.get_output_port(), station.GetInputPort("iiwa.position"))
    builder.Connect(wsg_src.get_output_port(), station.GetInputPort("wsg.position"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    sctx = diagram.GetMutableSubsystemContext(station, ctx)
    station.GetInputPort("wsg.force_limit").FixValue(sctx, [force_limit_n])
    set_object_poses(st, sctx, X_WO_by_id)
    sim = Simulator(diagram, ctx)
    sim.Initialize()
    return sim, station, sctx


@pytest.mark.parametrize("contact_model", ["point", pytest.param("hydroelastic_with_fallback",
                                                                  marks=pytest.mark.slow)])
def test_gripper_closes_and_holds_box_while_lifting(contact_model):
    st = _robot_station(contact_model)
    plant = st.plant
    box = st.objects[0]
    p_box = np.array([0.55, 0.0, 0.025])
    ik_ctx = plant.CreateDefaultContext()
    q_home = np.asarray(st.config.robot.iiwa_home_q)
    q_pre = _ik(st, ik_ctx, p_box + [0, 0, 0.15], q_home)
    q_grasp = _ik(st, ik_ctx, p_box + [0, 0, 0.005], q_pre)
    q_lift = _ik(st, ik_ctx, p_box + [0, 0, 0.205], q_grasp)

    times = [0.0, 1.5, 2.5, 3.3, 5.0, 6.0]
    qs = np.column_stack([q_home, q_pre, q_grasp, q_grasp, q_lift, q_lift])
    # close from t = 2.6 s: zero-order hold keeps the wsg open until then
    wsg = PiecewisePolynomial.ZeroOrderHold([0.0, 2.6, 6.0], np.array([[0.1, 0.0, 0.0]]))
    sim, station, sctx = _play(st, PiecewisePolynomial.FirstOrderHold(times, qs), wsg,
                               {1: RigidTransform(p_box + [0, 0, 0.001]).GetAsMatrix4()}, 40.0)
    sim.AdvanceTo(2.5)
    z0 = plant.EvalBodyPoseInWorld(st.plant_context(sctx), box.body).translation()[2]
    sim.AdvanceTo(6.0)
    X_WO = plant.EvalBodyPoseInWorld(st.plant_context(sctx), box.body)
    X_WG = plant.CalcRelativeTransform(st.plant_context(sctx), plant.world_frame(), st.grasp_frame())
    lift = X_WO.translation()[2] - z0
    opening = station.GetOutputPort("wsg.state_measured").Eval(sctx)[0]
    assert abs(lift - 0.20) < 0.01, f"box lifted {lift:.3f} m, expected 0.20"
    assert opening == pytest.approx(0.04, abs=0.003)  # fingers rest on the 4 cm faces
    # the box did not slip in the hand
    assert np.linalg.norm(X_WG.inverse().multiply(X_WO).translation()[:2]) < 0.005


@pytest.mark.parametrize("yaw_deg", [0.0, 75.0])
def test_a_flat_rim_squeezed_at_the_finger_tips_stays_in_the_hand(yaw_deg):
    """The household glasses lie flat (rims 7 mm tall); a grasp across one lens, the finger tips
    3 mm above the table as the planner places them, holds only the rims' top 4 mm, and the weight
    hangs 33 mm off the closing axis. With three stud rows (the lowest 4 mm from the tip, at the
    rim's top edge) the rim slid in under the pad's tip: the glasses turned in the hand or fell
    out (75 deg); the pad's rows at 1, 3 and 5 mm keep them across the rim (fingers still ~36 mm
    apart) all the way up."""
    spec = household_object("glasses")
    st = build_station(StationConfig(), objects=[spec])
    plant = st.plant
    lo, hi = spec.visual_mesh.bounds
    centre = 0.5 * (lo + hi)
    X_WO = RigidTransform(RollPitchYaw(0, 0, np.radians(yaw_deg)), [0.55, 0.0, -lo[2]])
    p_G = X_WO.multiply(np.array([centre[0] + 0.033, centre[1], 0.0]))     # a lens centre
    p_G[2] = TABLE_Z + WSG50.tip_depth_m + BackprojectionParams().tip_clearance_m
    # closing axis along the glasses' y: across the lens's 40 mm, approach straight down
    R_WG = RotationMatrix(RollPitchYaw(np.pi, 0, 0)) @ RotationMatrix.MakeZRotation(
        -np.radians(yaw_deg) - np.pi / 2)
    ik_ctx = plant.CreateDefaultContext()
    q_home = np.asarray(st.config.robot.iiwa_home_q)
    q_pre = _ik(st, ik_ctx, p_G + [0, 0, 0.15], q_home, R_WG)
    q_grasp = _ik(st, ik_ctx, p_G, q_pre, R_WG)
    q_lift = _ik(st, ik_ctx, p_G + [0, 0, 0.20], q_grasp, R_WG)
    times = [0.0, 1.5, 2.5, 3.3, 5.0, 6.0]
    qs = np.column_stack([q_home, q_pre, q_grasp, q_grasp, q_lift, q_lift])
    arm = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, qs, np.zeros(7), np.zeros(7))
    grip = MotionParams().grip_width_m                       # the planner's closing command
    wsg = PiecewisePolynomial.ZeroOrderHold([0.0, 2.6, 6.0], np.array([[0.07, grip, grip]]))
    sim, station, sctx = _play(st, arm, wsg, {spec.object_id: X_WO.GetAsMatrix4()},
                               st.config.robot.wsg_force_limit_n)
    sim.AdvanceTo(6.0)
    X_WO_end = plant.EvalBodyPoseInWorld(st.plant_context(sctx), st.objects[0].body)
    lift = X_WO_end.translation()[2] - X_WO.translation()[2]
    opening = station.GetOutputPort("wsg.state_measured").Eval(sctx)[0]
    assert lift > 0.19, f"glasses lifted {lift:.3f} m, expected 0.20"
    assert opening > 0.03, f"fingers {1000 * opening:.1f} mm apart: the glasses turned in the hand"


def test_depth_matches_known_geometry():
    cfg = StationConfig().with_robot(include=False)
    st = build_station(cfg, objects=[BoxSpec("box", 7, (0.06, 0.06, 0.05))])
    ctx = st.diagram.CreateDefaultContext()
    p = np.array([0.55, 0.0, 0.025])
    set_object_poses(st, ctx, {7: RigidTransform(p).GetAsMatrix4()})
    cap = capture(st, ctx)
    intr = cap.intrinsics
    # box top at the image centre: depth 0.80 - 0.05 (no simulation: exactly at its pose)
    u, v = np.round(intr.project((np.linalg.inv(cap.X_WC) @ np.r_[p + [0, 0, 0.025], 1])[:3]))
    assert cap.depth_m[int(v), int(u)] == pytest.approx(0.75, abs=0.002)
    assert cap.label[int(v), int(u)] == 7
    # a table pixel: the table plane z = 0 is 0.80 m along the optical axis everywhere
    assert cap.depth_m[20, 20] == pytest.approx(0.80, abs=0.002)
    assert cap.label[20, 20] == 0
    # the X_WC convention: pixel -> world through intrinsics lands on the table plane
    p_C = intr.backproject(np.array([20.0, 20.0]), cap.depth_m[20, 20])
    p_W = cap.X_WC[:3, :3] @ p_C + cap.X_WC[:3, 3]
    assert p_W[2] == pytest.approx(0.0, abs=0.002)
    assert cap.rgb.dtype == np.uint8 and cap.rgb.shape == (480, 640, 3)


def test_an_object_dropped_off_the_table_comes_to_rest_on_the_floor():
    """The soak's two NaN blow-ups were objects in endless free fall: now there is a floor."""
    cfg = StationConfig().with_robot(include=False)
    st = build_station(cfg, objects=[BoxSpec("box", 3, (0.05, 0.05, 0.05), 0.1)])
    ctx = st.diagram.CreateDefaultContext()
    set_object_poses(st, ctx, {3: RigidTransform([1.3, 0.0, 0.10]).GetAsMatrix4()})  # past the edge
    sim = Simulator(st.diagram, ctx)
    sim.AdvanceTo(2.0)
    pc = st.plant_context(ctx)
    p = st.plant.EvalBodyPoseInWorld(pc, st.objects[0].body).translation()
    v = st.plant.EvalBodySpatialVelocityInWorld(pc, st.objects[0].body)
    assert p[2] == pytest.approx(-0.75 + 0.025, abs=0.005)
    assert np.linalg.norm(v.translational()) < 0.01 and np.linalg.norm(v.rotational()) < 0.1


def test_home_pose_keeps_arm_out_of_view(robot_station):
    ctx = robot_station.diagram.CreateDefaultContext()
    label_raw = robot_station.diagram.GetOutputPort("camera.label_image").Eval(ctx).data
    robot_bodies = {int(b) for inst in (robot_station.iiwa, robot_station.wsg)
                    for b in robot_station.plant.GetBodyIndices(inst)}
    assert not (set(np.unique(label_raw).tolist()) & robot_bodies)


def test_same_seed_same_scene():
    cfg = StationConfig().with_robot(include=False).with_scene(settle_max_time_s=0.5)
    st = build_station(cfg, objects=_boxes(4))
    a = new_scene(st, seed=5)
    b = new_scene(st, seed=5)
    c = sample_placement(st, seed=6)
    pa, pb = capture(st, a.context).object_poses, capture(st, b.context).object_poses
    for k in pa:
        np.testing.assert_allclose(pa[k], pb[k], atol=1e-9)
    assert any(np.abs(a.initial_poses[k] - c[k]).max() > 1e-3 for k in c)
    # non-overlapping initial footprints inside the workspace
    xy = np.array([X[:3, 3][:2] for X in a.initial_poses.values()])
    assert np.all(np.abs(xy - np.asarray(cfg.scene.workspace_center)) <= cfg.scene.workspace_size_m / 2)
    assert a.report.settled and not a.report.off_table


def test_bad_config_field_is_named(tmp_path):
    p = tmp_path / "station.yaml"
    p.write_text("plant_config: {time_step: 0.002}\ncamera_positon: [0, 0, 1]\n")
    with pytest.raises(ValueError, match="camera_positon"):
        StationConfig.from_yaml(p)
    p.write_text("cameras: {camera: {width: 320, k1: 0}}\n")
    with pytest.raises(ValueError, match="k1"):
        StationConfig.from_yaml(p)
    p.write_text("plant_config: {time_step: -1}\n")
    with pytest.raises(ValueError, match="time_step"):
        StationConfig.from_yaml(p)
    p.write_text("scene: {count: 3}\ncameras: {camera: {width: 320, height: 240, focal: {x: 300, y: 300}}}\n")
    cfg = StationConfig.from_yaml(p)
    assert cfg.scene.count == 3 and cfg.intrinsics.width == 320 and cfg.intrinsics.fx == 300
    assert cfg.intrinsics.cx == 159.5                           # Drake's default principal point
    # the scenario round-trips through YAML (worker processes get it as text)
    again = StationConfig.from_yaml_text(cfg.to_yaml())
    assert again.to_yaml() == cfg.to_yaml() and np.allclose(again.X_WC, cfg.X_WC)


def test_default_camera_looks_straight_down_at_the_workspace():
    X_WC = StationConfig().X_WC
    assert np.allclose(X_WC[:3, 3], [0.55, 0.0, 0.80])
    assert np.allclose(X_WC[:3, 2], [0, 0, -1])                 # optical axis down
    assert np.allclose(X_WC[:3, 1], [-1, 0, 0])                 # image down = -x_W (up = away from the robot)


def test_render_only_station_has_no_robot_ports():
    st = build_station(StationConfig().with_robot(include=False), objects=[])
    assert not st.diagram.HasInputPort("iiwa.position")
    assert st.diagram.HasOutputPort("camera.depth_image")


def test_scene_command_writes_files_and_recording(tmp_path):
    import json

    import cv2

    from station.commands import scene

    out = tmp_path / "scene"
    rec = tmp_path / "rec.html"
    rc = scene.main(["--objects", "household", "--count", "2", "--seed", "1", "--no-robot",
                     "--out", str(out), "--record", str(rec)])
    assert rc == 0
    for name in ("rgb.png", "depth.png", "depth.npy", "label.png", "scene.json", "overview.png"):
        assert (out / name).is_file(), name
    meta = json.loads((out / "scene.json").read_text())
    ids = {o["object_id"] for o in meta["objects"]}
    assert len(ids) == 2 and meta["intrinsics"]["fx"] == 615.0
    label = cv2.imread(str(out / "label.png"), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(label).tolist()) <= ids | {0} and len(np.unique(label)) == 3
    depth = cv2.imread(str(out / "depth.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and abs(int(depth[5, 5]) - 800) <= 2
    assert "<html" in rec.read_text()[:2000].lower()


def test_bad_config_file_in_scene_command(tmp_path, capsys):
    from station.commands import scene

    p = tmp_path / "c.yaml"
    p.write_text("scene: {tabel_rgba: [1, 0, 0, 1]}\n")
    assert scene.main(["--config", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "tabel_rgba" in capsys.readouterr().err


def test_appearance_from_config_changes_the_image():
    from pydrake.geometry import LightParameter, RenderEngineVtkParams

    base = StationConfig().with_robot(include=False)
    lit = base.with_scene(table_rgba=[0.2, 0.6, 0.3, 1.0])
    lit.cameras = {"camera": copy.deepcopy(lit.camera)}
    lit.camera.renderer_class = RenderEngineVtkParams(
        lights=[LightParameter(direction=[0.3, 0.2, -1.0], intensity=0.6, frame="world")])
    imgs = []
    for cfg in (base, lit):
        st = build_station(cfg, objects=[])
        imgs.append(capture(st, st.diagram.CreateDefaultContext()).rgb[240, 320].astype(int))
    assert np.abs(imgs[0] - imgs[1]).max() > 30
    assert imgs[1][1] > imgs[1][0]  # green table


def test_missing_mesh_error_names_the_file(tmp_path, capsys):
    from station.commands import scene

    missing = tmp_path / "no_such_mug.obj"
    assert scene.main(["--objects", str(missing), "--count", "1", "--no-robot",
                       "--out", str(tmp_path / "o")]) == 2
    assert "no_such_mug.obj" in capsys.readouterr().err


def test_a_scene_context_is_freed_when_dropped(robot_station):
    """station_context / plant_context / new_scene must not make a context immortal: pydrake's
    GetMyMutableContextFromRoot on a root context returns the same object kept alive by itself
    (measured: 7.7 MB of RSS kept per scene before the fix)."""
    import gc
    import weakref

    st = robot_station
    ctx = st.diagram.CreateDefaultContext()
    ref = weakref.ref(ctx)
    st.station_context(ctx)
    st.plant_context(ctx)
    fix_default_inputs(st, ctx)
    del ctx
    gc.collect()
    assert ref() is None
    scene = new_scene(st, seed=0, settle_scene=False)
    ref = weakref.ref(scene.context)
    del scene
    gc.collect()
    assert ref() is None


def test_a_placement_whose_object_rolls_away_is_drawn_again(monkeypatch):
    """The first draw puts the box 35 cm outside the workspace (as a ball that rolled there): the
    scene is placed again from the seed's next draw, which settles inside; with given poses it is
    not (the caller chose them)."""
    from station.sim import placement

    cfg = StationConfig().with_robot(include=False).with_scene(settle_max_time_s=0.5)
    st = build_station(cfg, objects=[BoxSpec("box", 3, (0.05, 0.05, 0.05), 0.1)])
    real = placement.sample_placement
    draws = []

    def first_outside(station, seed, attempt=0, **kw):
        draws.append(attempt)
        poses = real(station, seed, attempt=attempt, **kw)
        if attempt == 0:
            poses[3] = RigidTransform([0.9, 0.3, 0.03]).GetAsMatrix4()
        return poses

    monkeypatch.setattr(placement, "sample_placement", first_outside)
    scene = new_scene(st, seed=2)
    assert draws == [0, 1] and scene.report.placements == 2 and not scene.report.off_table
    p = capture(st, scene.context).object_poses[3][:3, 3]
    assert np.abs(p[:2] - np.asarray(cfg.scene.workspace_center)).max() <= cfg.scene.workspace_size_m / 2
    outside = {3: RigidTransform([0.9, 0.3, 0.03]).GetAsMatrix4()}
    ctx = st.diagram.CreateDefaultContext()
    given = placement.start_scene(st, st.diagram, ctx, seed=2, poses=outside)
    assert given.report.placements == 1 and given.report.off_table == [3]
