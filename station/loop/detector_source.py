"""The learned multi-grasp detector as a grasp source (``make_source("detector")``).

``DetectorGraspSource(detector=None, weights=None, top_k=None, score_threshold=None)`` wraps a
``perception.detector.Detector``: by default the shipped weights (models/detector/default.pt,
``Detector.from_pretrained``), or any Detector instance (an untrained ``Detector.from_config`` for
plumbing tests, a checkpoint path via ``weights``). ``grasps(observation)`` runs
``detect(rgb, depth_m)`` on the camera images only (never the label image nor ``extra``), NaN depth
= missing, and returns the ranked list (best first). It is the station's source "detector"
(station/loop/sources.py).
"""

from __future__ import annotations

from pathlib import Path

from planning.grasp_source import Observation


class DetectorGraspSource:
    name = "detector"

    def __init__(self, detector=None, weights: str | Path | None = None, top_k: int | None = None,
                 score_threshold: float | None = None, num_threads: int | None = None, **_):
        if detector is None:
            from perception.detector import Detector

            detector = Detector.from_pretrained(weights, num_threads=num_threads)
        self.detector = detector
        self.top_k = top_k
        self.score_threshold = score_threshold

    def grasps(self, observation: Observation):
        return list(self.detector.detect(observation.rgb, observation.depth_m, top_k=self.top_k,
                                         score_threshold=self.score_threshold, nan_as_missing=True))


def default_weights_available() -> bool:
    from perception.weights import resolve_weights

    return resolve_weights(None).is_file()

