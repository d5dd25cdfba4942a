"""``StationConfig``: the station's scenario, Drake's own config types nested, loaded from YAML.

As in Drake's ``examples/hardware_sim`` scenarios, the hardware is described by Drake's config
structs (``MultibodyPlantConfig``, ``CameraConfig`` with its ``RenderEngineVtkParams``,
``VisualizationConfig``) next to our own ``RobotConfig``, and the scene (what lies on the table)
is kept apart in ``SceneConfig``. ``yaml_load_typed`` reads any subset of the fields::

    scene: {objects: [random], count: 3, seed: 7}
    plant: {time_step: 0.001, contact_model: hydroelastic_with_fallback}
    camera:
      z_far: 1.5
      X_PB: {translation: [0.55, 0.0, 0.9], rotation: !Rpy {deg: [180.0, 0.0, -90.0]}}

Every field has a default that just works: a 640x480 RealSense-like camera 0.8 m above the centre
of a 0.32 m square workspace at (0.55, 0, 0), looking straight down (optical axis -z_W, image "up"
= +x_W, away from the robot), point contact + SAP at a 2 ms step (chosen by measurement, README
"Station"), five household objects, seed 0.
"""


import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.schema import Rotation, Transform
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.geometry import RenderEngineVtkParams, Rgba
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from perception.camera import CameraIntrinsics
from planning.motion import IIWA_HOME_Q
from station.sim.limits import FIELDS

# The table top is the world's z = 0 plane (models/table.sdf); the robot base stands on it.
TABLE_Z = 0.0
RENDERER = "vtk"
# Compliant objects' modulus (Pa) when contact is hydroelastic (objects and test boxes alike).
OBJECT_HYDROELASTIC_MODULUS_PA = 2e6


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_number_types(text: str) -> None:
    """The number fields of FIELDS in a config's YAML, read before Drake's loader: a float where
    an integer goes (``count: 2.5``, ``seed: 1e9``) or text where a number goes is a ValueError
    naming the field (Drake's loader says ``invalid literal for int()`` without one). Drake's
    tags (``!Rpy``, ``!FocalLength``, ...) are read as plain mappings here."""
    import yaml

    class _Loader(yaml.SafeLoader):
        pass

    def any_tag(loader, suffix, node):
        if isinstance(node, yaml.MappingNode):
            return loader.construct_mapping(node)
        if isinstance(node, yaml.SequenceNode):
            return loader.construct_sequence(node)
        return loader.construct_scalar(node)

    _Loader.add_multi_constructor("!", any_tag)
    try:
        d = yaml.load(text, _Loader)
    except yaml.YAMLError:
        return                      # Drake's loader says where
    if not isinstance(d, dict):
        return
    for name, r in FIELDS.items():
        part, attr = name.split(".")
        section = d.get(part)
        if not isinstance(section, dict) or attr not in section:
            continue
        v = section[attr]
        if isinstance(v, str):
            try:
                v = float(v) if r.kind is float else int(v)
            except ValueError:
                pass
        if r.kind is int and (isinstance(v, bool) or not isinstance(v, int)):
            raise ValueError(f"{name}: expected an integer, got {section[attr]!r}")
        if r.kind is float and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise ValueError(f"{name}: expected a number, got {section[attr]!r}")
        r.check(float(v) if r.kind is float else v, name)


def default_plant() -> MultibodyPlantConfig:
    # point contact + SAP at 2 ms: settles in ~1.2 s, 5-8x faster than hydroelastic (README)
    return MultibodyPlantConfig(time_step=0.002, contact_model="point",
                                discrete_contact_approximation="sap",
                                penetration_allowance=0.0002)


def default_camera() -> CameraConfig:
    """640x480, fx = fy = 615 (RealSense D415-like), 0.8 m above the workspace, looking down."""
    return CameraConfig(
        name="camera", width=640, height=480, focal=CameraConfig.FocalLength(x=615.0, y=615.0),
        clipping_near=0.01, clipping_far=10.0, z_near=0.10, z_far=2.0,
        X_PB=Transform(translation=[0.55, 0.0, 0.80],
                       rotation=Rotation(RollPitchYaw(np.radians([180.0, 0.0, -90.0])))),
        renderer_name=RENDERER, renderer_class=RenderEngineVtkParams(),
        background=Rgba(0.8, 0.898, 1.0, 1.0), fps=10.0, rgb=True, depth=True, label=True)


@dataclass
class SceneConfig:
    """What lies on the table, where, and how it is dropped and settled."""

    objects: list[str] = field(default_factory=lambda: ["household"])  # household | random | files
    count: int = 5
    seed: int = 0
    object_scale: float = 1.0                  # for user meshes
    workspace_center: list[float] = field(default_factory=lambda: [0.55, 0.0])
    workspace_size_m: float = 0.32
    drop_height_m: float = 0.01                # gap between an object's lowest point and the table
    settle_max_time_s: float = 3.0
    settle_speed_tol: float = 0.002            # m/s (and rad/s x 0.1 m): at rest below this
    table_rgba: list[float] = field(default_factory=lambda: [0.62, 0.50, 0.38, 1.0])
    cache_dir: str | None = None               # object SDF/OBJ cache; None = station.objects.cache_root()


@dataclass
class RobotConfig:
    """The arm and gripper hardware and their controllers."""

    include: bool = True                       # False: table + objects + camera only (rendering)
    iiwa_home_q: list[float] = field(default_factory=lambda: list(IIWA_HOME_Q))
    iiwa_kp: float = 100.0
    iiwa_kd: float = 20.0
    iiwa_ki: float = 1.0
    wsg_home_opening_m: float = 0.107
    wsg_force_limit_n: float = 40.0


@dataclass
class StationConfig:
    scene: SceneConfig = field(default_factory=SceneConfig)
    plant: MultibodyPlantConfig = field(default_factory=default_plant)
    camera: CameraConfig = field(default_factory=default_camera)
    robot: RobotConfig = field(default_factory=RobotConfig)
    visualization: VisualizationConfig = field(default_factory=VisualizationConfig)

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Refuse values the station cannot run with (ValueError naming the field). A number is
        checked with the Range of station/sim/limits.py that its flag uses too (``scene --seed``
        and ``scene: {seed: ...}`` refuse the same values, NaN and inf included)."""
        for name, r in FIELDS.items():
            part, attr = name.split(".")
            r.check(getattr(getattr(self, part), attr), name)
        s, cam, robot = self.scene, self.camera, self.robot
        q = list(robot.iiwa_home_q)
        if len(q) != 7 or not all(_finite(v) for v in q):
            raise ValueError("robot.iiwa_home_q: expected 7 finite joint angles")
        if not 0 < cam.z_near < cam.z_far:
            raise ValueError(f"camera: expected 0 < z_near < z_far, got {cam.z_near}, {cam.z_far}")
        if not 0 < cam.clipping_near < cam.clipping_far:
            raise ValueError(f"camera: expected 0 < clipping_near < clipping_far, got {cam.clipping_near}, "
                             f"{cam.clipping_far}")
        focal = cam.focal
        if isinstance(focal, CameraConfig.FocalLength):
            for axis in ("x", "y"):
                v = getattr(focal, axis)
                if v is not None and not (_finite(v) and v > 0):
                    raise ValueError(f"camera.focal.{axis}: {v} is out of range: expected a number greater than 0")
            if focal.x is None and focal.y is None:
                raise ValueError("camera.focal: expected x and/or y")
        else:
            for axis in ("x", "y"):
                v = getattr(focal, axis)
                if v is not None and not (_finite(v) and 0 < v < 180):
                    raise ValueError(f"camera.focal.{axis}: {v} is out of range: expected degrees "
                                     "greater than 0 and less than 180")
        for axis in ("center_x", "center_y"):
            v = getattr(cam, axis)
            if v is not None and not _finite(v):
                raise ValueError(f"camera.{axis}: {v} is not a finite number")
        if cam.output_delay >= 1.0 / cam.fps:
            raise ValueError(f"camera.output_delay: {cam.output_delay} is out of range: expected less "
                             f"than 1 / fps = {1.0 / cam.fps:g} s")
        if not cam.name or not cam.renderer_name:
            raise ValueError("camera: expected a name and a renderer_name (non-empty)")
        if self.plant.time_step <= 0:
            raise ValueError("plant.time_step: expected > 0 (the station is a discrete plant)")
        if not isinstance(cam.renderer_class, RenderEngineVtkParams):
            raise ValueError("camera.renderer_class: expected !RenderEngineVtkParams (the station "
                             "renders with VTK, headless)")
        if not isinstance(s.objects, list) or not s.objects or not all(isinstance(o, str) and o
                                                                        for o in s.objects):
            raise ValueError(f"scene.objects: expected a non-empty list of household, random, "
                             f"categories or mesh file paths, got {s.objects!r}")
        if len(s.workspace_center) != 2 or not all(_finite(v) for v in s.workspace_center):
            raise ValueError("scene.workspace_center: expected 2 finite numbers (x, y in metres)")
        if len(s.table_rgba) != 4 or not all(_finite(v) and 0 <= v <= 1 for v in s.table_rgba):
            raise ValueError("scene.table_rgba: expected 4 numbers from 0 to 1")

    def check_with_drake(self) -> None:
        """What only Drake can say: the plant config as AddMultibodyPlant reads it (contact model
        names, tolerances), in a throwaway builder. A failed Drake check is a ValueError naming
        ``plant`` (Drake raises RuntimeError, or SystemExit for a failed condition)."""
        from pydrake.multibody.plant import AddMultibodyPlant
        from pydrake.systems.framework import DiagramBuilder

        try:
            AddMultibodyPlant(self.plant, DiagramBuilder())
        except (RuntimeError, ValueError, SystemExit) as e:
            text = str(e).strip().splitlines()
            raise ValueError(f"plant: {text[0] if text else type(e).__name__}") from None

    # ------------------------------------------------------------------ derived
    @property
    def X_WC(self) -> np.ndarray:
        """The camera's pose in the world (4x4; C: +x right, +y down, +z along the optical axis).

        Entries within 1e-12 of zero are zero: roll-pitch-yaw in degrees leaves cos(90 deg) =
        6e-17 in an axis-aligned camera's rotation, which would move every projected label by
        1e-13 px against the exact pose (and make results depend on how the pose was written).
        """
        X = self.camera.X_PB.GetDeterministicValue().GetAsMatrix4()
        X[np.abs(X) < 1e-12] = 0.0
        return X

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The camera model of the whole project (perception.camera) for this camera."""
        cx, cy = self.camera.principal_point()
        return CameraIntrinsics(self.camera.width, self.camera.height, self.camera.focal_x(),
                                self.camera.focal_y(), float(cx), float(cy))

    @property
    def depth_range_m(self) -> tuple[float, float]:
        return float(self.camera.z_near), float(self.camera.z_far)

    @property
    def hydroelastic(self) -> bool:
        return self.plant.contact_model != "point"

    def render_params(self) -> RenderEngineVtkParams:
        """The VTK renderer's parameters, with the camera's background as the clear colour."""
        params = copy.deepcopy(self.camera.renderer_class)
        bg = self.camera.background
        params.default_clear_color = np.array([bg.r(), bg.g(), bg.b()])
        return params

    # ------------------------------------------------------------------ changes, YAML
    def with_scene(self, **changes) -> "StationConfig":
        """A copy with some scene fields changed (the hardware shared)."""
        return dataclasses.replace(self, scene=dataclasses.replace(self.scene, **changes))

    def with_robot(self, **changes) -> "StationConfig":
        return dataclasses.replace(self, robot=dataclasses.replace(self.robot, **changes))

    def to_yaml(self) -> str:
        return yaml_dump_typed(self)

    @classmethod
    def from_yaml_text(cls, text: str, where: str = "station config") -> "StationConfig":
        """Parse YAML text; a wrong field, type or value raises ValueError naming ``where``."""
        if not text.strip():
            raise ValueError(f"{where}: empty file, expected a YAML mapping of StationConfig fields "
                             "(scene, plant, camera, robot, visualization)")
        try:
            _check_number_types(text)
            config = yaml_load_typed(schema=cls, data=text)
            config.check()          # the loader sets fields after construction
            config.check_with_drake()
            return config
        except AssertionError:      # Drake's loader: a section that is not a mapping
            raise ValueError(f"{where}: expected a mapping of fields in each section (scene, plant, "
                             "camera, robot, visualization)") from None
        except (RuntimeError, ValueError, TypeError, SystemExit) as e:
            first = str(e).strip().splitlines()
            raise ValueError(f"{where}: {first[0] if first else type(e).__name__}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> "StationConfig":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"station config file not found: {path}")
        return cls.from_yaml_text(path.read_text(), str(path))
