"""Labels judged as the planner executes them: a rectangle's truth is that of the pose it becomes.

A labelled rectangle carries no height and no opening: the planner (planning/backprojection.py)
reads both from the depth image (pads 25 mm under the surface seen at the rectangle's centre, the
finger-landing rule, an opening from the drawn width and the scanned extent). The antipodal check
judges the labeller's own pose, often another one: a standing bottle's low, wide proposal fails by
collision while the planner, at the same rectangle, grasps the neck and lifts (8 of 13 `collision`
negatives on the bottle lifted with the arm). So every negative is re-judged at the planner's pose:

1. ``TopDownView`` renders the scene's meshes into a depth image of a virtual camera straight above
   (a z-buffer of the triangles, noise-free, the table everywhere else);
2. each 3-D label is drawn as its rectangle in that view (station/labels/projection.py) and
   back-projected by the planner's own function into (X_WG, opening);
3. the antipodal check of that pose decides: a negative stays only if it fails there too.

Positives are not re-judged (station/labels/labelling.py says why: the check is stricter than
physics, which is safe only for a failure).

Pure numpy / trimesh (no Drake).
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from perception.camera import CameraIntrinsics
from planning.backprojection import (
    BackprojectionError,
    BackprojectionParams,
    backproject_grasp,
)
from planning.gripper import GripperGeometry
from station.labels.antipodal import AntipodalScene
from station.labels.label_types import LabellerParams, LabelReason
from station.labels.projection import project_grasp


class TopDownView:
    """Depth image of the scene's meshes seen from ``height_m`` straight above their middle.

    ``pixel_m`` is the pixel size on the table (about the station camera's, 1.3 mm at 0.8 m);
    the image covers the objects plus ``margin_m`` (the fingers land up to ~6 cm beside a grasp).
    """

    def __init__(self, meshes: list[trimesh.Trimesh], table_z: float, pixel_m: float = 0.00125,
                 margin_m: float = 0.12, height_m: float = 2.0):
        lo = np.min([m.bounds[0] for m in meshes], axis=0) if meshes else np.zeros(3)
        hi = np.max([m.bounds[1] for m in meshes], axis=0) if meshes else np.zeros(3)
        centre = (lo[:2] + hi[:2]) / 2
        half = (hi[:2] - lo[:2]) / 2 + margin_m
        f = height_m / pixel_m
        w, h = math.ceil(2 * half[0] / pixel_m) | 1, math.ceil(2 * half[1] / pixel_m) | 1
        self.intrinsics = CameraIntrinsics(w, h, f, f, (w - 1) / 2, (h - 1) / 2)
        # camera frame C: z_C down the world's -z, x_C = x_W, y_C = -y_W (a right-handed frame)
        X = np.eye(4)
        X[:3, :3] = np.diag([1.0, -1.0, -1.0])
        X[:3, 3] = [centre[0], centre[1], table_z + height_m]
        self.X_WC = X
        self.table_z = float(table_z)
        self.depth_m = np.full((h, w), height_m, dtype=float)   # the table: everywhere else
        for m in meshes:
            self._draw(m, pixel_m)

    def _draw(self, mesh: trimesh.Trimesh, pixel_m: float) -> None:
        """z-buffer the mesh's triangles that face the camera (the others are hidden or edge-on):
        small ones together in a fixed window of pixels, the few large ones one by one."""
        to_camera = self.X_WC[:3, 3] - mesh.triangles_center
        up = np.einsum("ij,ij->i", mesh.face_normals, to_camera) > 1e-9
        p_C = (mesh.vertices - self.X_WC[:3, 3]) @ self.X_WC[:3, :3]
        uv = self.intrinsics.project(p_C)
        tri_uv, tri_z = uv[mesh.faces[up]], p_C[mesh.faces[up]][:, :, 2]
        lo = np.floor(tri_uv.min(axis=1)).astype(int)
        span = np.ceil(tri_uv.max(axis=1)).astype(int) - lo
        small = np.all(span < _WINDOW, axis=1)
        d = np.arange(_WINDOW)
        du, dv = (a.ravel() for a in np.meshgrid(d, d))
        self._fill(tri_uv[small], tri_z[small], lo[small, 0, None] + du, lo[small, 1, None] + dv)
        for i in np.flatnonzero(~small):
            gu, gv = np.meshgrid(np.arange(lo[i, 0], lo[i, 0] + span[i, 0] + 1),
                                 np.arange(lo[i, 1], lo[i, 1] + span[i, 1] + 1))
            self._fill(tri_uv[i:i + 1], tri_z[i:i + 1], gu.ravel()[None], gv.ravel()[None])

    def _fill(self, tri_uv: np.ndarray, tri_z: np.ndarray, pu: np.ndarray, pv: np.ndarray) -> None:
        """Nearest depth at candidate pixels (pu, pv: T x N) inside triangles (T x 3 x 2)."""
        a, b, c = (tri_uv[:, j, None] for j in range(3))
        det = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (c[..., 0] - a[..., 0]) * (b[..., 1] - a[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            l1 = ((pu - a[..., 0]) * (c[..., 1] - a[..., 1]) - (c[..., 0] - a[..., 0]) * (pv - a[..., 1])) / det
            l2 = ((b[..., 0] - a[..., 0]) * (pv - a[..., 1]) - (pu - a[..., 0]) * (b[..., 1] - a[..., 1])) / det
        l0 = 1 - l1 - l2
        h, w = self.depth_m.shape
        eps = 1e-3    # shared edges: no cracks between neighbouring triangles
        inside = ((np.abs(det) > 1e-12) & (l0 >= -eps) & (l1 >= -eps) & (l2 >= -eps)
                  & (pu >= 0) & (pu < w) & (pv >= 0) & (pv < h))
        z = l0 * tri_z[:, 0, None] + l1 * tri_z[:, 1, None] + l2 * tri_z[:, 2, None]
        flat = self.depth_m.reshape(-1)
        np.minimum.at(flat, pv[inside] * w + pu[inside], z[inside])


_WINDOW = 6   # pixels: a triangle narrower than this is drawn in the vectorised pass


class ExecutionCheck:
    """The antipodal check of the pose the planner makes of a labelled rectangle."""

    def __init__(self, scene: AntipodalScene, gripper: GripperGeometry, params: LabellerParams,
                 backprojection: BackprojectionParams | None = None):
        self.scene, self.gripper, self.params = scene, gripper, params
        self.backprojection = backprojection or BackprojectionParams()
        self.view = TopDownView(scene.meshes, scene.table_z)

    def reason(self, k: int, X_WG: np.ndarray, drawn_opening_m: float,
               graze_m: float = 0.0) -> LabelReason | None:
        """The check's reason at the planner's pose for the rectangle of (X_WG, drawn opening)
        on object ``k`` (``graze_m``: AntipodalScene.evaluate's); None when the rectangle leaves
        the view or cannot be back-projected."""
        v = self.view
        g = project_grasp(X_WG, drawn_opening_m, v.intrinsics, v.X_WC, self.gripper, 1.0, None,
                          self.params.min_rect_px)
        if g is None:
            return None
        try:
            pose = backproject_grasp(g, v.depth_m, v.intrinsics, v.X_WC, v.table_z, self.gripper,
                                     self.backprojection)
        except BackprojectionError:
            return None
        reason, _info = self.scene.evaluate(k, pose.X_WG, pose.opening_m, graze_m)
        return reason
