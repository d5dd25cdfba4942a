"""Network input construction: validation, crop + resize, depth normalisation, RG-D / RGB / RGB-D.

The network never sees camera pixels directly: a 2x3 affine map ``M`` (camera pixels -> network
input pixels) is applied to the image and its depth with one ``cv2.warpAffine`` each; training
augmentation (perception/datasets/common.py) composes a random rotation / translation into the same
map, and detections are mapped back to camera pixels with its inverse. Because ``M`` is a
similarity (rotation, uniform scale, translation), a grasp rectangle stays a rectangle: its four
corners are transformed and the grasp is rebuilt with :meth:`Grasp.from_corners`.

Depth channel (docs/method.md, 'Input encoding (RG-D)'): depth normalised to 1..255 over a range, missing depth = 0.
``depth_norm="fixed"`` maps ``depth_range_m`` (near -> 1, far -> 255, as the ivalab conversion
``(depth_mm - 500) / 700 * 255``); ``"minmax"`` (the default preset) uses each image's own valid
range inside the network input (at least ``depth_min_span_m`` wide), which makes the input
independent of the camera height and of the depth units' offset.
"""

from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

from perception.config import DetectorConfig
from perception.grasp import Grasp


class InputError(ValueError):
    """A detector input with the wrong shape, type or values."""

    bad_input = True    # the command line prints it as one line, exit status 2


# ---- validation ---------------------------------------------------------------------------------
def validate_rgb(rgb) -> np.ndarray:
    if not isinstance(rgb, np.ndarray):
        raise InputError(f"rgb must be a numpy array (H, W, 3), got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        ch = rgb.shape[2] if rgb.ndim == 3 else 1
        raise InputError(f"rgb must have 3 channels (H, W, 3 RGB), got shape {rgb.shape} "
                         f"({ch} channel{'s' if ch != 1 else ''}); drop alpha with rgb[..., :3], "
                         "convert grey with cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)")
    if rgb.dtype != np.uint8:
        if np.issubdtype(rgb.dtype, np.floating) and rgb.size and float(np.nanmax(rgb)) <= 1.0:
            raise InputError("rgb must be uint8 0..255; got floats in 0..1: use (rgb * 255).astype(np.uint8)")
        raise InputError(f"rgb must be uint8 0..255, got dtype {rgb.dtype}")
    return rgb


def validate_depth(depth_m, shape: tuple[int, int] | None = None, nan_as_missing: bool = False) -> np.ndarray:
    if not isinstance(depth_m, np.ndarray):
        raise InputError(f"depth must be a numpy array (H, W) in metres, got {type(depth_m).__name__}")
    d = depth_m
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise InputError(f"depth must be a single-channel (H, W) image in metres, got shape {depth_m.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        raise InputError(f"depth must be float metres, got dtype {d.dtype}; for uint16 millimetres "
                         "pass depth.astype(np.float32) / 1000")
    if shape is not None and d.shape != tuple(shape):
        raise InputError(f"depth shape {d.shape} does not match the rgb image {tuple(shape)}")
    bad = ~np.isfinite(d)
    if bad.any():
        if not nan_as_missing:
            raise InputError(f"depth has {int(bad.sum())} NaN/inf pixels; mark missing depth with 0 "
                             "(np.nan_to_num(depth, nan=0.0, posinf=0.0)) or pass nan_as_missing=True")
        d = np.where(bad, 0.0, d)
    if (d < 0).any():
        raise InputError("depth has negative values; depth is a distance in metres, 0 = missing")
    if d.size and float(d.max()) > 50.0:
        raise InputError(f"depth max {float(d.max()):.1f} m is implausible: millimetres given as metres? "
                         "divide by 1000")
    return d.astype(np.float32, copy=False)


# ---- geometry -----------------------------------------------------------------------------------
def base_transform(cfg: DetectorConfig, image_wh: tuple[int, int]) -> np.ndarray:
    """2x3 affine map camera pixels -> network input for inference: crop + resize."""
    w, h = image_wh
    if cfg.crop_xywh is None:
        x0, y0, cw, ch = 0, 0, w, h
    else:
        x0, y0, cw, ch = cfg.crop_xywh
        if x0 + cw > w or y0 + ch > h:  # smaller image than the camera's: take its central square
            side = min(w, h, cw, ch)
            x0, y0, cw, ch = (w - side) // 2, (h - side) // 2, side, side
    s = cfg.input_size / max(cw, ch)
    return np.array([[s, 0.0, -x0 * s], [0.0, s, -y0 * s]], dtype=np.float64)


def invert_affine(M: np.ndarray) -> np.ndarray:
    return cv2.invertAffineTransform(np.asarray(M, dtype=np.float64))


def transform_points(M: np.ndarray, pts: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64)
    return pts @ M[:, :2].T + M[:, 2]


def transform_grasp(g: Grasp, M: np.ndarray) -> Grasp:
    """The grasp under a similarity map M (rotation + uniform scale + translation)."""
    return Grasp.from_corners(transform_points(M, g.corners()), score=g.score, object_id=g.object_id)


def transform_grasps(grasps: Sequence[Grasp], M: np.ndarray) -> list[Grasp]:
    return [transform_grasp(g, M) for g in grasps]


# ---- image construction -------------------------------------------------------------------------
def normalize_depth(depth_m: np.ndarray, cfg: DetectorConfig) -> np.ndarray:
    """Depth (metres, 0 = missing) -> uint8, valid pixels 1..255 (near -> 1), missing -> 0."""
    valid = depth_m > 0
    out = np.zeros(depth_m.shape, dtype=np.uint8)
    if not valid.any():
        return out
    if cfg.depth_norm == "fixed":
        near, far = cfg.depth_range_m
    else:
        v = depth_m[valid]
        near = float(v.min())
        far = max(float(v.max()), near + cfg.depth_min_span_m)
    scaled = 1.0 + (depth_m - near) * (254.0 / max(far - near, 1e-6))
    out[valid] = np.clip(scaled[valid], 1.0, 255.0).astype(np.uint8)
    return out


def make_input(rgb: np.ndarray, depth_m: np.ndarray | None, cfg: DetectorConfig,
               M: np.ndarray | None = None, border_rgb: int = 0, replicate_border: bool = False,
               nan_as_missing: bool = False) -> np.ndarray:
    """Validated camera images -> network input (input_size, input_size, C) uint8.

    ``replicate_border`` (training augmentation): areas rotated in from outside the image repeat
    the border (the table) instead of being black (RGB) / missing (depth), so the network never
    learns "black corners" that inference never shows.
    """
    rgb = validate_rgb(rgb)
    h, w = rgb.shape[:2]
    if M is None:
        M = base_transform(cfg, (w, h))
    size = (cfg.input_size, cfg.input_size)
    if replicate_border:
        border = {"borderMode": cv2.BORDER_REPLICATE}
        depth_border = border
    else:
        border = {"borderMode": cv2.BORDER_CONSTANT, "borderValue": (border_rgb,) * 3}
        depth_border = {"borderMode": cv2.BORDER_CONSTANT, "borderValue": 0.0}
    img = cv2.warpAffine(rgb, M, size, flags=cv2.INTER_LINEAR, **border)
    if cfg.input_mode == "rgb":
        return img
    if depth_m is None:
        raise InputError(f"input mode {cfg.input_mode!r} needs a depth image")
    d = validate_depth(depth_m, (h, w), nan_as_missing=nan_as_missing)
    dw = cv2.warpAffine(d, M, size, flags=cv2.INTER_NEAREST, **depth_border)
    dn = normalize_depth(dw, cfg)
    if cfg.input_mode == "rgd":
        img = img.copy()
        img[..., 2] = dn
        return img
    return np.concatenate([img, dn[..., None]], axis=2)


def to_tensor(arr: np.ndarray):
    """(H, W, C) uint8 -> torch uint8 (C, H, W); the network normalises."""
    import torch
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(2, 0, 1)))


# The ivalab multi-object set's RG-D encoding (docs/dataset_format.md, "ivalab"): the blue channel
# is B = uint8((depth_mm - 500) / 700 * 255), 0 = missing.
IVALAB_DEPTH_NEAR_MM = 500.0
IVALAB_DEPTH_SPAN_MM = 700.0


def depth_mm_to_rgd_blue(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 depth in mm (0 = missing) -> the ivalab RG-D blue channel (uint8, 0 = missing)."""
    b = np.clip((depth_mm.astype(np.float32) - IVALAB_DEPTH_NEAR_MM) / IVALAB_DEPTH_SPAN_MM * 255.0,
                0, 255)
    b[depth_mm == 0] = 0
    return b.astype(np.uint8)


def rgd_to_depth_m(b: np.ndarray, near_mm: float = IVALAB_DEPTH_NEAR_MM,
                   span_mm: float = IVALAB_DEPTH_SPAN_MM) -> np.ndarray:
    """Invert the ivalab RG-D encoding (``depth_mm_to_rgd_blue``); B = 0 -> missing."""
    b = np.asarray(b, dtype=np.float32)
    d = (b / 255.0 * span_mm + near_mm) / 1000.0
    d[b <= 0] = 0.0
    return d


def angle_rotation_matrix(center_xy: tuple[float, float], angle_deg: float, scale: float = 1.0) -> np.ndarray:
    """2x3 map rotating image content by +angle_deg in the grasp angle convention (x -> y, y down)."""
    a = math.radians(angle_deg)
    c, s = math.cos(a) * scale, math.sin(a) * scale
    cx, cy = center_xy
    # p' = R (p - c) + c with R = [[c, -s], [s, c]] (turns +x towards +y)
    return np.array([[c, -s, cx - c * cx + s * cy], [s, c, cy - s * cx - c * cy]], dtype=np.float64)


def compose(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The affine map 'B then A' (both 2x3)."""
    A3 = np.vstack([A, [0, 0, 1]])
    B3 = np.vstack([B, [0, 0, 1]])
    return (A3 @ B3)[:2]
