"""What the peer networks see: the input encoding (inference and training) and the training set.

Geometry: the camera image goes through the same 2x3 map as our detector's input (crop +
resize, perception/preprocess.py ``base_transform``; in training the paper augmentation of
perception/datasets/common.py composed into it). RGB is warped by ``make_input`` itself; depth is
warped in metres with the same map and the same nearest-neighbour sampling (``make_input`` would
quantise it to our detector's 8-bit channel, which the peers do not use).

Encoding, as both papers' code (docs/peers.md, 'Inputs'):

* depth (metres, 0 = missing): missing pixels filled (``depth_fill``: "inpaint" = OpenCV's
  Navier-Stokes inpainting on the depth scaled to 0..1 with a 1-pixel border, as GG-CNN's code;
  "median" = the median of the valid pixels), then minus its mean, clipped to [-1, 1];
* RGB: / 255, minus its mean (over all pixels and channels);
* RGB-D: the depth channel first, then R, G, B (GR-ConvNet's order).
"""

from __future__ import annotations

import random
from types import SimpleNamespace

import cv2
import numpy as np
import torch

from perception.datasets.common import (
    DetectionTrainSet,
    grasps_in_input,
    random_transform,
)
from perception.peers.config import MapConfig
from perception.peers.maps import render_maps
from perception.preprocess import (
    InputError,
    base_transform,
    make_input,
    validate_depth,
    validate_rgb,
)


def fill_depth(d: np.ndarray, method: str = "inpaint") -> np.ndarray:
    """Depth with its missing pixels (0) filled; an image without valid depth stays 0."""
    missing = d <= 0
    if not missing.any() or missing.all():
        return d
    if method == "median":
        return np.where(missing, np.median(d[~missing]), d).astype(np.float32)
    scale = float(np.abs(d).max())
    padded = cv2.copyMakeBorder(d / scale, 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    mask = cv2.copyMakeBorder(missing.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    out = cv2.inpaint(padded.astype(np.float32), mask, 1, cv2.INPAINT_NS)[1:-1, 1:-1]
    return (out * scale).astype(np.float32)


def warp_depth(depth_m: np.ndarray, M: np.ndarray, size: int, replicate_border: bool) -> np.ndarray:
    """Depth in metres through the input map (nearest neighbour, as ``make_input`` samples depth)."""
    border = ({"borderMode": cv2.BORDER_REPLICATE} if replicate_border
              else {"borderMode": cv2.BORDER_CONSTANT, "borderValue": 0.0})
    return cv2.warpAffine(depth_m, M, (size, size), flags=cv2.INTER_NEAREST, **border)


def normalise_depth(d: np.ndarray, fill: str = "inpaint") -> np.ndarray:
    d = fill_depth(d, fill)
    return np.clip(d - d.mean(), -1.0, 1.0).astype(np.float32)


def normalise_rgb(rgb: np.ndarray) -> np.ndarray:
    x = rgb.astype(np.float32) / 255.0
    return (x - x.mean()).transpose(2, 0, 1)


def encode_input(rgb: np.ndarray, depth_m: np.ndarray | None, cfg: MapConfig, M: np.ndarray | None = None,
                 replicate_border: bool = False, nan_as_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Validated camera images -> the network input (C, S, S) float32, and the map M used."""
    rgb = validate_rgb(rgb)
    h, w = rgb.shape[:2]
    if M is None:
        M = base_transform(cfg, (w, h))
    chans = []
    if cfg.needs_depth:
        if depth_m is None:
            raise InputError(f"the {cfg.name} network ({cfg.input_mode} input) needs a depth image")
        d = validate_depth(depth_m, (h, w), nan_as_missing=nan_as_missing)
        chans.append(normalise_depth(warp_depth(d, M, cfg.input_size, replicate_border), cfg.depth_fill)[None])
    if cfg.input_mode != "depth":
        view = SimpleNamespace(input_mode="rgb", crop_xywh=cfg.crop_xywh, input_size=cfg.input_size)
        chans.append(normalise_rgb(make_input(rgb, None, view, M, replicate_border=replicate_border)))
    return np.ascontiguousarray(np.concatenate(chans, axis=0)), M


class MapTrainSet(DetectionTrainSet):
    """torch-style dataset for the peers: (float tensor (C, S, S), {"maps": (4, S, S)}) with the
    same per-sample augmentation as our detector's training set (``DetectionTrainSet``): one
    seeded random similarity per (seed, epoch, index) and the same brightness jitter."""

    def __getitem__(self, i: int):
        s = self.base[i]
        h, w = s.rgb.shape[:2]
        rgb = s.rgb
        if self.augment is not None:
            rng = random.Random(hash((self.seed, self.epoch, i)) & 0xFFFFFFFF)
            M = random_transform(self.cfg, (w, h), rng, self.augment)
            if self.augment.brightness > 0:
                f = rng.uniform(1 - self.augment.brightness, 1 + self.augment.brightness)
                rgb = np.clip(rgb.astype(np.float32) * f, 0, 255).astype(np.uint8)
        else:
            M = base_transform(self.cfg, (w, h))
        x, _ = encode_input(rgb, s.depth_m, self.cfg, M, replicate_border=True, nan_as_missing=True)
        grasps = grasps_in_input(s.grasps, M, self.cfg.input_size)
        maps = render_maps(grasps, self.cfg.input_size, self.cfg.max_width_px)
        return torch.from_numpy(x), {"maps": torch.from_numpy(maps)}
