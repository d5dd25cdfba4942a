"""Grasp labels <-> the dense maps of GG-CNN and GR-ConvNet (docs/peers.md, 'Maps').

Rendering (training targets, :func:`render_maps`), for grasps already in network-input pixels:

* Q (``pos``): 1 inside the centre third of every positive rectangle (the rectangle shortened
  to a third of its opening along the closing axis, full jaw across it: GG-CNN's Cornell
  preprocessing), 0 elsewhere. Our labels are multi-grasp: every positive is drawn; where two
  overlap the later one wins (as in both papers' code).
* ``cos`` / ``sin``: cos 2 theta and sin 2 theta of the closing-axis angle (our convention,
  perception/grasp.py; 2 theta makes the 180-degree symmetry continuous). Outside grasps the
  angle is 0 (cos 1, sin 0), as in both papers' code: the loss covers every pixel.
* ``width``: the opening in input pixels / ``max_width_px`` (150), clipped to [0, 1]; 0 outside.

Decoding (:func:`decode_maps`, both papers' post-processing): Gaussian smoothing (Q sigma 2,
cos / sin sigma 2, width sigma 1, replicated borders), angle = 0.5 atan2(sin, cos), opening =
width * max_width_px, then the local maxima of Q (:func:`find_peaks`) ranked by Q; each gives a
:class:`Grasp` with ``jaw = opening / 2`` (their code) and ``score`` = Q at the peak, mapped back
to camera pixels with the inverse of the input transform (perception/preprocess.py).
"""

from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

from perception.grasp import Grasp
from perception.preprocess import invert_affine, transform_grasp

CENTRE_FRACTION = 1.0 / 3.0
PLATEAU_TOL = 1e-4     # Q values this close count as one flat top (find_peaks)


def centre_polygon(g: Grasp) -> np.ndarray:
    """4x2 corners of the centre third of ``g`` (a third of the opening, the full jaw)."""
    return Grasp(g.center_px, g.angle_deg, g.opening_px * CENTRE_FRACTION, g.jaw_px).corners()


def render_maps(grasps: Sequence[Grasp], size: int, max_width_px: float) -> np.ndarray:
    """(4, size, size) float32 label maps (pos, cos, sin, width) of grasps in input pixels."""
    pos = np.zeros((size, size), np.float32)
    ang = np.zeros((size, size), np.float32)
    width = np.zeros((size, size), np.float32)
    for g in grasps:
        pts = centre_polygon(g)
        x0, y0 = np.maximum(np.floor(pts.min(axis=0)).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(pts.max(axis=0)).astype(int) + 1, size)
        if x1 <= x0 or y1 <= y0:
            continue
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        # 4 fractional bits: the polygon's sub-pixel corners, pixel centres at integer coordinates
        cv2.fillPoly(mask, [np.round((pts - (x0, y0)) * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
        m = mask.astype(bool)
        if not m.any():  # a sliver thinner than a pixel: its centre pixel
            cx, cy = (int(round(v)) for v in g.center_px)
            if not (x0 <= cx < x1 and y0 <= cy < y1):
                continue
            m[cy - y0, cx - x0] = True
        pos[y0:y1, x0:x1][m] = 1.0
        ang[y0:y1, x0:x1][m] = math.radians(g.angle_deg)
        width[y0:y1, x0:x1][m] = min(g.opening_px / max_width_px, 1.0)
    return np.stack([pos, np.cos(2 * ang), np.sin(2 * ang), width]).astype(np.float32)


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return img
    r = int(4.0 * sigma + 0.5)  # the kernel of skimage.filters.gaussian (truncate 4)
    return cv2.GaussianBlur(img, (2 * r + 1, 2 * r + 1), sigma, borderType=cv2.BORDER_REPLICATE)


def smooth_maps(maps: np.ndarray, q_sigma: float = 2.0, angle_sigma: float = 2.0,
                width_sigma: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Network output (4, S, S) -> smoothed Q, angle (radians, [-pi/2, pi/2]), width (0..1).

    The papers smooth the angle map itself; we smooth cos and sin with the same sigma before the
    atan2, which is the same away from the +-90 degree wrap and does not blur across it."""
    m = np.asarray(maps, np.float32)
    q = _blur(np.ascontiguousarray(m[0]), q_sigma)
    cos2 = _blur(np.ascontiguousarray(m[1]), angle_sigma)
    sin2 = _blur(np.ascontiguousarray(m[2]), angle_sigma)
    width = _blur(np.ascontiguousarray(m[3]), width_sigma)
    return q, 0.5 * np.arctan2(sin2, cos2), width


def find_peaks(q: np.ndarray, min_distance: int, threshold: float, num_peaks: int) -> np.ndarray:
    """(K, 2) row, col of Q's local maxima, highest first: maxima of a (2 d + 1)^2 window above
    ``threshold``, no two within ``min_distance`` px (Chebyshev), at most ``num_peaks``
    (skimage's ``peak_local_max`` as the papers call it, without its border exclusion: grasps
    near the crop's edge are kept). A flat top (connected maxima within :data:`PLATEAU_TOL`, e.g.
    a saturated Q) is one peak at its pixel nearest its centroid, not at its first pixel."""
    d = int(min_distance)
    q = np.ascontiguousarray(q, np.float32)
    local_max = cv2.dilate(q, np.ones((2 * d + 1, 2 * d + 1), np.uint8), borderType=cv2.BORDER_REPLICATE)
    cand = (q >= local_max - PLATEAU_TOL) & (q > threshold)
    if not cand.any():
        return np.zeros((0, 2), np.int64)
    _, labels = cv2.connectedComponents(cand.astype(np.uint8), connectivity=8)
    rows, cols = np.nonzero(cand)
    lbl = labels[rows, cols]
    n = np.bincount(lbl)
    cr = np.bincount(lbl, weights=rows) / np.maximum(n, 1)
    cc = np.bincount(lbl, weights=cols) / np.maximum(n, 1)
    dist = (rows - cr[lbl]) ** 2 + (cols - cc[lbl]) ** 2
    first = np.lexsort((dist, lbl))                       # by component, nearest the centroid first
    keep = first[np.r_[True, lbl[first][1:] != lbl[first][:-1]]]
    order = keep[np.argsort(-q[rows[keep], cols[keep]], kind="stable")]
    kept: list[tuple[int, int]] = []
    for r, c in zip(rows[order], cols[order]):
        if all(max(abs(r - kr), abs(c - kc)) > d for kr, kc in kept):
            kept.append((int(r), int(c)))
            if len(kept) >= num_peaks:
                break
    return np.array(kept, dtype=np.int64).reshape(-1, 2)


def decode_maps(maps: np.ndarray, M: np.ndarray, max_width_px: float, *, q_sigma: float = 2.0,
                angle_sigma: float = 2.0, width_sigma: float = 1.0, min_distance: int = 10,
                threshold: float = 0.05, num_peaks: int = 50) -> list[Grasp]:
    """Network output (4, S, S) -> grasps in camera pixels, ranked by Q (best first).

    ``M``: the camera -> network input map the input was made with (perception/preprocess.py
    ``base_transform``); each grasp is built in input pixels and mapped back with its inverse,
    exactly as our detector maps its boxes back."""
    q, angle, width = smooth_maps(maps, q_sigma, angle_sigma, width_sigma)
    Minv = invert_affine(M)
    out = []
    for r, c in find_peaks(q, min_distance, threshold, num_peaks):
        opening = max(float(width[r, c]) * max_width_px, 1.0)
        g = Grasp((float(c), float(r)), math.degrees(float(angle[r, c])), opening, opening / 2,
                  score=float(q[r, c]))
        out.append(transform_grasp(g, Minv))
    return out
