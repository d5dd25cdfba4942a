"""Image-space surfaces for a look (``station.data.look``): a plain board on a floor, a wall.

Our table is one box with one colour, and Drake's VTK lights and geometry are fixed per scene, so
what lies around the objects is painted after rendering: each table pixel is back-projected
through the rendered depth onto the table plane, and pixels inside a seeded rectangle there (the
board, centred near the aimed object) take a plain board colour, those outside a floor colour with
a procedural texture laid out in table coordinates (so it shrinks with distance like a real floor).
The rendered shading is kept: a painted pixel is its new albedo times the rendered pixel's
luminance over the table colour's, so light falloff and cast shadows stay. Pixels where nothing
was rendered (no depth) are the wall: a colour with an image-space texture. Objects are never
painted here (their pixels are those of the label image), so the labels still fit the image.
"""

from __future__ import annotations

import colorsys
import math

import cv2
import numpy as np

from perception.camera import CameraIntrinsics
from station.data.appearance import procedural_texture, random_table_rgba

LUMA = np.array([0.299, 0.587, 0.114], np.float32)
TILE_PX = 128                          # a floor texture tile, laid out over tile_m of the table plane
WALL_TEXTURE_PX = 160                  # the wall's texture, made at this size and stretched
REMAP_COLS = 1024


def table_xy(depth_m: np.ndarray, intr: CameraIntrinsics, X_WC: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(N, 2) world x, y of the pixels ``idx`` (flat indices) back-projected through ``depth_m``."""
    w = depth_m.shape[1]
    z = depth_m.reshape(-1)[idx].astype(np.float32)
    rx = ((idx % w).astype(np.float32) - np.float32(intr.cx)) * np.float32(1 / intr.fx)
    ry = ((idx // w).astype(np.float32) - np.float32(intr.cy)) * np.float32(1 / intr.fy)
    X = np.asarray(X_WC, np.float64)
    return np.stack([z * (rx * np.float32(X[k, 0]) + ry * np.float32(X[k, 1]) + np.float32(X[k, 2]))
                     + np.float32(X[k, 3]) for k in range(2)], axis=1)


def _luma(rgb: np.ndarray) -> np.ndarray:
    """(N,) luminance of (N, 3) colours (a weighted sum, no BLAS call: it runs once per image)."""
    rgb = rgb.astype(np.float32)
    return rgb[:, 0] * LUMA[0] + rgb[:, 1] * LUMA[1] + rgb[:, 2] * LUMA[2]


def board_rgb(rng: np.random.Generator) -> np.ndarray:
    """A board colour: mostly white, cream or light grey (Cornell's board), sometimes any table's."""
    if rng.random() < 0.6:
        r, g, b = colorsys.hsv_to_rgb(rng.uniform(0.05, 0.15), rng.uniform(0.0, 0.12), rng.uniform(0.72, 0.98))
        return np.array([r, g, b], np.float32)
    return np.asarray(random_table_rgba(rng)[:3], np.float32)


def _floor_texture(rng: np.random.Generator, xy: np.ndarray) -> np.ndarray:
    """A procedural texture tile repeated over the table plane, sampled at the points ``xy``."""
    tile = procedural_texture(rng, TILE_PX)
    scale = np.float32(TILE_PX / rng.uniform(0.08, 0.4))
    n = len(xy)
    rows = -(-n // REMAP_COLS)            # remap wants an image-shaped map: N points as rows of 1024
    maps = np.zeros((2, rows * REMAP_COLS), np.float32)
    maps[:, :n] = xy.T * scale
    return cv2.remap(tile, maps[0].reshape(rows, REMAP_COLS), maps[1].reshape(rows, REMAP_COLS),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP).reshape(-1)[:n]


def paint_surfaces(rgb: np.ndarray, label: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics,
                   X_WC: np.ndarray, table_rgba, centre_xy, rng: np.random.Generator,
                   board_prob: float, board_side_m: tuple[float, float], wall_prob: float) -> np.ndarray:
    """``rgb`` (uint8) with the board and floor painted over the table (probability
    ``board_prob``) and the wall over the background (``wall_prob``); the rest unchanged."""
    h, w = label.shape
    seen = np.isfinite(depth_m) & (depth_m > 0)
    out = rgb[..., :3].copy()
    flat = out.reshape(-1, 3)
    idx = np.flatnonzero((label == 0) & seen)
    if len(idx) and rng.random() < board_prob:
        xy = table_xy(depth_m, intr, X_WC, idx)
        d = xy - (np.asarray(centre_xy, np.float32)[:2] + rng.normal(0, 0.03, 2).astype(np.float32))
        sx, sy = rng.uniform(*board_side_m, 2)
        yaw = rng.uniform(0, math.pi)
        c, s = np.float32(math.cos(yaw)), np.float32(math.sin(yaw))
        on_board = (np.abs(d[:, 0] * c + d[:, 1] * s) < sx / 2) & (np.abs(d[:, 1] * c - d[:, 0] * s) < sy / 2)
        albedo = max(float(_luma(np.asarray(table_rgba[:3], np.float32)[None])[0]), 0.05)
        shade = np.clip(_luma(flat[idx]) * np.float32(1 / albedo), 0, 765)
        board = board_rgb(rng) * (1 + rng.uniform(0.0, 0.08) * (_floor_texture(rng, xy) - 0.5))[:, None]
        contrast = rng.uniform(0.2, 0.8)
        floor = np.asarray(random_table_rgba(rng)[:3], np.float32) * \
            (1 - contrast / 2 + contrast * _floor_texture(rng, xy))[:, None]
        new = np.where(on_board[:, None], board, floor) * shade[:, None]
        flat[idx] = np.clip(new + 0.5, 0, 255).astype(np.uint8)
    wall = np.flatnonzero((label == 0) & ~seen)
    if len(wall) and rng.random() < wall_prob:
        contrast = rng.uniform(0.2, 0.7)
        tex = cv2.resize(procedural_texture(rng, WALL_TEXTURE_PX), (max(h, w), max(h, w)))[:h, :w]
        colour = np.asarray(random_table_rgba(rng)[:3], np.float32) * 255
        flat[wall] = np.clip(colour * (1 - contrast / 2 + contrast * tex.reshape(-1)[wall])[:, None] + 0.5,
                             0, 255).astype(np.uint8)
    return out
