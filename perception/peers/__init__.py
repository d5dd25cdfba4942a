"""GG-CNN and GR-ConvNet, re-implemented from their papers as peers of our detector (docs/peers.md).

config.py    MapConfig + presets ("ggcnn", "grconvnet"), build_network
ggcnn.py     GG-CNN (Morrison, Corke, Leitner, RSS 2018)
grconvnet.py GR-ConvNet (Kumra, Joshi, Sahin, IROS 2020)
base.py      the four output maps and their loss (shared)
maps.py      grasp labels -> Q / cos / sin / width maps, and the maps -> ranked grasps
inputs.py    the input encoding (depth fill + normalisation, RGB) and the training set
detector.py  MapDetector: our detector's interface (detect, detect_batch, profile, save), checkpoints
train.py     training on our data pipeline (perception/train.py's loop, schedule, checkpoints, eval)
bench.py     timing them beside our detector, stage by stage
"""

from __future__ import annotations

from perception.peers.config import ARCHS, MapConfig, get_peer_config
from perception.peers.detector import (
    MAP_CHECKPOINT_FORMAT,
    MapDetector,
    is_map_checkpoint,
    load_map_detector,
)

__all__ = ["ARCHS", "MapConfig", "get_peer_config", "MAP_CHECKPOINT_FORMAT", "MapDetector",
           "is_map_checkpoint", "load_map_detector"]
