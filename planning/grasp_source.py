"""Where grasps come from: one interface for the oracle, the learned detector and baselines.

A grasp source turns an ``Observation`` (what the camera saw) into a ranked list of image grasps
(``perception.grasp.Grasp``, best first). The trial harness (station/trials.py) and the closed-loop
detector system (issue 6) only see this interface, so sources are interchangeable:

* ``oracle``    station.oracle:OracleGraspSource - ground-truth grasps from the labeller. It is the
                only source allowed to read ``observation.extra["scene"]`` (the simulator's object
                poses); a real sensor never provides that key.
* ``detector``  the learned multi-grasp detector (registered by its module when it lands).
* ``geometric`` antipodal sampling on the depth point cloud (a baseline that needs no learning).

Sources are registered by name with a factory ``(**options) -> GraspSource``; a factory may be a
``"module:attribute"`` string so that a source's heavy imports (torch, Drake) happen only when it
is used. Options the harness may pass: ``gripper``, ``seed``, ``table_z`` and any source-specific
keyword (e.g. ``weights``); factories should accept and ignore options they do not know
(``**_``).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

from perception.camera import CameraIntrinsics
from perception.grasp import Grasp


@dataclass(frozen=True)
class Observation:
    """One RGB-D capture: images in the camera's pixel grid, the intrinsics and camera pose.

    ``depth_m`` is metres along the optical axis (0, NaN or inf = no return). ``X_WC`` is a 4x4
    camera pose (or a Drake RigidTransform). ``label`` is the renderer's per-pixel object label, if
    any (ground truth: detectors must not use it). ``extra`` carries optional context, e.g.
    ``table_z`` (the table height, known from the station), ``scene`` (oracle only), ``time_s``.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    X_WC: Any
    label: np.ndarray | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class GraspSource(Protocol):
    """Anything with a name and ``grasps(observation) -> list[Grasp]`` ranked best first."""

    name: str

    def grasps(self, observation: Observation) -> list[Grasp]:
        ...


class StaticGraspSource:
    """A fixed list of grasps (tests, replays of recorded detections)."""

    name = "static"

    def __init__(self, grasps: list[Grasp] | None = None, **_):
        self._grasps = list(grasps or [])

    def grasps(self, observation: Observation) -> list[Grasp]:
        return sorted(self._grasps, key=lambda g: -g.score)


Factory = Callable[..., GraspSource]
_REGISTRY: dict[str, Factory | str] = {
    "oracle": "station.oracle:OracleGraspSource",
    "detector": "station.detector_source:DetectorGraspSource",
    "geometric": "planning.geometric:GeometricGraspSource",
    "static": StaticGraspSource,
}


def register_source(name: str, factory: Factory | str, replace: bool = False) -> None:
    """Add a grasp source under ``name`` (a callable or a lazy ``"module:attribute"`` string)."""
    if name in _REGISTRY and not replace and _REGISTRY[name] != factory:
        raise ValueError(f"grasp source {name!r} is already registered")
    _REGISTRY[name] = factory


def source_names() -> list[str]:
    return sorted(_REGISTRY)


def _resolve(name: str) -> Factory:
    if name not in _REGISTRY:
        raise ValueError(f"unknown grasp source {name!r}; choose from {source_names()}")
    f = _REGISTRY[name]
    if isinstance(f, str):
        module, _, attr = f.partition(":")
        try:
            f = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ValueError(f"grasp source {name!r} is not available ({f}: {e})") from e
    return f


def make_source(name: str, **options) -> GraspSource:
    """Instantiate a registered grasp source."""
    return _resolve(name)(**options)


def available_sources() -> list[str]:
    """Registered sources whose module imports here (e.g. for argparse choices)."""
    out = []
    for name in source_names():
        try:
            _resolve(name)
            out.append(name)
        except ValueError:
            pass
    return out
