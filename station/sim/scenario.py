"""The Drake half of the scenario: its defaults (today's station written out), the package map, and
the directives read back (which model is the arm, which the hand, where the hand is welded).

Our models are the package ``grasp_station`` (``models/package.xml``): a scenario names them
``package://grasp_station/iiwa14.sdf``. ``package_paths`` adds or replaces packages; a package that
Drake registers as remote (``drake_models``) is removed before its local folder is added, so an
offline machine never tries to download it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.common.schema import Rotation, Transform
from pydrake.geometry import RenderEngineVtkParams, Rgba
from pydrake.lcm import DrakeLcmParams
from pydrake.manipulation import IiwaDriver, SchunkWsgDriver
from pydrake.math import RollPitchYaw
from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from perception import MODELS_DIR

PACKAGE = "grasp_station"
RENDERER = "vtk"
NO_LCM = "memq://null"          # Drake's opt-out bus: drivers and cameras publish nothing


def default_plant() -> MultibodyPlantConfig:
    # point contact + SAP at 2 ms: settles in ~1.2 s, 5-8x faster than hydroelastic (docs/station.md)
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


def _model(name: str, file: str) -> ModelDirective:
    return ModelDirective(add_model=AddModel(name=name, file=f"package://{PACKAGE}/{file}"))


def _weld(parent: str, child: str) -> ModelDirective:
    return ModelDirective(add_weld=AddWeld(parent=parent, child=child))


def default_directives() -> list[ModelDirective]:
    """The table (top at z_W = 0), the arm at the world origin, the gripper on its flange."""
    return [_model("table", "table.sdf"), _weld("world", "table::table_top"),
            _model("iiwa", "iiwa14.sdf"), _weld("world", "iiwa::iiwa_link_0"),
            _model("wsg", "wsg50.sdf"), _weld("iiwa::iiwa_link_ee", "wsg::body")]


def default_drivers() -> dict:
    """Drake's iiwa and WSG drivers with the gains the station was tuned with (kp 100, so Drake's
    kd = 2 sqrt(kp) = 20; the WSG's 200 N/m command gain, see planning.motion.MotionParams)."""
    return {"iiwa": IiwaDriver(hand_model_name="wsg", control_mode="position_only",
                               desired_kp_gains=np.full(7, 100.0)),
            "wsg": SchunkWsgDriver(pid_gains=np.array([200.0, 0.0, 5.0]))}


def default_lcm_buses() -> dict:
    return {"default": DrakeLcmParams(lcm_url=NO_LCM)}


def configure_parser(parser, package_paths: dict[str, str]) -> None:
    """Give ``parser`` our package and ``package_paths`` (a local folder replaces a remote package)."""
    packages = parser.package_map()
    if not packages.Contains(PACKAGE):
        packages.AddPackageXml(str(MODELS_DIR / "package.xml"))
    for name, folder in package_paths.items():
        if not Path(folder).is_dir():
            raise ValueError(f"package_paths.{name}: {folder} is not a folder")
        if packages.Contains(name):
            packages.Remove(name)
        packages.Add(name, str(Path(folder).resolve()))


@dataclass(frozen=True)
class Weld:
    """An ``add_weld`` directive read back: parent and child frames (scoped names) and X_PC."""

    parent: str
    child: str
    X_PC: np.ndarray


def model_names(directives) -> list[str]:
    return [d.add_model.name for d in directives if d.add_model is not None]


def model_file(directives, name: str) -> str:
    for d in directives:
        if d.add_model is not None and d.add_model.name == name:
            return d.add_model.file
    raise KeyError(name)


def welds(directives) -> list[Weld]:
    out = []
    for d in directives:
        w = d.add_weld
        if w is not None:
            X = np.eye(4) if w.X_PC is None else w.X_PC.GetDeterministicValue().GetAsMatrix4()
            out.append(Weld(w.parent, w.child, X))
    return out


def weld_of(directives, child_model: str) -> Weld | None:
    """The weld that holds ``child_model`` (its child frame is in that model)."""
    for w in welds(directives):
        if w.child.startswith(child_model + "::"):
            return w
    return None


def without_models(directives, names) -> list:
    """The directives less the models ``names`` and the welds that hold them or hang on them."""
    names = set(names)

    def scoped(frame: str) -> bool:
        return "::" in frame and frame.split("::")[0] in names

    out = []
    for d in directives:
        if d.add_model is not None and d.add_model.name in names:
            continue
        if d.add_weld is not None and (scoped(d.add_weld.parent) or scoped(d.add_weld.child)):
            continue
        out.append(d)
    return out
