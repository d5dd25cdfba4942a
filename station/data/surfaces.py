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


def table_xy(depth_m: np.ndarray, intr: CameraIntrinsics, X_WC: np.ndarray) -> np.ndarray:
    """(H, W, 2) world x, y of every pixel back-projected through ``depth_m`` (0 where missing)."""
    h, w = depth_m.shape
    z = np.nan_to_num(depth_m, nan=0.0).astype(np.float32)
    u = (np.arange(w, dtype=np.float32) - np.float32(intr.cx)) / np.float32(intr.fx)
    v = (np.arange(h, dtype=np.float32) - np.float32(intr.cy)) / np.float32(intr.fy)
    R, t = np.asarray(X_WC, np.float32)[:3, :3], np.asarray(X_WC, np.float32)[:3, 3]
    out = np.empty((h, w, 2), np.float32)
    for k in range(2):
        out[..., k] = z * (R[k, 0] * u[None, :] + R[k, 1] * v[:, None] + R[k, 2]) + t[k]
    return out


def board_rgb(rng: np.random.Generator) -> np.ndarray:
    """A board colour: mostly white, cream or light grey (Cornell's board), sometimes any table's."""
    if rng.random() < 0.6:
        r, g, b = colorsys.hsv_to_rgb(rng.uniform(0.05, 0.15), rng.uniform(0.0, 0.12), rng.uniform(0.72, 0.98))
        return np.array([r, g, b], np.float32)
    return np.asarray(random_table_rgba(rng)[:3], np.float32)


def _floor_texture(rng: np.random.Generator, xy: np.ndarray) -> np.ndarray:
    """A procedural texture tile repeated over the table plane, sampled at ``xy`` (H, W)."""
    tile = procedural_texture(rng, TILE_PX)
    tile_m = rng.uniform(0.08, 0.4)
    scale = np.float32(TILE_PX / tile_m)
    return cv2.remap(tile, xy[..., 0] * scale, xy[..., 1] * scale, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_WRAP)


def paint_surfaces(rgb: np.ndarray, label: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics,
                   X_WC: np.ndarray, table_rgba, centre_xy, rng: np.random.Generator,
                   board_prob: float, board_side_m: tuple[float, float], wall_prob: float) -> np.ndarray:
    """``rgb`` (uint8) with the board and floor painted over the table (probability
    ``board_prob``) and the wall over the background (``wall_prob``); the rest unchanged."""
    h, w = label.shape
    seen = np.isfinite(depth_m) & (depth_m > 0)
    table = (label == 0) & seen
    wall = (label == 0) & ~seen
    out = rgb[..., :3].astype(np.float32)
    if table.any() and rng.random() < board_prob:
        xy = table_xy(depth_m, intr, X_WC)
        c = np.asarray(centre_xy, np.float32)[:2] + rng.normal(0, 0.03, 2).astype(np.float32)
        sx, sy = rng.uniform(*board_side_m, 2)
        yaw = rng.uniform(0, math.pi)
        d = xy - c
        along = d[..., 0] * math.cos(yaw) + d[..., 1] * math.sin(yaw)
        across = -d[..., 0] * math.sin(yaw) + d[..., 1] * math.cos(yaw)
        on_board = (np.abs(along) < sx / 2) & (np.abs(across) < sy / 2)
        albedo = max(float(np.asarray(table_rgba[:3], np.float32) @ LUMA), 0.05)
        shade = np.clip((out @ LUMA) / (255 * albedo), 0, 3)
        board = board_rgb(rng) * (1 + rng.uniform(0.0, 0.08) * (_floor_texture(rng, xy) - 0.5))[..., None]
        contrast = rng.uniform(0.2, 0.8)
        floor = np.asarray(random_table_rgba(rng)[:3], np.float32) * \
            (1 - contrast / 2 + contrast * _floor_texture(rng, xy))[..., None]
        new = np.where(on_board[..., None], board, floor) * (255 * shade)[..., None]
        out[table] = new[table]
    if wall.any() and rng.random() < wall_prob:
        contrast = rng.uniform(0.2, 0.7)
        tex = procedural_texture(rng, max(h, w))[:h, :w]
        colour = np.asarray(random_table_rgba(rng)[:3], np.float32) * 255
        out[wall] = colour * (1 - contrast / 2 + contrast * tex[wall])[:, None]
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
