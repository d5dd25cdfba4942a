"""Where grasps come from: one interface for the learned detector, baselines and ground truth.

A grasp source turns an ``Observation`` (what the camera saw) into a ranked list of image grasps
(``perception.grasp.Grasp``, best first). The trial driver and the closed-loop detector system only
see this interface, so sources are interchangeable.

Planning holds the interface and the sources that need nothing above it (``geometric``: antipodal
sampling on the depth point cloud, planning/geometric.py; ``static``: a fixed list, below). Sources
are built by name at the composition root, from its explicit table of names and factories
``(**options) -> GraspSource`` (the station's, beside the learned detector and the ground-truth
oracle); nothing registers itself on import. Options a harness may pass: ``gripper``, ``seed``,
``table_z`` and source-specific keywords (e.g. ``weights``); factories accept and ignore options
they do not know (``**_``).

Ground truth: a source that needs the simulator's ground truth (the oracle, label checks) says so
with ``needs_ground_truth = True``; only then does the harness fill ``observation.ground_truth``.
A real sensor never provides it, and every other source gets ``None``.
"""

from __future__ import annotations

from typing import Any, Callable

from perception.grasp import Grasp
from planning.observation import GraspSource, Observation

__all__ = ["Factory", "GraspSource", "Observation", "StaticGraspSource", "needs_ground_truth"]


class StaticGraspSource:
    """A fixed list of grasps (tests, replays of recorded detections)."""

    name = "static"

    def __init__(self, grasps: list[Grasp] | None = None, **_):
        self._grasps = list(grasps or [])

    def grasps(self, observation: Observation) -> list[Grasp]:
        return sorted(self._grasps, key=lambda g: -g.score)


Factory = Callable[..., GraspSource]     # (**options) -> GraspSource: an entry of a table of sources


def needs_ground_truth(source: Any) -> bool:
    """Does this source read ``observation.ground_truth``?"""
    return bool(getattr(source, "needs_ground_truth", False))
