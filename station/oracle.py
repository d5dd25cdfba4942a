"""The ground-truth ("oracle") grasp source: the labeller's antipodal grasps for the scene.

It is the one grasp source that reads the simulator's ground truth, from
``observation.extra["scene"]`` = [(ObjectSpec, X_WO 4x4), ...] (the trial harness provides it), and
``observation.extra["table_z"]`` (default 0). If the harness already labelled the scene (it does, to
judge "detected" for every source) it passes the ``SceneLabels`` as ``observation.extra["labels"]``
and the oracle reuses them. Grasps are ranked by the labeller's quality (the image rectangles carry
score 1.0 from the labeller; the oracle re-scores them with the 3-D grasp's quality).
"""

from __future__ import annotations

import numpy as np

from perception.grasp import Grasp
from planning.grasp_source import Observation
from planning.gripper import WSG50, GripperGeometry


def label_scene(scene, intrinsics, X_WC, gripper: GripperGeometry = WSG50, seed: int = 0,
                table_z: float = 0.0, params=None):
    """SceneLabels for [(spec, X_WO), ...] (a seeded labeller run)."""
    from station.labeller import label_objects

    return label_objects(list(scene), intrinsics, np.asarray(X_WC, dtype=float), gripper,
                         np.random.default_rng(int(seed)), table_z, params)


def ranked_positives(labels) -> list[Grasp]:
    """The labels' image positives, scored by their 3-D grasp's quality, best first."""
    out = []
    for ol in labels.objects:
        for g, g3 in zip(ol.positives, ol.grasps):
            out.append(g.with_score(float(g3.quality)))
    return sorted(out, key=lambda g: -g.score)


class OracleGraspSource:
    """``grasps(observation)``: the ground-truth positives of the scene, best quality first."""

    name = "oracle"

    def __init__(self, gripper: GripperGeometry = WSG50, seed: int = 0, labeller_params=None, **_):
        self.gripper = gripper
        self.seed = int(seed)
        self.labeller_params = labeller_params
        self.last_labels = None

    def grasps(self, observation: Observation) -> list[Grasp]:
        extra = observation.extra or {}
        labels = extra.get("labels")
        if labels is None:
            scene = extra.get("scene")
            if scene is None:
                raise ValueError("the oracle grasp source needs observation.extra['scene'] "
                                 "(the simulator's objects and poses)")
            labels = label_scene(scene, observation.intrinsics, observation.X_WC, self.gripper,
                                 int(extra.get("seed", self.seed)), float(extra.get("table_z", 0.0)),
                                 self.labeller_params)
        self.last_labels = labels
        return ranked_positives(labels)
