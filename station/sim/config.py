"""``StationConfig``: the station's scenario in Drake's own form, plus our scene, loaded from YAML.

The fields Drake users know from ``examples/hardware_sim``'s ``Scenario`` and the manipulation
course's ``MakeHardwareStation``: ``directives`` (``add_model`` / ``add_weld``, ``package://``
URLs; our models are ``package://grasp_station/...``), ``model_drivers`` (``IiwaDriver``,
``SchunkWsgDriver``), ``cameras`` (``CameraConfig``), ``lcm_buses``, ``plant_config``,
``visualization``; then ours: ``scene`` (what lies on the table), ``robot`` (home pose, gripper
opening and force), ``package_paths`` (local package folders), ``hardware`` (the safety limits of
hardware mode), ``detector_camera`` and ``detector_weights`` (the checkpoint the detector source
loads unless ``--weights`` names another: a hand other than ours has its own). ``yaml_load_typed`` reads any subset over the defaults
(a map such as ``cameras`` merges key by key; a list such as ``directives`` is replaced)::

    scene: {objects: [random], count: 3, seed: 7}
    plant_config: {time_step: 0.001, contact_model: hydroelastic_with_fallback}
    cameras:
      camera: {z_far: 1.5}

The defaults are ``models/scenarios/default.yaml``: our arm, gripper and table, a 640x480
RealSense-like camera 0.8 m above the centre of a 0.32 m square workspace at (0.55, 0, 0), looking
straight down (image "up" = +x_W), point contact + SAP at a 2 ms step, five household objects.
"""


import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Union

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.geometry import RenderEngineVtkParams
from pydrake.lcm import DrakeLcmParams
from pydrake.manipulation import IiwaDriver, SchunkWsgDriver
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from perception.camera import CameraIntrinsics
from planning.motion import IIWA_HOME_Q
from station.sim.config_checks import check_config, check_number_types, check_with_drake
from station.sim.scenario import (
    default_camera,
    default_directives,
    default_drivers,
    default_lcm_buses,
    default_plant,
)

# The table top is the world's z = 0 plane (models/table.sdf); the robot base stands on it.
TABLE_Z = 0.0
# Compliant objects' modulus (Pa) when contact is hydroelastic (objects and test boxes alike).
OBJECT_HYDROELASTIC_MODULUS_PA = 2e6
SECTIONS = ("directives, model_drivers, cameras, lcm_buses, plant_config, visualization, scene, "
            "robot, package_paths, hardware, detector_camera, detector_weights")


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
    """The arm's home pose and the gripper's opening and force (the drivers are model_drivers)."""

    include: bool = True                       # False: table + objects + camera only (rendering)
    iiwa_home_q: list[float] = field(default_factory=lambda: list(IIWA_HOME_Q))
    wsg_home_opening_m: float = 0.107
    wsg_force_limit_n: float = 40.0


@dataclass
class HardwareConfig:
    """What hardware mode may do with a real robot: the status watchdog and the motion limits."""

    first_status_timeout_s: float = 5.0        # no robot status by then: exit, nothing sent
    status_timeout_s: float = 0.25             # status older than this while running: hold, exit
    velocity_fraction: float = 0.9             # of the model's joint speed limits (plans use 0.8)
    joint_margin_rad: float = 0.05             # inside the model's joint position limits
    # the grasp frame's box in the world (m): the workspace, the home pose, the lift above them
    workspace_min_m: list[float] = field(default_factory=lambda: [0.15, -0.45, 0.0])
    workspace_max_m: list[float] = field(default_factory=lambda: [0.85, 0.45, 0.80])

    def check(self) -> None:
        lo, hi = self.workspace_min_m, self.workspace_max_m
        if len(lo) != 3 or len(hi) != 3 or not all(a < b for a, b in zip(lo, hi)):
            raise ValueError("hardware.workspace_min_m, workspace_max_m: expected 3 numbers each, "
                             "min < max on every axis")


@dataclass
class StationConfig:
    directives: list[ModelDirective] = field(default_factory=default_directives)
    model_drivers: Mapping[str, Union[IiwaDriver, SchunkWsgDriver]] = field(default_factory=default_drivers)
    cameras: Mapping[str, CameraConfig] = field(default_factory=lambda: {"camera": default_camera()})
    lcm_buses: Mapping[str, DrakeLcmParams] = field(default_factory=default_lcm_buses)
    plant_config: MultibodyPlantConfig = field(default_factory=default_plant)
    visualization: VisualizationConfig = field(default_factory=VisualizationConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    package_paths: Mapping[str, str] = field(default_factory=dict)
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    detector_camera: str = "camera"            # the camera whose images the detector reads
    detector_weights: str = "default"          # a shipped name (perception/weights.py) or a path

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Refuse values the station cannot run with (ValueError naming the field); a number is
        checked with the Range of station/sim/limits.py that its flag uses too."""
        check_config(self)

    # ------------------------------------------------------------------ the parts
    @property
    def plant(self) -> MultibodyPlantConfig:
        return self.plant_config

    @property
    def camera(self) -> CameraConfig:
        """The detector's camera."""
        return self.cameras[self.detector_camera]

    def driven(self, kind: type) -> str:
        """The model instance name of the one driver of ``kind`` (IiwaDriver, SchunkWsgDriver)."""
        return next(name for name, d in self.model_drivers.items() if isinstance(d, kind))

    # ------------------------------------------------------------------ derived
    @property
    def X_WC(self) -> np.ndarray:
        """The detector camera's pose in the world (4x4; C: +x right, +y down, +z along the
        optical axis)."""
        return self.X_PB(self.camera)

    @staticmethod
    def X_PB(camera: CameraConfig) -> np.ndarray:
        """A camera's pose in its parent (the world), 4x4. Entries within 1e-12 of zero are zero:
        roll-pitch-yaw in degrees leaves cos(90 deg) = 6e-17 in an axis-aligned camera's
        rotation, which would move every projected label by 1e-13 px against the exact pose."""
        X = camera.X_PB.GetDeterministicValue().GetAsMatrix4()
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

    @staticmethod
    def render_params(camera: CameraConfig) -> RenderEngineVtkParams:
        """A camera's VTK renderer parameters, with its background as the clear colour."""
        params = copy.deepcopy(camera.renderer_class)
        bg = camera.background
        params.default_clear_color = np.array([bg.r(), bg.g(), bg.b()])
        return params

    # ------------------------------------------------------------------ changes, YAML
    def with_scene(self, **changes) -> "StationConfig":
        """A copy with some scene fields changed (the hardware shared)."""
        return dataclasses.replace(self, scene=dataclasses.replace(self.scene, **changes))

    def with_robot(self, **changes) -> "StationConfig":
        return dataclasses.replace(self, robot=dataclasses.replace(self.robot, **changes))

    def with_package_paths(self, paths: dict[str, str]) -> "StationConfig":
        """A copy with ``paths`` added to ``package_paths`` (``--package-path NAME=DIR``)."""
        return dataclasses.replace(self, package_paths={**self.package_paths, **paths})

    def to_yaml(self) -> str:
        return yaml_dump_typed(self)

    @classmethod
    def from_yaml_text(cls, text: str, where: str = "station config") -> "StationConfig":
        """Parse YAML text; a wrong field, type or value raises ValueError naming ``where``."""
        if not text.strip():
            raise ValueError(f"{where}: empty file, expected a YAML mapping of scenario fields "
                             f"({SECTIONS})")
        try:
            check_number_types(text)
            config = yaml_load_typed(schema=cls, data=text)
            config.check()          # the loader sets fields after construction
            check_with_drake(config)
            return config
        except AssertionError:      # Drake's loader: a section that is not a mapping
            raise ValueError(f"{where}: expected a mapping of fields in each section ({SECTIONS})") from None
        except (RuntimeError, ValueError, TypeError, SystemExit) as e:
            first = str(e).strip().splitlines()
            raise ValueError(f"{where}: {first[0] if first else type(e).__name__}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> "StationConfig":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"station config file not found: {path}")
        return cls.from_yaml_text(path.read_text(), str(path))
