"""The gripper as loaded: its grasp frame G and its ``GripperGeometry``, read from the model.

The planner, labeller and judge work in G (planning/gripper.py: +z_G approach, +x_G closing, origin
between the pads). A model with a frame named ``grasp_frame`` (ours, models/wsg50.sdf) gives G
itself; otherwise (Drake's ``schunk_wsg_50_with_tip.sdf``) G is found from the collision geometry:
the fingers are the children of the hand's two prismatic joints, +x_G the opening direction of
the finger whose joint opens with q > 0, +z_G from the hand's frame towards the fingers, the origin
midway between the pads (each finger's innermost geometry) at the middle of their length. Every
size (stroke, finger length, thickness and width, palm box, pad position) is then measured in G.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.geometry import Box, Capsule, Convex, Cylinder, Mesh, SceneGraph, Sphere
from pydrake.manipulation import SchunkWsgDriver
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from planning.gripper import GripperGeometry
from station.sim.scenario import configure_parser, model_file, weld_of

PAD_TOLERANCE_M = 0.001          # geometry this close to a finger's innermost point is its pad


def _shape_points(shape) -> np.ndarray:
    """Points bounding a shape in its own frame (box corners, sphere / cylinder extremes)."""
    if isinstance(shape, Box):
        s = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return np.array([[x, y, z] for x in (-s[0], s[0]) for y in (-s[1], s[1]) for z in (-s[2], s[2])])
    if isinstance(shape, Sphere):
        r = shape.radius()
        return np.vstack([np.eye(3) * r, -np.eye(3) * r])
    if isinstance(shape, (Cylinder, Capsule)):
        r, h = shape.radius(), shape.length() / 2 + (shape.radius() if isinstance(shape, Capsule) else 0)
        return np.array([[x, y, z] for x, y in ((r, 0), (-r, 0), (0, r), (0, -r)) for z in (-h, h)])
    if isinstance(shape, (Mesh, Convex)):
        hull = shape.GetConvexHull()
        return np.asarray(hull.vertices(), float) if hasattr(hull, "vertices") else \
            np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    return np.zeros((1, 3))


def _body_points_F(plant, scene_graph, context, body, frame_F) -> np.ndarray:
    inspector = scene_graph.model_inspector()
    X_FB = plant.CalcRelativeTransform(context, frame_F, body.body_frame()).GetAsMatrix4()
    pts = []
    for gid in plant.GetCollisionGeometriesForBody(body):
        X_BS = inspector.GetPoseInFrame(gid).GetAsMatrix4()
        p_S = _shape_points(inspector.GetShape(gid))
        pts.append(p_S @ X_BS[:3, :3].T + X_BS[:3, 3])
    if not pts:
        return np.zeros((0, 3))
    p_B = np.vstack(pts)
    return p_B @ X_FB[:3, :3].T + X_FB[:3, 3]


def _finger_joints(plant, hand):
    joints = [plant.get_joint(j) for j in plant.GetJointIndices(hand)]
    prismatic = [j for j in joints if j.type_name() == "prismatic"]
    if len(prismatic) != 2:
        raise ValueError(f"gripper model: expected two prismatic finger joints, found {len(prismatic)}")
    opening = [j for j in prismatic if j.position_upper_limits()[0] > 0]
    closing = [j for j in prismatic if j is not opening[0]] if len(opening) == 1 else []
    if not closing:
        raise ValueError("gripper model: expected one finger joint opening with q > 0 and one with q < 0")
    return opening[0], closing[0]


def _derive_X_FG(plant, scene_graph, context, hand, frame_F) -> np.ndarray:
    right_j, left_j = _finger_joints(plant, hand)
    R_FJ = right_j.frame_on_parent().CalcPose(context, frame_F).rotation().matrix()
    x = R_FJ @ np.asarray(right_j.translation_axis(), float)
    x /= np.linalg.norm(x)
    right = _body_points_F(plant, scene_graph, context, right_j.child_body(), frame_F)
    left = _body_points_F(plant, scene_graph, context, left_j.child_body(), frame_F)
    if not len(right) or not len(left):
        raise ValueError("gripper model: the fingers have no collision geometry")
    c = np.vstack([right, left]).mean(axis=0)
    z = c - (c @ x) * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    pad_r = right[right @ x <= (right @ x).min() + PAD_TOLERANCE_M]
    pad_l = left[left @ x >= (left @ x).max() - PAD_TOLERANCE_M]
    pads = np.vstack([pad_r, pad_l])
    def middle(v: np.ndarray) -> float:
        return 0.5 * float(v.min() + v.max())

    origin = (0.5 * ((pad_r @ x).min() + (pad_l @ x).max()) * x + middle(pads @ y) * y
              + middle(pads @ z) * z)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, y, z])
    X[:3, 3] = origin
    return X


def _in_G(points_F: np.ndarray, X_FG: np.ndarray) -> np.ndarray:
    return (points_F - X_FG[:3, 3]) @ X_FG[:3, :3]


def grasp_frame_and_geometry(plant, scene_graph, context, hand, frame_F) -> tuple[np.ndarray, GripperGeometry]:
    """(X_FG, the gripper's geometry in G) for the hand model ``hand`` welded by its frame F."""
    if plant.HasFrameNamed("grasp_frame", hand):
        X_FG = plant.GetFrameByName("grasp_frame", hand).CalcPose(context, frame_F).GetAsMatrix4()
    else:
        X_FG = _derive_X_FG(plant, scene_graph, context, hand, frame_F)
    right_j, left_j = _finger_joints(plant, hand)
    fingers = {right_j.child_body().index(), left_j.child_body().index()}
    right = _in_G(_body_points_F(plant, scene_graph, context, right_j.child_body(), frame_F), X_FG)
    left = _in_G(_body_points_F(plant, scene_graph, context, left_j.child_body(), frame_F), X_FG)
    palm = np.vstack([np.zeros((0, 3))] + [
        _in_G(_body_points_F(plant, scene_graph, context, plant.get_body(b), frame_F), X_FG)
        for b in plant.GetBodyIndices(hand) if b not in fingers])
    q_open = right_j.GetOnePosition(context) - left_j.GetOnePosition(context)
    offset = float(right[:, 0].min() - left[:, 0].max()) - q_open       # pad gap at q_r = q_l = 0
    stroke = float(right_j.position_upper_limits()[0] - left_j.position_lower_limits()[0])
    tip = float(max(right[:, 2].max(), left[:, 2].max()))
    palm_face = float(palm[:, 2].max()) if len(palm) else tip - GripperGeometry().finger_length_m
    speed = float(right_j.velocity_upper_limits()[0])
    effort = [a.effort_limit() for a in (plant.get_joint_actuator(i)
                                         for i in plant.GetJointActuatorIndices(hand))]
    default = GripperGeometry()
    return X_FG, GripperGeometry(
        max_opening_m=offset + stroke, min_opening_m=max(offset, 0.0), closed_gap_m=offset,
        finger_length_m=tip - palm_face,
        finger_thickness_m=float(np.ptp(right[:, 0])),
        finger_width_m=float(np.ptp(right[:, 1])),
        pad_center_from_tip_m=tip,
        palm_size_m=tuple(float(v) for v in np.ptp(palm, axis=0)) if len(palm) else default.palm_size_m,
        max_force_n=float(min(effort)) if effort and all(math.isfinite(e) for e in effort) else default.max_force_n,
        max_speed_m_s=speed if math.isfinite(speed) else default.max_speed_m_s)


def hand_grasp_frame(config) -> tuple[str, np.ndarray, GripperGeometry]:
    """(F: the hand's frame that the directives weld, X_FG, the geometry) of the scenario's hand,
    read from its model alone (a throwaway plant: the station adds G before it is finalised)."""
    hand = config.driven(SchunkWsgDriver)
    frame_name = weld_of(config.directives, hand).child.split("::", 1)[1]
    plant, scene_graph = MultibodyPlant(0.0), SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    configure_parser(parser, dict(config.package_paths))
    instance = parser.AddModelsFromUrl(model_file(config.directives, hand))[0]
    frame_F = plant.GetFrameByName(frame_name, instance)
    plant.WeldFrames(plant.world_frame(), frame_F)
    plant.Finalize()
    X_FG, gripper = grasp_frame_and_geometry(plant, scene_graph, plant.CreateDefaultContext(),
                                             instance, frame_F)
    return frame_name, X_FG, gripper
