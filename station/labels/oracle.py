"""The ground-truth ("oracle") grasp source: the labeller's antipodal grasps for the scene.

It is the one grasp source that reads the simulator's ground truth, and it says so
(``needs_ground_truth = True``): the harness then passes a ``GroundTruth`` as
``observation.ground_truth`` (the objects on the table and their poses; the labels too when the
harness has already labelled the scene to judge "detected", so they are computed once). Grasps
are ranked by the labeller's 3-D grasp quality; an object's grasps under ``MIN_QUALITY`` are
dropped when it has better ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.camera import CameraIntrinsics
from perception.grasp import Grasp
from planning.grasp_source import Observation
from planning.gripper import WSG50, GripperGeometry
from station.labels.label_types import LabellerParams, SceneLabels
from station.labels.labelling import label_objects
from station.sim.values import Immutable


@dataclass(frozen=True, eq=False)
class GroundTruth(Immutable):
    """What the simulator knows of a scene: ``scene`` = ((ObjectSpec, X_WO 4x4), ...), and
    optionally its ``labels`` (computed with ``seed``; the oracle labels the scene itself when
    they are absent, with ``seed`` or its own) and the ``gripper`` the station loaded (the
    oracle's own when absent)."""

    scene: tuple = ()
    labels: SceneLabels | None = None
    seed: int | None = None
    gripper: GripperGeometry | None = None


def label_scene(scene, intrinsics: CameraIntrinsics, X_WC, gripper: GripperGeometry = WSG50,
                seed: int = 0, table_z: float = 0.0,
                params: LabellerParams | None = None) -> SceneLabels:
    """SceneLabels for [(spec, X_WO), ...] (a seeded labeller run)."""
    return label_objects(list(scene), intrinsics, np.asarray(X_WC, dtype=float), gripper,
                         np.random.default_rng(int(seed)), table_z, params)


# Quality is alignment times exp(-arm / 4 cm), arm = the centre of mass's distance from the jaw
# line; under 0.3 the arm is about 5 cm or more. On the scanned YCB tables such grasps, chosen
# by the centre policy, failed 8 of 11 picks (a heavy drill turning out of the fingers), those
# above 0.3 failed 10 of 73 (docs/results.md, "Clearing tables of scanned YCB objects").
MIN_QUALITY = 0.3


def ranked_positives(labels: SceneLabels, min_quality: float = MIN_QUALITY) -> list[Grasp]:
    """The labels' image positives, scored by their 3-D grasp's quality, best first; of an
    object with a grasp of at least ``min_quality``, only those."""
    out = []
    for ol in labels.objects:
        scored = [g.with_score(float(g3.quality)) for g, g3 in zip(ol.positives, ol.grasps)]
        good = [g for g in scored if g.score >= min_quality]
        out.extend(good or scored)
    return sorted(out, key=lambda g: -g.score)


class OracleGraspSource:
    """``grasps(observation)``: the ground-truth positives of the scene, best quality first."""

    name = "oracle"
    needs_ground_truth = True

    def __init__(self, gripper: GripperGeometry = WSG50, seed: int = 0,
                 labeller_params: LabellerParams | None = None, **_):
        self.gripper = gripper
        self.seed = int(seed)
        self.labeller_params = labeller_params

    def labels(self, observation: Observation) -> SceneLabels:
        gt = observation.ground_truth
        if not isinstance(gt, GroundTruth):
            raise ValueError("the oracle grasp source needs observation.ground_truth "
                             "(a GroundTruth: the simulator's objects and poses)")
        if gt.labels is not None:
            return gt.labels
        seed = self.seed if gt.seed is None else gt.seed
        gripper = self.gripper if gt.gripper is None else gt.gripper
        return label_scene(gt.scene, observation.intrinsics, observation.X_WC, gripper, seed,
                           observation.table_z, self.labeller_params or LabellerParams.for_positives())

    def grasps(self, observation: Observation) -> list[Grasp]:
        return ranked_positives(self.labels(observation))
