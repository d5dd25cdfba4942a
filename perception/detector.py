"""The detector API: load weights once, ``detect(rgb, depth_m) -> list[Grasp]`` ranked by score.

    from perception.detector import Detector
    det = Detector.from_pretrained()              # models/detector/default.pt (backend "auto")
    grasps = det.detect(rgb, depth_m)             # rgb (H, W, 3) uint8, depth (H, W) float metres
    batch = det.detect([rgb1, rgb2], [d1, d2])    # -> list of lists, one forward pass

Backends (``backend=``): "torch", or "onnx" (the backbone and box head in ONNX Runtime, the rest in
the same torch code: perception/onnx_backend.py; same grasps within 1e-3 px / 1e-4 in score,
faster on the CPU). ``from_pretrained`` defaults to "auto": onnx when an export of these weights
already lies beside them (``grasp-station export-onnx``) and onnxruntime is installed, else torch.

Grasps are in camera pixels (the detector crops and resizes internally, see perception/config.py)
with ``angle_deg = class_to_angle(k)`` of the winning angle class, ``opening_px`` / ``jaw_px`` the
width / height of the regressed reset box, ``score`` the class probability.

Checkpoint file (``torch.save`` of a dict): ``format`` = "grasp-station-detector", ``version``,
``config`` (DetectorConfig.to_dict()), ``state_dict`` (fp16 or fp32), ``meta`` (free-form). The
training checkpoints (runs/*/last.pt) use the same keys plus the training state, so they load too.
Every file is read with ``torch.load(weights_only=True)``: only tensors and plain containers (dict,
list, str, numbers) are accepted, so a tampered file cannot run code; it is refused with a
:class:`CheckpointError` naming the file, as is a truncated or corrupt one.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from perception.checkpoints import CheckpointError, safe_load
from perception.config import CONFIG_VERSION, DetectorConfig, get_config
from perception.grasp import Grasp, class_to_angle
from perception.model import build_model
from perception.preprocess import (
    InputError,
    base_transform,
    invert_affine,
    make_input,
    to_tensor,
    transform_grasp,
)
from perception.reporting import atomic_path
from perception.weights import DEFAULT_WEIGHTS, resolve_weights  # the shipped names: perception/weights.py

CHECKPOINT_FORMAT = "grasp-station-detector"
CHECKPOINT_VERSION = 1


def _set_threads(n: int | None) -> None:
    # 1 thread by default: on a shared 2-core machine two OpenMP threads wait on each other whenever
    # another process holds a core (measured 2-5x slower than one thread under load)
    if n is None:
        n = int(os.environ.get("GRASP_STATION_THREADS", "1"))
    if n > 0 and torch.get_num_threads() != n:
        torch.set_num_threads(n)


def load_checkpoint(path: str | Path) -> dict:
    """Read and check a detector checkpoint (or a training checkpoint, same keys + state).

    Loaded with ``weights_only=True``; raises FileNotFoundError if missing, CheckpointError if the
    file is not a readable, safe checkpoint of this format and version."""
    p = Path(path)
    if not p.is_file():
        hint = (" (the shipped default weights are missing: train them with "
                "'grasp-station train' or pass a path)") if p == DEFAULT_WEIGHTS else ""
        raise FileNotFoundError(f"weights file not found: {p}{hint}")
    ck = safe_load(p)
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{p} is not a grasp-station detector checkpoint (format "
                              f"{ck.get('format') if isinstance(ck, dict) else type(ck).__name__!r}, "
                              f"expected {CHECKPOINT_FORMAT!r})")
    if ck.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{p}: checkpoint version {ck.get('version')}, this code reads version "
                              f"{CHECKPOINT_VERSION}")
    cfg = ck.get("config", {})
    if not isinstance(cfg, dict):
        raise CheckpointError(f"{p}: field 'config' is a {type(cfg).__name__}, expected a dict")
    sd = ck.get("state_dict")
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise CheckpointError(f"{p}: field 'state_dict' is missing or not a dict of tensors")
    if cfg.get("version") != CONFIG_VERSION:
        raise CheckpointError(f"{p}: config version {cfg.get('version')}, this code builds "
                              f"version {CONFIG_VERSION}")
    return ck


BACKENDS = ("torch", "onnx")
STAGES = ("preprocess", "backbone", "proposals", "heads", "decoding")


def _threads(n: int | None) -> int:
    return n if n is not None and n > 0 else int(os.environ.get("GRASP_STATION_THREADS", "1"))


def default_onnx_path(weights: str | Path) -> Path:
    """Where ``backend="onnx"`` caches the export of a checkpoint: beside it, ``.pt`` -> ``.onnx``
    (and ``.head.onnx``)."""
    return Path(weights).with_suffix(".onnx")


class GraspDetector:
    """``detect`` / ``detect_batch`` for every detector here (ours and the peers' MapDetector):
    ``preprocess`` each image -> (input tensor, affine), one batched ``network`` call,
    ``postprocess`` each image's output to ranked Grasps in the original pixels."""

    @torch.inference_mode()
    def detect(self, rgb, depth_m=None, top_k: int | None = None, score_threshold: float | None = None,
               nan_as_missing: bool = False):
        """One image -> ranked list of Grasp; a list of images -> a list of such lists."""
        if isinstance(rgb, (list, tuple)):
            depths = depth_m if depth_m is not None else [None] * len(rgb)
            if len(depths) != len(rgb):
                raise InputError(f"{len(rgb)} rgb images but {len(depths)} depth images")
            return self.detect_batch(rgb, depths, top_k, score_threshold, nan_as_missing)
        x, M = self.preprocess(rgb, depth_m, nan_as_missing)
        det = self.network(x[None].to(self.device))[0]
        return self.postprocess(det, M, top_k, score_threshold)

    @torch.inference_mode()
    def detect_batch(self, rgbs: Sequence[np.ndarray], depths: Sequence[np.ndarray | None],
                     top_k=None, score_threshold=None, nan_as_missing=False) -> list[list[Grasp]]:
        if not len(rgbs):
            return []
        pre = [self.preprocess(r, d, nan_as_missing) for r, d in zip(rgbs, depths)]
        x = torch.stack([p[0] for p in pre]).to(self.device)
        dets = self.network(x)
        return [self.postprocess(d, p[1], top_k, score_threshold) for d, p in zip(dets, pre)]


class Detector(GraspDetector):
    """``backend``: "torch" (the default here; ``from_pretrained`` defaults to "auto") runs the
    whole network in torch; "onnx" runs its two fixed-shape stages (backbone + RPN/ROI
    convolutions; box head) in ONNX Runtime and the rest (proposals, RoIAlign, decoding) in the
    same torch code (perception/onnx_backend.py). ``onnx_path``: the export to load, or to write
    when missing (None: export in memory)."""

    def __init__(self, model: torch.nn.Module, cfg: DetectorConfig, device: str = "cpu",
                 num_threads: int | None = None, meta: dict | None = None, backend: str = "torch",
                 onnx_path: str | Path | None = None, _onnx_refresh: bool = False):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        _set_threads(num_threads)
        self.cfg = cfg
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.meta = meta or {}
        self.backend = backend
        self.onnx = None
        self.onnx_source = None
        if backend == "onnx":
            if self.device.type != "cpu":
                raise ValueError("the onnx backend runs on the CPU only (device='cpu')")
            from perception.onnx_backend import stages_for
            self.onnx, self.onnx_source = stages_for(self.model, cfg, onnx_path, _threads(num_threads),
                                                     refresh=_onnx_refresh)

    # ---- construction ----------------------------------------------------------------------------
    @classmethod
    def from_config(cls, cfg: DetectorConfig | str = "default", seed: int = 0, **kw) -> "Detector":
        cfg = get_config(cfg) if isinstance(cfg, str) else cfg
        torch.manual_seed(seed)
        return cls(build_model(cfg), cfg, **kw)

    @classmethod
    def from_pretrained(cls, path: str | Path | None = None, preset: str | None = None,
                        device: str = "cpu", num_threads: int | None = None,
                        overrides: dict | None = None, backend: str = "auto",
                        onnx_path: str | Path | None = None) -> "Detector":
        """Load a checkpoint (a path, or a shipped name: ``"default"`` = models/detector/default.pt,
        ``"cornell_rgb"``; None = the default). ``preset``, if given, must match
        the checkpoint's preset. ``overrides``: decoding-time config fields only (null_rule,
        box_score_thresh, box_nms_thresh, detections_per_img, rpn_post_nms_top_n_test, ...).

        ``backend="onnx"``: with ``onnx_path`` None, the export cached beside the weights
        (:func:`default_onnx_path`) is loaded, or written first when missing or from other weights
        (in memory if the directory is read-only); a given ``onnx_path`` is loaded (refused if
        exported from other weights), or written when missing. ``"torch"``: torch only.
        ``"auto"`` (the default): "onnx" when onnxruntime is installed and an export of exactly
        these weights is already there (``onnx_path`` or the cache: nothing is exported or
        written), else "torch". The two give the same grasps within 1e-3 px / 1e-4 in score and
        onnx is faster on the CPU (``grasp-station bench detector``); ``det.backend`` says which."""
        path = resolve_weights(path)     # a file, or a shipped name ("default", "cornell_rgb")
        ck = load_checkpoint(path)
        try:
            cfg = DetectorConfig.from_dict(ck["config"])
        except (TypeError, ValueError) as e:
            raise CheckpointError(f"{path}: bad config in checkpoint: {e}") from e
        if preset is not None and cfg.name != preset:
            raise CheckpointError(f"{path} holds a {cfg.name!r} detector, not the requested {preset!r} preset")
        cfg = cfg.replace(backbone_checkpoint=None)  # weights come from the checkpoint
        if overrides:
            fixed = {"backbone", "backbone_widths", "backbone_blocks", "input_mode", "num_angle_classes",
                     "head", "head_reduce_channels", "head_hidden", "anchor_sizes", "aspect_ratios",
                     "roi_output_size", "input_size", "crop_xywh"}
            bad = fixed & set(overrides)
            if bad:
                raise ValueError(f"cannot override {sorted(bad)} of a trained network")
            cfg = cfg.replace(**overrides)
        model = build_model(cfg)
        sd = {k: v.float() if v.is_floating_point() else v for k, v in ck["state_dict"].items()}
        try:
            model.load_state_dict(sd, strict=True)
        except RuntimeError as e:
            raise CheckpointError(f"{path}: weights do not fit the {cfg.name!r} network described in "
                                  f"the checkpoint (another code version?): {str(e)[:400]}") from e
        meta = ck.get("meta")
        if backend == "auto":
            from perception.onnx_backend import head_path, runtime_available
            cand = Path(onnx_path) if onnx_path is not None else default_onnx_path(path)
            if (torch.device(device).type == "cpu" and cand.is_file() and head_path(cand).is_file()
                    and runtime_available()):
                try:
                    return cls(model, cfg, device, num_threads, meta, backend="onnx", onnx_path=cand)
                except CheckpointError:  # an export of other weights (stale cache): not used
                    pass
            return cls(model, cfg, device, num_threads, meta)
        refresh = onnx_path is None
        if backend == "onnx" and onnx_path is None:
            onnx_path = default_onnx_path(path)
        return cls(model, cfg, device, num_threads, meta, backend=backend,
                   onnx_path=onnx_path, _onnx_refresh=refresh)

    def save(self, path: str | Path, half: bool = True, meta: dict | None = None) -> None:
        sd = {k: (v.half() if half and v.is_floating_point() else v).cpu()
              for k, v in self.model.state_dict().items()}
        save_checkpoint(path, self.cfg, sd, {**self.meta, **(meta or {})})

    # ---- inference -------------------------------------------------------------------------------
    def preprocess(self, rgb: np.ndarray, depth_m: np.ndarray | None, nan_as_missing: bool = False):
        if self.cfg.input_mode != "rgb" and depth_m is None:
            raise InputError(f"the {self.cfg.name!r} detector ({self.cfg.input_mode} input) needs a depth image")
        if depth_m is not None and nan_as_missing:
            depth_m = np.where(np.isfinite(depth_m), depth_m, 0.0).astype(np.float32)
        if not isinstance(rgb, np.ndarray) or rgb.ndim < 2:
            raise InputError(f"rgb must be an (H, W, 3) uint8 array, got {type(rgb).__name__}")
        M = base_transform(self.cfg, (rgb.shape[1], rgb.shape[0]))
        arr = make_input(rgb, depth_m if self.cfg.input_mode != "rgb" else None, self.cfg, M)
        return to_tensor(arr), M

    def postprocess(self, det: dict, M: np.ndarray, top_k: int | None = None,
                    score_threshold: float | None = None) -> list[Grasp]:
        Minv = invert_affine(M)
        R = self.cfg.num_angle_classes
        boxes = det["boxes"].float().cpu().numpy()
        labels = det["labels"].cpu().numpy()
        scores = det["scores"].float().cpu().numpy()
        order = np.argsort(-scores, kind="stable")
        out = []
        for i in order:
            s = float(scores[i])
            if score_threshold is not None and s < score_threshold:
                break
            x1, y1, x2, y2 = boxes[i]
            if x2 - x1 <= 0 or y2 - y1 <= 0:
                continue
            g = Grasp(((x1 + x2) / 2, (y1 + y2) / 2), class_to_angle(int(labels[i]), R),
                      float(x2 - x1), float(y2 - y1), score=s)
            out.append(transform_grasp(g, Minv))
            if top_k is not None and len(out) >= top_k:
                break
        return out

    def network(self, x: torch.Tensor, clock: "_Clock | None" = None) -> list[dict]:
        """(B, C, H, W) network input -> one dict (boxes, labels, scores) per image, stage by stage
        (the same arithmetic as ``self.model(x)`` in eval mode; the onnx backend runs the dense and
        head stages in ONNX Runtime)."""
        m = self.model
        dense, head = (self.onnx.dense, self.onnx.head) if self.onnx is not None else (m.dense, m.head)
        size = (int(x.shape[-2]), int(x.shape[-1]))
        clock = clock or _Clock(None)
        obj, deltas, roi = dense(x)
        clock.tick("backbone")
        proposals = m.propose(obj, deltas, size)
        clock.tick("proposals")
        logits, box_reg = head(m.pool(roi, proposals, size))
        clock.tick("heads")
        return m.decode(logits, box_reg, proposals, size)

    @torch.inference_mode()
    def profile(self, rgb, depth_m=None, nan_as_missing: bool = False) -> tuple[list[Grasp], dict]:
        """``detect`` of one image, and its milliseconds per stage (:data:`STAGES`: preprocess;
        backbone = normalisation + backbone + RPN head convs + ROI channel reduction; proposals =
        anchors, top-k, NMS; heads = RoIAlign + box head + predictor; decoding = null-class rule,
        per-class NMS and the Grasp objects) plus ``total``."""
        clock = _Clock(time.perf_counter)
        x, M = self.preprocess(rgb, depth_m, nan_as_missing)
        clock.tick("preprocess")
        det = self.network(x[None].to(self.device), clock)[0]
        grasps = self.postprocess(det, M)
        clock.tick("decoding")
        return grasps, clock.ms()


class _Clock:
    """Milliseconds between ticks, by stage name (a no-op without a timer)."""

    def __init__(self, timer):
        self.timer = timer
        self.t = timer() if timer else 0.0
        self.t0 = self.t
        self.stages: dict[str, float] = {}

    def tick(self, stage: str) -> None:
        if self.timer:
            t = self.timer()
            self.stages[stage] = self.stages.get(stage, 0.0) + (t - self.t) * 1000
            self.t = t

    def ms(self) -> dict[str, float]:
        return {**self.stages, "total": (self.t - self.t0) * 1000}


def save_checkpoint(path: str | Path, cfg: DetectorConfig, state_dict: dict, meta: dict | None = None,
                    extra: dict | None = None) -> None:
    """Atomic torch.save of a detector checkpoint (tmp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "config": cfg.to_dict(),
               "state_dict": state_dict, "meta": meta or {}}
    if extra:
        payload.update(extra)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
