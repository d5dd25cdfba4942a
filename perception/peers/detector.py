"""The peer networks behind our detector's interface: ``MapDetector.detect(rgb, depth_m) -> list[Grasp]``.

    from perception.peers import load_map_detector
    det = load_map_detector("ggcnn")          # models/detector/ggcnn.pt, or a path
    grasps = det.detect(rgb, depth_m)         # rgb (H, W, 3) uint8, depth (H, W) float metres
    batch = det.detect([rgb1, rgb2], [d1, d2])

Same inputs, output and errors as ``perception.detector.Detector``: grasps in camera pixels,
ranked best first (score = smoothed Q at the peak), ``top_k`` / ``score_threshold``,
``nan_as_missing``, a list of images -> a list of lists in one forward pass; ``profile`` times
the stages ``preprocess``, ``network``, ``decoding`` (+ ``total``).

Checkpoint file (``torch.save`` of a dict): ``format`` = "grasp-station-map-detector",
``version``, ``config`` (MapConfig.to_dict(): architecture, input mode, input size, ...),
``state_dict``, ``meta``; training checkpoints (``last.pt``) add the training state. Every file is
read with perception/checkpoints.py ``safe_load`` (weights_only): a tampered, truncated or foreign
file is refused with a one-line :class:`CheckpointError` naming it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from perception.checkpoints import CheckpointError, safe_load
from perception.detector import GraspDetector, _Clock, _set_threads
from perception.grasp import Grasp
from perception.peers.config import (
    DECODING_FIELDS,
    MAP_CONFIG_VERSION,
    MapConfig,
    build_network,
    get_peer_config,
)
from perception.peers.inputs import encode_input
from perception.peers.maps import decode_maps
from perception.preprocess import InputError
from perception.reporting import atomic_path
from perception.weights import resolve_weights, shipped_at

MAP_CHECKPOINT_FORMAT = "grasp-station-map-detector"
MAP_CHECKPOINT_VERSION = 1
STAGES = ("preprocess", "network", "decoding")


def read_format(path: str | Path) -> str | None:
    """The ``format`` tag of a checkpoint file (read safely), or None for a file without one."""
    ck = safe_load(Path(path))
    return ck.get("format") if isinstance(ck, dict) else None


def is_map_checkpoint(path: str | Path) -> bool:
    """Whether ``path`` is a peer checkpoint (raises CheckpointError for an unreadable or unsafe file)."""
    return Path(path).is_file() and read_format(path) == MAP_CHECKPOINT_FORMAT


def load_map_checkpoint(path: str | Path) -> dict:
    """Read and check a peer checkpoint (or a training one: the same keys + the training state)."""
    p = Path(path)
    if not p.is_file():
        shipped = shipped_at(p)
        hint = (f" (train it: grasp-station train --model {shipped.model} ...; then copy its model.pt here)"
                if shipped is not None and shipped.is_peer else "")
        raise FileNotFoundError(f"weights file not found: {p}{hint}")
    ck = safe_load(p)
    fmt = ck.get("format") if isinstance(ck, dict) else type(ck).__name__
    if fmt != MAP_CHECKPOINT_FORMAT:
        raise CheckpointError(f"{p} is not a GG-CNN / GR-ConvNet checkpoint (format {fmt!r}, expected "
                              f"{MAP_CHECKPOINT_FORMAT!r})")
    if ck.get("version") != MAP_CHECKPOINT_VERSION:
        raise CheckpointError(f"{p}: checkpoint version {ck.get('version')}, this code reads "
                              f"version {MAP_CHECKPOINT_VERSION}")
    cfg, sd = ck.get("config"), ck.get("state_dict")
    if not isinstance(cfg, dict) or cfg.get("version") != MAP_CONFIG_VERSION:
        raise CheckpointError(f"{p}: field 'config' is missing or not of version {MAP_CONFIG_VERSION}")
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise CheckpointError(f"{p}: field 'state_dict' is missing or not a dict of tensors")
    return ck


def save_map_checkpoint(path: str | Path, cfg: MapConfig, state_dict: dict, meta: dict | None = None,
                        extra: dict | None = None) -> None:
    """Atomic torch.save of a peer checkpoint (tmp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": MAP_CHECKPOINT_FORMAT, "version": MAP_CHECKPOINT_VERSION, "config": cfg.to_dict(),
               "state_dict": state_dict, "meta": meta or {}}
    payload.update(extra or {})
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


class MapDetector(GraspDetector):
    """GG-CNN or GR-ConvNet with our detector's interface (module docstring)."""

    def __init__(self, model: torch.nn.Module, cfg: MapConfig, device: str = "cpu",
                 num_threads: int | None = None, meta: dict | None = None):
        _set_threads(num_threads)
        self.cfg = cfg
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.meta = meta or {}
        self.backend = "torch"

    # ---- construction ----------------------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg: MapConfig | str = "ggcnn", seed: int = 0, **kw) -> "MapDetector":
        """A randomly initialised network (a preset name or a MapConfig)."""
        cfg = get_peer_config(cfg) if isinstance(cfg, str) else cfg
        torch.manual_seed(seed)
        return cls(build_network(cfg), cfg, **kw)

    @classmethod
    def from_pretrained(cls, path: str | Path, num_threads: int | None = None, device: str = "cpu",
                        overrides: dict | None = None) -> "MapDetector":
        """Load a checkpoint (a path, or a shipped name: "ggcnn" / "grconvnet" /
        "grconvnet_cornell_rgb" = models/detector/<name>.pt, perception/weights.py).
        ``overrides``: decoding fields only (:data:`DECODING_FIELDS`)."""
        path = resolve_weights(path)
        ck = load_map_checkpoint(path)
        try:
            cfg = MapConfig.from_dict(ck["config"])
            bad = set(overrides or {}) - set(DECODING_FIELDS)
            if bad:
                raise ValueError(f"cannot override {sorted(bad)} of a trained network")
            cfg = cfg.replace(**(overrides or {}))
        except (TypeError, ValueError) as e:
            raise CheckpointError(f"{path}: bad config: {e}") from e
        model = build_network(cfg)
        sd = {k: v.float() if v.is_floating_point() else v for k, v in ck["state_dict"].items()}
        try:
            model.load_state_dict(sd, strict=True)
        except RuntimeError as e:
            raise CheckpointError(f"{path}: weights do not fit the {cfg.name} network described in the "
                                  f"checkpoint: {str(e)[:400]}") from e
        return cls(model, cfg, device, num_threads, ck.get("meta"))

    def save(self, path: str | Path, half: bool = True, meta: dict | None = None) -> None:
        sd = {k: (v.half() if half and v.is_floating_point() else v).cpu()
              for k, v in self.model.state_dict().items()}
        save_map_checkpoint(path, self.cfg, sd, {**self.meta, **(meta or {})})

    # ---- inference -------------------------------------------------------------------------------
    def preprocess(self, rgb, depth_m, nan_as_missing: bool = False) -> tuple[torch.Tensor, np.ndarray]:
        if not isinstance(rgb, np.ndarray) or rgb.ndim < 2:
            raise InputError(f"rgb must be an (H, W, 3) uint8 array, got {type(rgb).__name__}")
        x, M = encode_input(rgb, depth_m if self.cfg.needs_depth else None, self.cfg,
                            nan_as_missing=nan_as_missing)
        return torch.from_numpy(x), M

    def network(self, x: torch.Tensor) -> np.ndarray:
        """(B, C, S, S) input -> (B, 4, S, S) maps (numpy)."""
        return self.model(x.to(self.device)).float().cpu().numpy()

    def postprocess(self, maps: np.ndarray, M: np.ndarray, top_k: int | None = None,
                    score_threshold: float | None = None) -> list[Grasp]:
        c = self.cfg
        n = c.max_peaks if top_k is None else max(0, min(int(top_k), c.max_peaks))
        if n == 0:
            return []
        grasps = decode_maps(maps, M, c.max_width_px, q_sigma=c.q_sigma, angle_sigma=c.angle_sigma,
                             width_sigma=c.width_sigma, min_distance=c.peak_min_distance,
                             threshold=c.peak_threshold, num_peaks=n)
        # ranked by score: the filter keeps the best n of those at or above the threshold (as Detector)
        return [g for g in grasps if score_threshold is None or g.score >= score_threshold]

    @torch.inference_mode()
    def profile(self, rgb, depth_m=None, nan_as_missing: bool = False) -> tuple[list[Grasp], dict]:
        """``detect`` of one image, and its milliseconds per stage (:data:`STAGES`) + ``total``."""
        clock = _Clock(time.perf_counter)
        x, M = self.preprocess(rgb, depth_m, nan_as_missing)
        clock.tick("preprocess")
        maps = self.network(x[None])[0]
        clock.tick("network")
        grasps = self.postprocess(maps, M)
        clock.tick("decoding")
        return grasps, clock.ms()


def load_map_detector(path_or_name: str | Path, num_threads: int | None = None) -> MapDetector:
    """A trained GG-CNN / GR-ConvNet: a checkpoint path or a shipped name ("ggcnn", "grconvnet")."""
    return MapDetector.from_pretrained(path_or_name, num_threads=num_threads)
