"""The station's own grasp sources, registered with planning's registry when this module loads.

Planning registers what it can build itself (``geometric``, ``static``); the learned detector and
the ground-truth oracle live up here, so the station adds them (a lower layer never names them).
The peer detectors ``ggcnn`` and ``grconvnet`` (pixel-wise grasp maps, perception's ``peers``
package) are wrapped like the detector; their weights are models/detector/ggcnn.pt and
models/detector/grconvnet.pt unless the option ``weights`` names another file.
"""

from __future__ import annotations

from pathlib import Path

from planning.grasp_source import GraspSource, register_source

PEER_SOURCES = ("ggcnn", "grconvnet")


def peer_weights(name: str, weights: str | Path | None = None) -> Path:
    """The weights file a peer source loads: ``weights`` (a path, or a shipped name), by default
    the shipped models/detector/NAME.pt."""
    from perception.detector import DEFAULT_WEIGHTS

    shipped = DEFAULT_WEIGHTS.parent / f"{weights or name}.pt"
    if weights is None:
        return shipped
    p = Path(weights)
    if not p.exists() and p.name == str(weights) and shipped.is_file():
        return shipped
    return p


def _detector(**options) -> GraspSource:
    from station.loop.detector_source import DetectorGraspSource

    return DetectorGraspSource(**options)


def _peer(name: str):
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


register_source("detector", _detector, replace=True)
register_source("oracle", _oracle, replace=True)
for _name in PEER_SOURCES:
    register_source(_name, _peer(_name), replace=True)
