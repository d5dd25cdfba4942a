"""The checks of a scenario (``StationConfig``): each refusal a ValueError naming the field.

Numbers go through the Range of station/sim/limits.py that their flag uses too; the Drake parts
(directives, drivers, cameras) are checked against each other here, before anything is built, so
a driver for a model that is not there or an unknown camera is one line, not a Drake traceback.
"""

from __future__ import annotations

import math

from pydrake.geometry import RenderEngineVtkParams
from pydrake.manipulation import IiwaDriver, SchunkWsgDriver
from pydrake.systems.sensors import CameraConfig

from station.sim.limits import FIELDS
from station.sim.scenario import model_names, weld_of


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def field_values(d: dict):
    """(name, Range, value) of each FIELDS entry present in a parsed YAML mapping ``d``; the
    ``cameras.*`` entries once per camera (``cameras.camera.width``)."""
    for name, r in FIELDS.items():
        part, attr = name.split(".", 1)
        section = d.get(part)
        if not isinstance(section, dict):
            continue
        if attr.startswith("*."):
            attr = attr[2:]
            for key, cam in section.items():
                if isinstance(cam, dict) and attr in cam:
                    yield f"{part}.{key}.{attr}", r, cam[attr]
        elif attr in section:
            yield name, r, section[attr]


def check_number_types(text: str) -> None:
    """The number fields of FIELDS in a scenario's YAML, read before Drake's loader: a float where
    an integer goes (``count: 2.5``) or text where a number goes is a ValueError naming the field
    (Drake's loader says ``invalid literal for int()`` without one). Drake's tags (``!Rpy``,
    ``!IiwaDriver``, ...) are read as plain mappings here."""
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
    for name, r, v in field_values(d):
        shown = v
        if isinstance(v, str):
            try:
                v = float(v) if r.kind is float else int(v)
            except ValueError:
                pass
        if r.kind is int and (isinstance(v, bool) or not isinstance(v, int)):
            raise ValueError(f"{name}: expected an integer, got {shown!r}")
        if r.kind is float and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise ValueError(f"{name}: expected a number, got {shown!r}")
        r.check(float(v) if r.kind is float else v, name)


def _config_values(config):
    for name, r in FIELDS.items():
        part, attr = name.split(".", 1)
        section = getattr(config, part)
        if attr.startswith("*."):
            for key, cam in section.items():
                yield f"{part}.{key}.{attr[2:]}", r, getattr(cam, attr[2:])
        else:
            yield name, r, getattr(section, attr)


def check_camera(name: str, cam: CameraConfig) -> None:
    where = f"cameras.{name}"
    if not 0 < cam.z_near < cam.z_far:
        raise ValueError(f"{where}: expected 0 < z_near < z_far, got {cam.z_near}, {cam.z_far}")
    if not 0 < cam.clipping_near < cam.clipping_far:
        raise ValueError(f"{where}: expected 0 < clipping_near < clipping_far, got "
                         f"{cam.clipping_near}, {cam.clipping_far}")
    focal = cam.focal
    if isinstance(focal, CameraConfig.FocalLength):
        for axis in ("x", "y"):
            v = getattr(focal, axis)
            if v is not None and not (_finite(v) and v > 0):
                raise ValueError(f"{where}.focal.{axis}: {v} is out of range: expected a number greater than 0")
        if focal.x is None and focal.y is None:
            raise ValueError(f"{where}.focal: expected x and/or y")
    else:
        for axis in ("x", "y"):
            v = getattr(focal, axis)
            if v is not None and not (_finite(v) and 0 < v < 180):
                raise ValueError(f"{where}.focal.{axis}: {v} is out of range: expected degrees "
                                 "greater than 0 and less than 180")
    for axis in ("center_x", "center_y"):
        v = getattr(cam, axis)
        if v is not None and not _finite(v):
            raise ValueError(f"{where}.{axis}: {v} is not a finite number")
    if cam.output_delay >= 1.0 / cam.fps:
        raise ValueError(f"{where}.output_delay: {cam.output_delay} is out of range: expected less "
                         f"than 1 / fps = {1.0 / cam.fps:g} s")
    if not cam.name or not cam.renderer_name:
        raise ValueError(f"{where}: expected a name and a renderer_name (non-empty)")
    if not isinstance(cam.renderer_class, RenderEngineVtkParams):
        raise ValueError(f"{where}.renderer_class: expected !RenderEngineVtkParams (the station "
                         "renders with VTK, headless)")


def check_drivers(config) -> None:
    """Each driver drives a model of the directives; one iiwa and one WSG; the hand is welded."""
    names = model_names(config.directives)
    kinds = {IiwaDriver: [], SchunkWsgDriver: []}
    for name, driver in config.model_drivers.items():
        if name not in names:
            raise ValueError(f"model_drivers.{name}: no model named {name!r} in directives "
                             f"(models: {', '.join(names) or 'none'})")
        kinds[type(driver)].append(name)
    for kind, found in kinds.items():
        if len(found) != 1:
            raise ValueError(f"model_drivers: expected one !{kind.__name__}, got {len(found)}")
    (arm,), (hand,) = kinds[IiwaDriver], kinds[SchunkWsgDriver]
    if config.model_drivers[arm].control_mode != "position_only":
        raise ValueError(f"model_drivers.{arm}.control_mode: expected position_only (the station "
                         "commands joint positions)")
    if config.model_drivers[arm].hand_model_name != hand:
        raise ValueError(f"model_drivers.{arm}.hand_model_name: expected {hand!r}, the model of "
                         "the !SchunkWsgDriver")
    weld = weld_of(config.directives, hand)
    if weld is None or not weld.parent.startswith(arm + "::"):
        raise ValueError(f"directives: expected an add_weld of {hand}::<frame> to {arm}::<frame>")
    for name, driver in config.model_drivers.items():
        if driver.lcm_bus not in config.lcm_buses:
            raise ValueError(f"model_drivers.{name}.lcm_bus: {driver.lcm_bus!r} is not one of "
                             f"lcm_buses ({', '.join(config.lcm_buses)})")


def check_config(config) -> None:
    """Refuse values the station cannot run with (ValueError naming the field)."""
    for name, r, v in _config_values(config):
        r.check(v, name)
    s, robot = config.scene, config.robot
    q = list(robot.iiwa_home_q)
    if len(q) != 7 or not all(_finite(v) for v in q):
        raise ValueError("robot.iiwa_home_q: expected 7 finite joint angles")
    if not config.cameras:
        raise ValueError("cameras: expected at least one camera")
    for name, cam in config.cameras.items():
        check_camera(name, cam)
        if cam.lcm_bus not in config.lcm_buses:
            raise ValueError(f"cameras.{name}.lcm_bus: {cam.lcm_bus!r} is not one of lcm_buses "
                             f"({', '.join(config.lcm_buses)})")
    if config.detector_camera not in config.cameras:
        raise ValueError(f"detector_camera: {config.detector_camera!r} is not one of cameras "
                         f"({', '.join(config.cameras)})")
    if not isinstance(config.detector_weights, str) or not config.detector_weights.strip():
        raise ValueError("detector_weights: expected a shipped name (e.g. default) or a checkpoint path")
    if config.plant_config.time_step <= 0:
        raise ValueError("plant_config.time_step: expected > 0 (the station is a discrete plant)")
    if not isinstance(s.objects, list) or not s.objects or not all(isinstance(o, str) and o
                                                                    for o in s.objects):
        raise ValueError(f"scene.objects: expected a non-empty list of household, random, "
                         f"categories or mesh file paths, got {s.objects!r}")
    if len(s.workspace_center) != 2 or not all(_finite(v) for v in s.workspace_center):
        raise ValueError("scene.workspace_center: expected 2 finite numbers (x, y in metres)")
    if len(s.table_rgba) != 4 or not all(_finite(v) and 0 <= v <= 1 for v in s.table_rgba):
        raise ValueError("scene.table_rgba: expected 4 numbers from 0 to 1")
    config.hardware.check()
    check_drivers(config)


def check_with_drake(config) -> None:
    """What only Drake can say: the plant config as AddMultibodyPlant reads it (contact model
    names, tolerances), in a throwaway builder. A failed Drake check is a ValueError naming
    ``plant_config`` (Drake raises RuntimeError, or SystemExit for a failed condition)."""
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.framework import DiagramBuilder

    try:
        AddMultibodyPlant(config.plant_config, DiagramBuilder())
    except (RuntimeError, ValueError, SystemExit) as e:
        text = str(e).strip().splitlines()
        raise ValueError(f"plant_config: {text[0] if text else type(e).__name__}") from None
