"""Our own model files parse and agree with the public facts and with planning/gripper.py."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Box, SceneGraph
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from planning.gripper import WSG50
from station.sim.builder import MODELS_DIR


def _plant(*names):
    plant = MultibodyPlant(0.001)
    sg = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(sg)
    parser = Parser(plant)
    instances = [parser.AddModels(str(MODELS_DIR / f"{n}.sdf"))[0] for n in names]
    return plant, sg, instances


@pytest.mark.parametrize("name", ["iiwa14", "wsg50", "table", "camera_mount"])
def test_model_parses(name):
    plant, _, (inst,) = _plant(name)
    assert plant.num_bodies() > 1 and len(plant.GetBodyIndices(inst)) >= 1


def test_iiwa_kinematics_limits_and_mass():
    plant, _, (iiwa,) = _plant("iiwa14")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0"))
    plant.Finalize()
    assert plant.num_positions() == 7 and plant.num_actuators() == 7
    ctx = plant.CreateDefaultContext()
    z = {name: plant.GetFrameByName(name).CalcPoseInWorld(ctx).translation()[2]
         for name in ("iiwa_link_2", "iiwa_link_4", "iiwa_link_6", "iiwa_link_ee")}
    assert z["iiwa_link_2"] == pytest.approx(0.36)
    assert z["iiwa_link_4"] - z["iiwa_link_2"] == pytest.approx(0.42)
    assert z["iiwa_link_6"] - z["iiwa_link_4"] == pytest.approx(0.40)
    assert z["iiwa_link_ee"] - z["iiwa_link_6"] == pytest.approx(0.126)
    lim = np.radians([170, 120, 170, 120, 170, 120, 175])
    vel = np.radians([85, 85, 100, 75, 130, 135, 135])
    np.testing.assert_allclose(plant.GetPositionUpperLimits(), lim, atol=1e-5)
    np.testing.assert_allclose(plant.GetPositionLowerLimits(), -lim, atol=1e-5)
    np.testing.assert_allclose(plant.GetVelocityUpperLimits(), vel, atol=1e-5)
    axes = [plant.GetJointByName(f"iiwa_joint_{i}").revolute_axis() for i in range(1, 8)]
    np.testing.assert_allclose(axes, [[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1],
                                      [0, 1, 0], [0, 0, 1]])
    assert 25 < plant.CalcTotalMass(ctx) < 40
    for b in plant.GetBodyIndices(iiwa):
        body = plant.get_body(b)
        M = body.CalcSpatialInertiaInBodyFrame(ctx)
        assert M.IsPhysicallyValid()


def test_wsg_matches_gripper_geometry():
    plant, sg, (wsg,) = _plant("wsg50")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("body"))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    left = plant.GetJointByName("left_finger_sliding_joint")
    right = plant.GetJointByName("right_finger_sliding_joint")
    assert left.position_lower_limits()[0] == pytest.approx(-WSG50.max_opening_m / 2)
    assert right.position_upper_limits()[0] == pytest.approx(WSG50.max_opening_m / 2)
    assert plant.num_actuators() == 2
    G = plant.GetFrameByName("grasp_frame")
    X_BG = G.CalcPoseInBodyFrame(ctx)
    np.testing.assert_allclose(X_BG.rotation().matrix(), np.eye(3))
    palm_z = WSG50.palm_size_m[2]
    assert X_BG.translation()[2] == pytest.approx(palm_z - WSG50.palm_face_z_m)
    inspector = sg.model_inspector()
    # palm box size; finger box size; the pad faces sit at the finger joint positions (x_G)
    (palm_gid,) = [g for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName("body"))]
    np.testing.assert_allclose(inspector.GetShape(palm_gid).size(), WSG50.palm_size_m)
    for q in (0.0, 0.02, 0.055):
        plant.SetPositions(ctx, [-q, q])
        faces = []
        for side, sign in (("left", -1), ("right", 1)):
            finger = plant.GetBodyByName(f"{side}_finger")
            gids = {inspector.GetName(g).split("::")[-1]: g
                    for g in plant.GetCollisionGeometriesForBody(finger)}
            pad = gids[f"{side}_pad"]
            X_WF = plant.EvalBodyPoseInWorld(ctx, finger)
            X_WP = X_WF.multiply(inspector.GetPoseInFrame(pad))
            size = inspector.GetShape(pad).size()
            inner_x = X_WP.translation()[0] - sign * size[0] / 2
            faces.append(inner_x)
            assert size[1] == pytest.approx(WSG50.finger_width_m)
            assert size[2] == pytest.approx(WSG50.finger_length_m)
            # pad spans z_G from the palm face to the tip
            z_G = X_WP.translation()[2] - X_BG.translation()[2]
            assert z_G + size[2] / 2 == pytest.approx(WSG50.tip_depth_m)
            assert z_G - size[2] / 2 == pytest.approx(WSG50.palm_face_z_m)
            props = inspector.GetProximityProperties(pad)
            assert props.GetProperty("material", "coulomb_friction").static_friction() >= 1.0
            vis = plant.GetVisualGeometriesForBody(finger)[0]
            assert inspector.GetShape(vis).size()[0] == pytest.approx(WSG50.finger_thickness_m)
        assert faces[1] - faces[0] == pytest.approx(2 * q)


def test_table_top_is_at_z0_and_the_floor_where_the_legs_end():
    plant, sg, (table,) = _plant("table")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_top"))
    plant.Finalize()
    inspector = sg.model_inspector()
    tops = {}
    for gid in plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top")):
        box = inspector.GetShape(gid)
        assert isinstance(box, Box) and inspector.GetProximityProperties(gid) is not None
        tops[inspector.GetName(gid).split("::")[-1]] = (
            inspector.GetPoseInFrame(gid).translation()[2] + box.size()[2] / 2)
    assert tops == {"top_collision": pytest.approx(0.0), "floor_collision": pytest.approx(-0.75)}
