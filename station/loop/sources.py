"""The station's grasp sources, by name: the one table (:data:`SOURCES`) and ``make_source``.

    from station.loop.sources import make_source, source_names
    src = make_source("oracle", seed=0)            # a GraspSource (planning/grasp_source.py)

The composition root builds every source by name from the explicit table below (nothing
registers itself on import): planning's own ``geometric`` and ``static``, the learned
``detector`` (station/loop/detector_source.py), the ground-truth ``oracle``
(station/labels/oracle.py), and the peer detectors ``ggcnn`` and ``grconvnet`` (pixel-wise grasp
maps, perception's ``peers`` package), wrapped like the detector. A source's weights are the
option ``weights`` (a path or a shipped name), by default its shipped weights of the same name
(perception/weights.py). A new source is one entry of :data:`SOURCES`.
"""

from __future__ import annotations

from pathlib import Path

from perception.weights import resolve_weights
from planning.grasp_source import Factory, GraspSource, StaticGraspSource

PEER_SOURCES = ("ggcnn", "grconvnet")     # each loads the shipped weights of its name by default


def peer_weights(name: str, weights: str | Path | None = None) -> Path:
    """The weights file a peer source loads: ``weights`` (a path, or a shipped name), by default
    the shipped weights named like the source (models/detector/NAME.pt)."""
    return resolve_weights(name if weights is None else weights)


# The factories import what they build when called: the table itself loads no network, simulator
# or point-cloud code (a command's --help and argument checks stay fast).
def _geometric(**options) -> GraspSource:
    from planning.geometric import GeometricGraspSource

    return GeometricGraspSource(**options)


def _detector(**options) -> GraspSource:
    from station.loop.detector_source import DetectorGraspSource

    return DetectorGraspSource(**options)


def _peer(name: str) -> Factory:
    def factory(**options) -> GraspSource:
        from perception.peers import load_map_detector
        from station.loop.detector_source import DetectorGraspSource

        src = DetectorGraspSource(detector=load_map_detector(options.get("weights") or name),
                                  top_k=options.get("top_k"),
                                  score_threshold=options.get("score_threshold"))
        src.name = name                      # reports and trial records say which peer ran
        return src

    factory.__name__ = f"_{name}"
    return factory


def _oracle(**options) -> GraspSource:
    from station.labels.oracle import OracleGraspSource

    return OracleGraspSource(**options)


SOURCES: dict[str, Factory] = {
    "detector": _detector,
    "geometric": _geometric,
    "ggcnn": _peer("ggcnn"),
    "grconvnet": _peer("grconvnet"),
    "oracle": _oracle,
    "static": StaticGraspSource,
}


def source_names() -> list[str]:
    return sorted(SOURCES)


def make_source(name: str, **options) -> GraspSource:
    """The grasp source ``name`` (an entry of :data:`SOURCES`), built with ``options``."""
    if name not in SOURCES:
        raise ValueError(f"unknown grasp source {name!r}; choose from {source_names()}")
    return SOURCES[name](**options)
