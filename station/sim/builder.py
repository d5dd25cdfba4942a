"""``build_station``: the Drake diagram of the pick station, built from its scenario.

``AddMultibodyPlant`` from ``plant_config`` (Drake's ``ApplyMultibodyPlantConfig``), the models
of ``directives`` (``ProcessModelDirectives``, packages from station/sim/scenario.py), each camera
of ``cameras`` (``ApplyCameraConfig``; its housing welded at the camera for the viewer), the
drivers of ``model_drivers`` (station/sim/drivers.py: ports or LCM), the objects of ``scene``,
and with a Meshcat ``ApplyVisualizationConfig``. The gripper's grasp frame and geometry come from
the loaded hand model (station/sim/gripper_model.py).

Exported ports of ``Station.diagram`` in ``DriverMode.PORTS`` (the names of the manipulation
course's ``MakeHardwareStation``; ``iiwa`` / ``wsg`` are the driven models' names):

=============================  ====  ========================================================
``iiwa.position``              in    7 joint position commands (rad)
``iiwa.state_estimated``       out   14 = measured q, estimated v (also ``iiwa.position_measured``,
                                     ``iiwa.velocity_estimated``, ``iiwa.torque_*``, ...)
``wsg.position``               in    1 commanded finger opening (m, 0 .. 0.110)
``wsg.force_limit``            in    1 grip force limit (N)
``wsg.state_measured``         out   2 = opening (m), opening rate (m/s)
``wsg.force_measured``         out   1 measured grip force (N)
``<camera>.rgb_image``         out   ImageRgba8U, one set per camera of ``cameras``
``<camera>.depth_image``       out   ImageDepth32F, metres along the optical axis
``<camera>.label_image``       out   ImageLabel16I (RenderLabel = body index; see placement.capture)
``body_poses``                 out   list of RigidTransform, indexed by BodyIndex
``contact_results``            out   ContactResults
=============================  ====  ========================================================

``robot.include: false`` leaves out the driven models (table + objects + cameras: fast dataset
rendering). Objects are ``station.objects.ObjectSpec`` (parsed via ``add_object_to_plant``) or,
for tests and quick scripts, ``BoxSpec`` primitives added directly.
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
    ProximityProperties,
    Rgba,
    Role,
    SceneGraph,
    Sphere,
)
from pydrake.lcm import DrakeLcmParams
from pydrake.manipulation import IiwaDriver, SchunkWsgDriver
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, ModelInstanceIndex, SpatialInertia
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import ApplyLcmBusConfig
from pydrake.systems.sensors import ApplyCameraConfig

from perception import MODELS_DIR
from planning.gripper import GripperGeometry
from station.objects import add_object_to_plant, resolve_objects
from station.objects.spec import safe_name
from station.sim.config import OBJECT_HYDROELASTIC_MODULUS_PA, StationConfig
from station.sim.drivers import DriverMode, add_lcm_drivers, add_port_drivers
from station.sim.gripper_model import hand_grasp_frame
from station.sim.scenario import NO_LCM, configure_parser, without_models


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
    camera_sensor: Any = None                  # the detector camera's RgbdSensor
    meshcat: Any = None
    visualizer: Any = None
    gripper: GripperGeometry = field(default_factory=GripperGeometry)   # as loaded (gripper_model)
    X_FG: np.ndarray = field(default_factory=lambda: np.eye(4))         # G in the hand's weld frame F
    drivers: DriverMode = DriverMode.PORTS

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
        """The gripper's grasp frame G (planning/gripper.py convention), as the hand model gives
        it or as station/sim/gripper_model.py finds it."""
        return self.plant.GetFrameByName("grasp_frame", self.wsg)

    @property
    def arm_name(self) -> str:
        return self.config.driven(IiwaDriver)

    @property
    def hand_name(self) -> str:
        return self.config.driven(SchunkWsgDriver)

    def port(self, name: str) -> str:
        """A MakeHardwareStation port name for the arm or hand: ``port("iiwa.position")`` is
        ``<arm model>.position`` (the names follow the scenario's model names)."""
        model, _, rest = name.partition(".")
        return f"{ {'iiwa': self.arm_name, 'wsg': self.hand_name}.get(model, model)}.{rest}"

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


# ---------------------------------------------------------------------- the builder

def build_station(config: StationConfig | None = None, objects: list | None = None,
                  meshcat=None, *, add_visualizer: bool = True,
                  extra_models: Callable[[Any, Any], Any] | None = None,
                  drivers: DriverMode = DriverMode.PORTS, lcm_buses=None) -> Station:
    """Build the station diagram from its scenario.

    ``extra_models(plant, parser)`` is called before ``Finalize`` to add fixtures such as a bin.
    ``objects=None`` resolves ``config.scene`` (objects, count, seed) through
    ``station.objects.resolve_objects``; pass ``[]`` for an empty table. ``meshcat`` (a
    ``pydrake.geometry.Meshcat``) applies the scenario's ``visualization``. ``drivers``: exported
    ports (the trials) or LCM (the simulated cell), there on ``lcm_buses`` (a ``LcmBuses``; by
    default the scenario's ``lcm_buses``, applied with ``ApplyLcmBusConfig``). With ports the
    buses are Drake's opt-out ``memq://null``: nothing is published.
    """
    config = config or StationConfig()
    if objects is None:
        objects = resolve_objects(config.scene.objects, config.scene.count, config.scene.seed,
                                  scale=config.scene.object_scale)
    objects = unique_object_ids(objects)

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(config.plant_config, builder)
    parser = Parser(plant)
    configure_parser(parser, dict(config.package_paths))
    include = config.robot.include
    directives = config.directives if include else without_models(config.directives, config.model_drivers)
    models = ProcessModelDirectives(ModelDirectives(directives=directives), plant, parser)
    table = _colour_table(plant, scene_graph, config)
    for camera in config.cameras.values():
        _add_camera_housing(plant, scene_graph, parser, config.X_PB(camera))
    iiwa = plant.GetModelInstanceByName(config.driven(IiwaDriver)) if include else None
    wsg = plant.GetModelInstanceByName(config.driven(SchunkWsgDriver)) if include else None
    if include and config.hydroelastic:
        _remove_stud_collisions(plant, scene_graph, wsg)
    frame_F, X_FG, gripper = hand_grasp_frame(config)
    if include and not plant.HasFrameNamed("grasp_frame", wsg):
        plant.AddFrame(FixedOffsetFrame("grasp_frame", plant.GetFrameByName(frame_F, wsg),
                                        RigidTransform(X_FG)))
    if extra_models is not None:
        extra_models(plant, parser)
    added = _add_objects(plant, parser, objects, config)
    plant.Finalize()
    station_objects = [StationObject(spec.name, int(spec.object_id), spec, inst,
                                     plant.get_body(plant.GetBodyIndices(inst)[0]),
                                     _object_points(spec)) for spec, inst in added]

    if lcm_buses is None:
        buses = config.lcm_buses if drivers is DriverMode.LCM else {
            name: DrakeLcmParams(lcm_url=NO_LCM) for name in config.lcm_buses}
        lcm_buses = ApplyLcmBusConfig(dict(buses), builder)
    sensors = {name: _add_camera(builder, config, camera, lcm_buses)
               for name, camera in config.cameras.items()}
    controller_plant = None
    if include:
        _set_robot_defaults(plant, scene_graph, iiwa, wsg, config)
        context = plant.CreateDefaultContext()
        if drivers is DriverMode.PORTS:
            controller_plant = add_port_drivers(builder, plant, context, config)
        else:
            add_lcm_drivers(builder, plant, config, models, lcm_buses)
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    if meshcat is not None and add_visualizer:
        from pydrake.visualization import ApplyVisualizationConfig

        ApplyVisualizationConfig(config.visualization, builder, lcm_buses, plant, scene_graph,
                                 meshcat=meshcat)

    diagram = builder.Build()
    diagram.set_name("station")
    return Station(config=config, diagram=diagram, plant=plant, scene_graph=scene_graph,
                   objects=station_objects, iiwa=iiwa, wsg=wsg, table=table,
                   controller_plant=controller_plant, X_WC=config.X_WC,
                   camera_sensor=sensors[config.detector_camera], meshcat=meshcat,
                   visualizer=_illustration_visualizer(diagram), gripper=gripper, X_FG=X_FG,
                   drivers=DriverMode(drivers))


def _illustration_visualizer(diagram):
    """The MeshcatVisualizer that ApplyVisualizationConfig added for illustration, if any."""
    from pydrake.geometry import MeshcatVisualizer

    for system in diagram.GetSystems():
        if isinstance(system, MeshcatVisualizer) and "illustration" in system.get_name():
            return system
    return None


def _colour_table(plant, scene_graph, config: StationConfig) -> ModelInstanceIndex | None:
    """The scene's table colour on the model named ``table`` (when the directives have one)."""
    if not plant.HasModelInstanceNamed("table"):
        return None
    table = plant.GetModelInstanceByName("table")
    for b in plant.GetBodyIndices(table):
        set_diffuse_colour(plant, scene_graph, plant.get_body(b), config.scene.table_rgba)
    return table


def _add_camera_housing(plant, scene_graph, parser, X_WC: np.ndarray) -> None:
    """A camera's housing, welded at its nominal pose, for the viewer only.

    Its perception role is removed: the housing stays welded at the nominal X_WC while the
    dataset jitters the sensor (RgbdSensor.SetX_PB), so a lens lifted > 15 mm rendered the
    housing's inside (all dark, depth too close = missing, no labels); a camera never sees its
    own housing.
    """
    mount = parser.AddModels(str(MODELS_DIR / "camera_mount.sdf"))[-1]
    body = plant.GetBodyByName("camera_link", mount)
    plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform(X_WC))
    for gid in plant.GetVisualGeometriesForBody(body):
        scene_graph.RemoveRole(plant.get_source_id(), gid, Role.kPerception)


def _set_robot_defaults(plant, scene_graph, iiwa, wsg, config: StationConfig) -> None:
    """No self-contact between arm and gripper; the home pose as the default state."""
    robot_bodies = [plant.get_body(b) for inst in (iiwa, wsg) for b in plant.GetBodyIndices(inst)]
    geoms = GeometrySet([g for b in robot_bodies for g in plant.GetCollisionGeometriesForBody(b)])
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(geoms))
    plant.SetDefaultPositions(iiwa, np.asarray(config.robot.iiwa_home_q))
    half = config.robot.wsg_home_opening_m / 2
    plant.SetDefaultPositions(wsg, np.array([-half, half]))


def _add_camera(builder, config: StationConfig, camera, lcm_buses):
    """Drake's ApplyCameraConfig (its background as the VTK clear colour), the three images
    exported as ``<name>.rgb_image`` / ``.depth_image`` / ``.label_image``. On an opt-out bus
    nothing is published: the station renders only when a capture asks."""
    import copy

    camera = copy.deepcopy(camera)
    camera.renderer_class = config.render_params(camera)
    ApplyCameraConfig(config=camera, builder=builder, lcm_buses=lcm_buses)
    sensor = builder.GetSubsystemByName(f"rgbd_sensor_{camera.name}")
    builder.ExportOutput(sensor.color_image_output_port(), f"{camera.name}.rgb_image")
    builder.ExportOutput(sensor.depth_image_32F_output_port(), f"{camera.name}.depth_image")
    builder.ExportOutput(sensor.label_image_output_port(), f"{camera.name}.label_image")
    return sensor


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
    if station.drivers is not DriverMode.PORTS:
        return
    d.GetInputPort(station.port("iiwa.position")).FixValue(context, np.asarray(q, float))
    d.GetInputPort(station.port("wsg.position")).FixValue(
        context, [cfg.robot.wsg_home_opening_m if opening_m is None else float(opening_m)])
    d.GetInputPort(station.port("wsg.force_limit")).FixValue(context, [cfg.robot.wsg_force_limit_n])
