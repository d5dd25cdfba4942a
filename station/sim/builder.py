"""``build_station``: the Drake diagram of the pick station.

MultibodyPlant + SceneGraph (VTK renderer, headless), the table (top at z_W = 0), the iiwa14-class
arm welded on the table at the world origin with the WSG-50-class gripper on its flange, an RGB-D
camera above the workspace, position control for the arm (InverseDynamicsController on a
7-DoF model with the gripper lumped) and the gripper (SchunkWsgPositionController), and objects.

Exported ports of ``Station.diagram`` (names are the contract for the other modules):

===========================  ====  ==========================================================
``iiwa.position``            in    7 joint position commands (rad)
``iiwa.state``               out   14 = measured q, v
``wsg.position``             in    1 commanded finger opening (m, 0 .. 0.110)
``wsg.force_limit``          in    1 grip force limit (N)
``wsg.state``                out   2 = opening (m), opening rate (m/s)
``wsg.force``                out   1 measured grip force (N)
``camera.rgb_image``         out   ImageRgba8U
``camera.depth_image``       out   ImageDepth32F, metres along the optical axis
``camera.label_image``       out   ImageLabel16I (RenderLabel = body index; see placement.capture)
``body_poses``               out   list of RigidTransform, indexed by BodyIndex
``contact_results``          out   ContactResults
===========================  ====  ==========================================================

``include_robot=False`` builds only table + objects + camera (no arm ports) for fast dataset
rendering. Objects are ``station.objects.ObjectSpec`` (parsed via ``add_object_to_plant``) or, for
tests and quick scripts, ``BoxSpec`` primitives added directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    Box,
    CollisionFilterDeclaration,
    GeometrySet,
    MakeRenderEngineVtk,
    ProximityProperties,
    Rgba,
    Role,
    SceneGraph,
    Sphere,
)
from pydrake.manipulation import (
    MakeMultibodyStateToWsgStateSystem,
    SchunkWsgPositionController,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
)
from pydrake.multibody.tree import ModelInstanceIndex, SpatialInertia, UnitInertia
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import StateInterpolatorWithDiscreteDerivative
from pydrake.systems.sensors import RgbdSensor

from perception import MODELS_DIR
from planning.gripper import WSG50
from station.objects import add_object_to_plant, resolve_objects
from station.objects.spec import safe_name
from station.sim.config import OBJECT_HYDROELASTIC_MODULUS_PA, StationConfig


@dataclass
class BoxSpec:
    """A primitive box object (tests, quick scripts): body frame at the box centre."""

    name: str
    object_id: int
    size: tuple[float, float, float]
    mass_kg: float = 0.1
    rgba: tuple[float, float, float, float] = (0.8, 0.2, 0.2, 1.0)
    mu: float = 0.8
    source: str = "box"


@dataclass
class StationObject:
    """One object in the station: its spec, model instance, body and local points (for placement)."""

    name: str
    object_id: int
    spec: Any
    instance: ModelInstanceIndex
    body: Any
    points_B: np.ndarray  # (N, 3) vertices of the object in its body frame


@dataclass
class Station:
    config: StationConfig
    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    objects: list[StationObject] = field(default_factory=list)
    iiwa: ModelInstanceIndex | None = None
    wsg: ModelInstanceIndex | None = None
    table: ModelInstanceIndex | None = None
    controller_plant: MultibodyPlant | None = None
    X_WC: np.ndarray = field(default_factory=lambda: np.eye(4))
    camera_sensor: Any = None
    meshcat: Any = None
    visualizer: Any = None

    @property
    def has_robot(self) -> bool:
        return self.iiwa is not None

    @property
    def intrinsics(self):
        return self.config.intrinsics

    @property
    def specs(self) -> list:
        return [o.spec for o in self.objects]

    def station_context(self, context):
        """The station diagram's context, given it or the root context of an enclosing diagram."""
        try:
            # Its own context is returned as is: pydrake's GetMyMutableContextFromRoot on the root
            # itself returns the same object kept alive by itself, so the context (~7.7 MB with the
            # cameras' caches) was never freed: the soak's steady RSS growth per trial.
            self.diagram.ValidateContext(context)
            return context
        except RuntimeError:
            pass
        try:
            return self.diagram.GetMyMutableContextFromRoot(context)
        except RuntimeError:  # already a (non-root) station subcontext
            return context

    def plant_context(self, context):
        """The plant's context, given the station's context or any enclosing root context."""
        return self.diagram.GetMutableSubsystemContext(self.plant, self.station_context(context))

    def object_by_id(self, object_id: int) -> StationObject:
        for o in self.objects:
            if o.object_id == object_id:
                return o
        raise KeyError(f"no object with object_id {object_id}")

    def grasp_frame(self):
        """The gripper's grasp frame G (planning/gripper.py convention)."""
        return self.plant.GetFrameByName("grasp_frame", self.wsg)

    def label_to_object_id(self) -> dict[int, int]:
        """RenderLabel value (the body index) -> object_id, for the objects' bodies."""
        out = {}
        for o in self.objects:
            for bi in self.plant.GetBodyIndices(o.instance):
                out[int(bi)] = o.object_id
        return out


# ---------------------------------------------------------------------- helpers

def set_diffuse_colour(plant, scene_graph, body, rgba, context=None,
                       roles=(Role.kPerception, Role.kIllustration)) -> None:
    """Replace the diffuse colour of a body's visuals: in the model (``context=None``, before a
    context exists) or in one context (a dataset view: no rebuild)."""
    inspector = scene_graph.model_inspector()
    source = plant.get_source_id()
    getters = {Role.kPerception: inspector.GetPerceptionProperties,
               Role.kIllustration: inspector.GetIllustrationProperties}
    sg_context = None if context is None else scene_graph.GetMyMutableContextFromRoot(context)
    for gid in plant.GetVisualGeometriesForBody(body):
        for role in roles:
            props = getters[role](gid)
            if props is None:
                continue
            new = type(props)(props)
            new.UpdateProperty("phong", "diffuse", Rgba(*rgba))
            if sg_context is None:
                scene_graph.RemoveRole(source, gid, role)
                scene_graph.AssignRole(source, gid, new)
            else:
                scene_graph.RemoveRole(sg_context, source, gid, role)
                scene_graph.AssignRole(sg_context, source, gid, new)


def _remove_stud_collisions(plant, scene_graph, instance) -> None:
    """With hydroelastic contact the compliant pad boxes do the gripping: drop the point studs."""
    inspector = scene_graph.model_inspector()
    source = plant.get_source_id()
    for bi in plant.GetBodyIndices(instance):
        for gid in plant.GetCollisionGeometriesForBody(plant.get_body(bi)):
            if "_stud_" in inspector.GetName(gid):
                scene_graph.RemoveRole(source, gid, Role.kProximity)


def _box_points(size) -> np.ndarray:
    s = np.asarray(size) / 2
    return np.array([[x, y, z] for x in (-s[0], s[0]) for y in (-s[1], s[1]) for z in (-s[2], s[2])])


def add_box_object(plant: MultibodyPlant, spec: BoxSpec, instance_name: str,
                   hydroelastic: bool) -> ModelInstanceIndex:
    instance = plant.AddModelInstance(instance_name)
    body = plant.AddRigidBody(spec.name, instance,
                              SpatialInertia.SolidBoxWithMass(spec.mass_kg, *spec.size))
    shape = Box(*spec.size)
    plant.RegisterVisualGeometry(body, RigidTransform(), shape, f"{spec.name}_visual",
                                 np.asarray(spec.rgba, float))
    props = ProximityProperties()
    AddContactMaterial(dissipation=5.0, point_stiffness=None,
                       friction=CoulombFriction(spec.mu, spec.mu), properties=props)
    if hydroelastic:
        AddCompliantHydroelasticProperties(resolution_hint=min(spec.size) / 2,
                                           hydroelastic_modulus=OBJECT_HYDROELASTIC_MODULUS_PA,
                                           properties=props)
    plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"{spec.name}_collision", props)
    if not hydroelastic:
        # point contact: a box face on a box gives one (jumping) contact point; spheres flush with
        # the eight corners make it rest still (the usual Drake remedy)
        r = 0.001
        for i, corner in enumerate(_box_points(spec.size)):
            p = corner - np.sign(corner) * r
            plant.RegisterCollisionGeometry(body, RigidTransform(p), Sphere(r),
                                            f"{spec.name}_corner_{i}", props)
    return instance


def _object_points(spec) -> np.ndarray:
    if isinstance(spec, BoxSpec):
        return _box_points(spec.size)
    mesh = getattr(spec, "visual_mesh", None)
    if mesh is not None:
        v = np.asarray(mesh.vertices, float)
        if len(v) > 400:  # the convex hull is enough for footprints and lowest points
            try:
                v = np.asarray(mesh.convex_hull.vertices, float)
            except Exception:  # noqa: BLE001 - degenerate meshes: keep all vertices
                pass
        return v
    return np.zeros((1, 3))


def _add_objects(plant, parser, objects, config) -> list[tuple[Any, ModelInstanceIndex]]:
    added = []
    for i, spec in enumerate(objects):
        instance_name = f"object_{i:02d}_{safe_name(spec.name)}"
        if isinstance(spec, BoxSpec):
            inst = add_box_object(plant, spec, instance_name, config.hydroelastic)
        else:
            inst = add_object_to_plant(
                plant, parser, spec, instance_name,
                Path(config.scene.cache_dir) if config.scene.cache_dir else None,
                hydroelastic_modulus=OBJECT_HYDROELASTIC_MODULUS_PA if config.hydroelastic else None)
        added.append((spec, inst))
    return added


def unique_object_ids(objects: list) -> list:
    """Repeated specs (e.g. one user mesh used several times) get fresh ids: max id so far + 1."""
    import dataclasses

    used: set[int] = set()
    out = []
    top = max((int(o.object_id) for o in objects), default=0)
    for o in objects:
        if int(o.object_id) in used:
            top += 1
            o = dataclasses.replace(o, object_id=top)
        used.add(int(o.object_id))
        out.append(o)
    return out


def _lumped_gripper_controller_plant(config: StationConfig) -> MultibodyPlant:
    """7-DoF model for inverse dynamics: the arm plus the gripper as one rigid body at the flange."""
    plant = MultibodyPlant(config.plant.time_step)
    parser = Parser(plant, "controller")
    iiwa = parser.AddModels(str(MODELS_DIR / "iiwa14.sdf"))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", iiwa))
    m = 0.988 + 2 * 0.05
    sx, sy, sz = WSG50.palm_size_m
    inertia = SpatialInertia(m, [0, 0, sz / 2], UnitInertia.SolidBox(sx, sy, sz).ShiftFromCenterOfMass([0, 0, -sz / 2]))
    body = plant.AddRigidBody("wsg_lumped", iiwa, inertia)
    plant.WeldFrames(plant.GetFrameByName("iiwa_link_ee", iiwa), body.body_frame())
    plant.Finalize()
    return plant


# ---------------------------------------------------------------------- the builder

def build_station(config: StationConfig | None = None, objects: list | None = None,
                  meshcat=None, *, add_visualizer: bool = True,
                  extra_models: Callable[[Any, Any], Any] | None = None) -> Station:
    """Build the station diagram.

    ``extra_models(plant, parser)`` is called before ``Finalize`` to add fixtures such as a bin.

    ``objects=None`` resolves ``config.scene`` (objects, count, seed) through
    ``station.objects.resolve_objects``; pass ``[]`` for an empty table. ``meshcat`` (a
    ``pydrake.geometry.Meshcat``) adds a MeshcatVisualizer and a ContactVisualizer.
    """
    config = config or StationConfig()
    if objects is None:
        objects = resolve_objects(config.scene.objects, config.scene.count, config.scene.seed,
                                  scale=config.scene.object_scale)
    objects = unique_object_ids(objects)

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(config.plant, builder)
    plant.set_name("plant")
    scene_graph.AddRenderer(config.camera.renderer_name, MakeRenderEngineVtk(config.render_params()))
    parser = Parser(plant)
    table = _add_table(plant, scene_graph, parser, config)
    _add_camera_housing(plant, scene_graph, parser, config.X_WC)
    iiwa, wsg = _add_robot(plant, scene_graph, parser, config) if config.robot.include else (None, None)
    if extra_models is not None:
        extra_models(plant, parser)
    added = _add_objects(plant, parser, objects, config)
    plant.Finalize()
    if config.robot.include:
        _set_robot_defaults(plant, scene_graph, iiwa, wsg, config)
    station_objects = [StationObject(spec.name, int(spec.object_id), spec, inst,
                                     plant.get_body(plant.GetBodyIndices(inst)[0]),
                                     _object_points(spec)) for spec, inst in added]

    sensor = _add_camera(builder, scene_graph, config)
    controller_plant = None
    if config.robot.include:
        controller_plant = _add_arm_control(builder, plant, iiwa, config)
        _add_gripper_control(builder, plant, wsg, config)
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    visualizer = None
    if meshcat is not None and add_visualizer:
        from pydrake.geometry import MeshcatVisualizer
        from pydrake.multibody.meshcat import ContactVisualizer

        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
        ContactVisualizer.AddToBuilder(builder, plant, meshcat)

    diagram = builder.Build()
    diagram.set_name("station")
    return Station(config=config, diagram=diagram, plant=plant, scene_graph=scene_graph,
                   objects=station_objects, iiwa=iiwa, wsg=wsg, table=table,
                   controller_plant=controller_plant, X_WC=config.X_WC, camera_sensor=sensor,
                   meshcat=meshcat, visualizer=visualizer)


def _add_table(plant, scene_graph, parser, config: StationConfig) -> ModelInstanceIndex:
    """The table, top at z_W = 0, in the configured colour."""
    table = parser.AddModels(str(MODELS_DIR / "table.sdf"))[0]
    table_body = plant.GetBodyByName("table_top", table)
    plant.WeldFrames(plant.world_frame(), table_body.body_frame())
    set_diffuse_colour(plant, scene_graph, table_body, config.scene.table_rgba)
    return table


def _add_camera_housing(plant, scene_graph, parser, X_WC: np.ndarray) -> None:
    """The camera's housing, welded at the nominal X_WC, for the viewer only.

    Its perception role is removed: the housing stays welded at the nominal X_WC while the
    dataset jitters the sensor (RgbdSensor.SetX_PB), so a lens lifted > 15 mm rendered the
    housing's inside (all dark, depth too close = missing, no labels); a camera never sees its
    own housing.
    """
    mount = parser.AddModels(str(MODELS_DIR / "camera_mount.sdf"))[0]
    body = plant.GetBodyByName("camera_link", mount)
    plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform(X_WC))
    for gid in plant.GetVisualGeometriesForBody(body):
        scene_graph.RemoveRole(plant.get_source_id(), gid, Role.kPerception)


def _add_robot(plant, scene_graph, parser, config: StationConfig):
    """The arm welded at the world origin, the gripper welded on its flange."""
    iiwa = parser.AddModels(str(MODELS_DIR / "iiwa14.sdf"))[0]
    wsg = parser.AddModels(str(MODELS_DIR / "wsg50.sdf"))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", iiwa))
    plant.WeldFrames(plant.GetFrameByName("iiwa_link_ee", iiwa), plant.GetFrameByName("body", wsg))
    if config.hydroelastic:
        _remove_stud_collisions(plant, scene_graph, wsg)
    return iiwa, wsg


def _set_robot_defaults(plant, scene_graph, iiwa, wsg, config: StationConfig) -> None:
    """No self-contact between arm and gripper; the home pose as the default state."""
    robot_bodies = [plant.get_body(b) for inst in (iiwa, wsg) for b in plant.GetBodyIndices(inst)]
    geoms = GeometrySet([g for b in robot_bodies for g in plant.GetCollisionGeometriesForBody(b)])
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(geoms))
    plant.SetDefaultPositions(iiwa, np.asarray(config.robot.iiwa_home_q))
    half = config.robot.wsg_home_opening_m / 2
    plant.SetDefaultPositions(wsg, np.array([-half, half]))


def _add_camera(builder, scene_graph, config: StationConfig) -> RgbdSensor:
    """The RGB-D sensor at X_WC, its three images exported as ``camera.*``."""
    # Drake's CameraConfig makes the cameras; ApplyCameraConfig would also add an LCM image
    # publisher that renders at ``fps`` all simulation long, where the station renders only when a
    # capture asks for it
    color_cam, depth_cam = config.camera.MakeCameras()
    sensor = builder.AddSystem(RgbdSensor(scene_graph.world_frame_id(), RigidTransform(config.X_WC),
                                          color_cam, depth_cam))
    sensor.set_name("camera")
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    builder.ExportOutput(sensor.color_image_output_port(), "camera.rgb_image")
    builder.ExportOutput(sensor.depth_image_32F_output_port(), "camera.depth_image")
    builder.ExportOutput(sensor.label_image_output_port(), "camera.label_image")
    return sensor


def _add_arm_control(builder, plant, iiwa, config: StationConfig) -> MultibodyPlant:
    """Joint position control: desired state from ``iiwa.position``, inverse dynamics on a 7-DoF
    model with the gripper lumped. Returns that controller plant."""
    controller_plant = _lumped_gripper_controller_plant(config)
    n = controller_plant.num_positions()
    ctrl = builder.AddSystem(InverseDynamicsController(
        controller_plant, kp=np.full(n, config.robot.iiwa_kp), ki=np.full(n, config.robot.iiwa_ki),
        kd=np.full(n, config.robot.iiwa_kd), has_reference_acceleration=False))
    ctrl.set_name("iiwa_controller")
    builder.Connect(plant.get_state_output_port(iiwa), ctrl.get_input_port_estimated_state())
    builder.Connect(ctrl.get_output_port_control(), plant.get_actuation_input_port(iiwa))
    interp = builder.AddSystem(StateInterpolatorWithDiscreteDerivative(
        n, config.plant.time_step, suppress_initial_transient=True))
    interp.set_name("iiwa_desired_state")
    builder.Connect(interp.get_output_port(), ctrl.get_input_port_desired_state())
    builder.ExportInput(interp.get_input_port(), "iiwa.position")
    builder.ExportOutput(plant.get_state_output_port(iiwa), "iiwa.state")
    return controller_plant


def _add_gripper_control(builder, plant, wsg, config: StationConfig) -> None:
    """The WSG position controller: ``wsg.position`` / ``wsg.force_limit`` in, state and force out."""
    wsg_ctrl = builder.AddSystem(SchunkWsgPositionController(
        default_force_limit=config.robot.wsg_force_limit_n))
    wsg_ctrl.set_name("wsg_controller")
    builder.Connect(plant.get_state_output_port(wsg), wsg_ctrl.get_state_input_port())
    builder.Connect(wsg_ctrl.get_generalized_force_output_port(), plant.get_actuation_input_port(wsg))
    builder.ExportInput(wsg_ctrl.get_desired_position_input_port(), "wsg.position")
    builder.ExportInput(wsg_ctrl.get_force_limit_input_port(), "wsg.force_limit")
    wsg_state = builder.AddSystem(MakeMultibodyStateToWsgStateSystem())
    builder.Connect(plant.get_state_output_port(wsg), wsg_state.get_input_port())
    builder.ExportOutput(wsg_state.get_output_port(), "wsg.state")
    builder.ExportOutput(wsg_ctrl.get_grip_force_output_port(), "wsg.force")


def fix_default_inputs(station: Station, context, q: np.ndarray | None = None,
                       opening_m: float | None = None) -> None:
    """Fix the robot's exported inputs (to hold ``q`` / ``opening_m``; default: the home pose)."""
    if not station.has_robot:
        return
    cfg = station.config
    d = station.diagram
    context = station.station_context(context)
    if q is None:
        q = station.plant.GetPositions(station.plant_context(context), station.iiwa)
    d.GetInputPort("iiwa.position").FixValue(context, np.asarray(q, float))
    d.GetInputPort("wsg.position").FixValue(
        context, [cfg.robot.wsg_home_opening_m if opening_m is None else float(opening_m)])
    d.GetInputPort("wsg.force_limit").FixValue(context, [cfg.robot.wsg_force_limit_n])
