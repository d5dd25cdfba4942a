"""Image grasp + depth + intrinsics + camera pose -> gripper pose ``X_WG`` and opening in metres.

Approach direction (the choice this project makes): **the table normal** (top-down), ``z_G = -z_W``.
The closing axis ``x_G`` is the image closing axis back-projected onto a horizontal plane at the
object's surface height (so a tilted camera still gives the right direction on the table), and
``y_G = z_G x x_G``. A parallel gripper is symmetric: ``x_G`` and ``-x_G`` are the same grasp; the
motion planner picks the one that is kinder to the wrist (``flip_closing_axis``).

Depth is read robustly: the world heights of the valid pixels (finite, > 0) inside the central part
of the rectangle (``center_along`` of the opening along the closing axis, ``center_across`` of the
jaw across it) are split into "object" (more than ``min_object_height_m`` above the table) and
"table"; the surface height is the median of the object heights (edges, holes and speckle do not
move a median), falling back to the table when the rectangle centre sees no object. The pad centre
(the grasp-frame origin) is placed ``grasp_depth_m`` below that surface, but never so low that the
finger tips come within ``tip_clearance_m`` of the table. Each finger then descends on its own
footprint (finger landing): the grasp is lifted until both tips clear what the depth image shows
there, and a lift that leaves the tips above everything between the pads (less than
``min_pad_overlap_m`` to squeeze) rejects the grasp, so the planner tries the next one.
A part narrower along the closing axis than the closed fingers' gap plus ``min_part_width_m``
(the labeller's ``TOO_THIN`` rule) is rejected: Drake's WSG 50 closes to a 5 mm gap between its
studs, and a screwdriver's 7 mm shaft held there pivoted out of the fingers.
Optionally (``thin_extent_m`` > 0, off by default: on the bowl's rim it made things worse in
simulation) thin parts (the object's extent along the closing axis, scanned in the depth image,
below ``thin_extent_m``) are grasped ``thin_grasp_depth_m`` below their top (the 90th percentile
of the region's heights), since a wall may slope below its edge and slip out of parallel pads (a
bowl's rim).

Opening: the rectangle's opening back-projected onto the surface plane, widened by
``opening_margin_frac`` and ``opening_margin_m``, and at least the object's own extent along the
closing axis (scanned in the depth image) plus ``finger_clearance_m`` per side; clipped to the
gripper's range. Pure numpy: no Drake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.camera import CameraIntrinsics, invert_pose, transform_points
from perception.grasp import Grasp
from planning.gripper import WSG50, GripperGeometry


class BackprojectionError(ValueError):
    """The grasp cannot be turned into a 3-D pose (no valid depth, ray parallel to the table...)."""


@dataclass(frozen=True)
class BackprojectionParams:
    center_along: float = 0.2          # fraction of opening_px, each side of the centre
    center_across: float = 0.5         # fraction of jaw_px, each side of the centre
    min_region_px: float = 2.0         # the region is at least this many pixels each side
    min_object_height_m: float = 0.004  # above the table = object (scissors are 7.8 mm tall)
    grasp_depth_m: float = 0.025       # pad centre below the object's top surface
    max_grasp_fraction: float = 0.6    # ... but at most this fraction of the object's height
    finger_landing: bool = True        # lift the grasp so each finger tip clears its footprint (the bowl: the inner tip no longer lands on the curved inside)
    min_pad_overlap_m: float = 0.002   # a landing lift that leaves the pads less of the object than this rejects the grasp (0 = off)
    min_part_width_m: float = 0.004    # a part under the closed gap + this is rejected (0 = off)
    thin_extent_m: float = 0.0         # narrower than this along the closing axis = a thin part
    thin_grasp_depth_m: float = 0.008  # ... grasped this far below its top
    tip_clearance_m: float = 0.003     # finger tips stay this far above the table (flat objects)
    opening_margin_frac: float = 0.10
    opening_margin_m: float = 0.010
    finger_clearance_m: float = 0.008  # per side, beyond the object's scanned extent
    scan_factor: float = 1.6           # scan the depth this far (x opening_px) along the axis


@dataclass(frozen=True)
class GraspPose:
    """A top-down gripper pose in the world (4x4, frame G of planning/gripper.py) and an opening."""

    X_WG: np.ndarray
    opening_m: float
    surface_z_m: float
    table_z_m: float
    object_height_m: float
    grasp: Grasp | None = None
    on_object: bool = True            # False when the rectangle centre saw only the table
    extent_m: float | None = None     # object extent along the closing axis, from the depth scan

    @property
    def position(self) -> np.ndarray:
        return self.X_WG[:3, 3].copy()

    @property
    def closing_axis_W(self) -> np.ndarray:
        return self.X_WG[:3, 0].copy()

    def flipped(self) -> "GraspPose":
        """The same grasp with x_G and y_G reversed (a 180-degree turn about z_G)."""
        X = self.X_WG.copy()
        X[:3, 0] *= -1.0
        X[:3, 1] *= -1.0
        return GraspPose(X, self.opening_m, self.surface_z_m, self.table_z_m,
                         self.object_height_m, self.grasp, self.on_object, self.extent_m)

    def to_dict(self) -> dict:
        return {"X_WG": self.X_WG.tolist(), "opening_m": self.opening_m,
                "surface_z_m": self.surface_z_m, "table_z_m": self.table_z_m,
                "object_height_m": self.object_height_m, "on_object": self.on_object,
                "extent_m": self.extent_m}


def as_pose_matrix(X) -> np.ndarray:
    """A 4x4 numpy pose from a 4x4 array or anything with ``GetAsMatrix4`` (Drake RigidTransform)."""
    if hasattr(X, "GetAsMatrix4"):
        X = X.GetAsMatrix4()
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4):
        raise ValueError(f"expected a 4x4 pose, got shape {X.shape}")
    return X


def as_depth_image(depth_m) -> np.ndarray:
    """A 2-D float depth image in metres (Drake's images are H x W x 1)."""
    d = np.asarray(depth_m)
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise ValueError(f"expected an H x W depth image, got shape {d.shape}")
    return d


# ---- rays and planes ----------------------------------------------------------------------------
def pixel_rays_W(uv: np.ndarray, intrinsics: CameraIntrinsics, X_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and unit directions (..., 3) in the world of the rays through pixels (..., 2)."""
    uv = np.asarray(uv, dtype=float)
    d_C = intrinsics.backproject(uv, np.ones(uv.shape[:-1]))
    d_W = d_C @ X_WC[:3, :3].T
    d_W /= np.linalg.norm(d_W, axis=-1, keepdims=True)
    return X_WC[:3, 3].copy(), d_W


def intersect_horizontal(uv: np.ndarray, z_W: float, intrinsics: CameraIntrinsics,
                         X_WC: np.ndarray) -> np.ndarray:
    """Points (..., 3) where the rays through pixels (..., 2) meet the plane z = z_W."""
    o, d = pixel_rays_W(uv, intrinsics, X_WC)
    dz = d[..., 2]
    if np.any(np.abs(dz) < 1e-9):
        raise BackprojectionError("a pixel ray is parallel to the table plane")
    s = (z_W - o[2]) / dz
    if np.any(s <= 0):
        raise BackprojectionError("the plane is behind the camera for some pixel")
    return o + s[..., None] * d


def depth_to_world(depth_m: np.ndarray, intrinsics: CameraIntrinsics, X_WC: np.ndarray,
                   stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) of the valid pixels and their pixel coordinates (N, 2)."""
    depth_m = as_depth_image(depth_m)
    X_WC = as_pose_matrix(X_WC)
    d = np.asarray(depth_m, dtype=float)[::stride, ::stride]
    vv, uu = np.mgrid[0:depth_m.shape[0]:stride, 0:depth_m.shape[1]:stride]
    ok = np.isfinite(d) & (d > 0)
    uv = np.stack([uu[ok], vv[ok]], axis=-1).astype(float)
    return transform_points(X_WC, intrinsics.backproject(uv, d[ok])), uv


def height_map(depth_m: np.ndarray, intrinsics: CameraIntrinsics, X_WC: np.ndarray) -> np.ndarray:
    """World z of every pixel (NaN where there is no depth)."""
    d = as_depth_image(depth_m).astype(float)
    X_WC = as_pose_matrix(X_WC)
    h, w = d.shape
    vv, uu = np.mgrid[0:h, 0:w]
    d_C = intrinsics.backproject(np.stack([uu, vv], axis=-1).astype(float), np.ones((h, w)))
    z = X_WC[2, 3] + d * (d_C @ X_WC[2, :3])
    z[~(np.isfinite(d) & (d > 0))] = np.nan
    return z


def estimate_table_z(depth_m: np.ndarray, intrinsics: CameraIntrinsics, X_WC: np.ndarray,
                     bin_m: float = 0.002) -> float:
    """The table height: the most populated height bin of the scene (the table fills the view)."""
    p_W, _ = depth_to_world(depth_m, intrinsics, X_WC, stride=4)
    if len(p_W) == 0:
        raise BackprojectionError("no valid depth in the image")
    z = p_W[:, 2]
    lo, hi = np.percentile(z, [1, 99])
    edges = np.arange(lo - bin_m, hi + 2 * bin_m, bin_m)
    counts, edges = np.histogram(z, bins=edges)
    k = int(np.argmax(counts))
    sel = z[(z >= edges[k] - bin_m) & (z <= edges[k + 1] + bin_m)]
    return float(np.median(sel))


# ---- the back-projection ------------------------------------------------------------------------
def _rect_samples(grasp: Grasp, along_half: float, across_half: float, step: float = 1.0) -> np.ndarray:
    """Pixel coordinates (N, 2) on a grid inside the rotated sub-rectangle around the centre."""
    u = grasp.closing_axis
    v = np.array([-u[1], u[0]])
    na = max(int(math.ceil(along_half / step)), 1)
    nc = max(int(math.ceil(across_half / step)), 1)
    a = np.linspace(-along_half, along_half, 2 * na + 1)
    c = np.linspace(-across_half, across_half, 2 * nc + 1)
    A, C = np.meshgrid(a, c, indexing="ij")
    return np.asarray(grasp.center_px) + A.reshape(-1, 1) * u + C.reshape(-1, 1) * v


def _lookup(hmap: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Nearest-pixel lookup of a height map at pixel coordinates (N, 2); NaN outside the image."""
    h, w = hmap.shape
    ui = np.rint(uv[:, 0]).astype(int)
    vi = np.rint(uv[:, 1]).astype(int)
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    out = np.full(len(uv), np.nan)
    out[inside] = hmap[vi[inside], ui[inside]]
    return out


def _local_heights(depth_m: np.ndarray, intrinsics: CameraIntrinsics, X_WC: np.ndarray,
                   uv: np.ndarray) -> np.ndarray:
    """World heights of the depth pixels nearest to uv (N, 2) (NaN for holes / outside)."""
    h, w = depth_m.shape
    ui = np.rint(uv[:, 0]).astype(int)
    vi = np.rint(uv[:, 1]).astype(int)
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    z = np.full(len(uv), np.nan)
    if not np.any(inside):
        return z
    d = np.asarray(depth_m, dtype=float)[vi[inside], ui[inside]]
    pix = np.stack([ui[inside], vi[inside]], axis=-1).astype(float)
    p_W = transform_points(X_WC, intrinsics.backproject(pix, d))
    zz = p_W[:, 2]
    zz[~(np.isfinite(d) & (d > 0))] = np.nan
    z[inside] = zz
    return z


def top_down_rotation(closing_W: np.ndarray) -> np.ndarray:
    """R_WG with z_G = -z_W and x_G = the horizontal part of ``closing_W``."""
    x = np.array([closing_W[0], closing_W[1], 0.0], dtype=float)
    n = np.linalg.norm(x)
    if n < 1e-9:
        raise BackprojectionError("the closing axis is vertical in the world")
    x /= n
    z = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def backproject_grasp(grasp: Grasp, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                      X_WC: np.ndarray, table_z: float | None = None,
                      gripper: GripperGeometry = WSG50,
                      params: BackprojectionParams = BackprojectionParams()) -> GraspPose:
    """Image grasp -> top-down ``GraspPose`` (see the module docstring for every choice)."""
    depth_m = as_depth_image(depth_m)
    X_WC = as_pose_matrix(X_WC)
    if table_z is None:
        table_z = estimate_table_z(depth_m, intrinsics, X_WC)
    p = params
    along = max(p.center_along * grasp.opening_px, p.min_region_px)
    across = max(p.center_across * grasp.jaw_px, p.min_region_px)
    z = _local_heights(depth_m, intrinsics, X_WC, _rect_samples(grasp, along, across))
    z = z[np.isfinite(z)]
    if len(z) == 0:
        raise BackprojectionError(f"no valid depth around the grasp centre {grasp.center_px}")
    obj = z[z > table_z + p.min_object_height_m]
    on_object = len(obj) >= max(3, int(0.2 * len(z)))
    surface_z = float(np.median(obj)) if on_object else float(np.median(z))
    height = max(surface_z - table_z, 0.0)

    # Closing axis and opening, on the horizontal plane at the surface height.
    c = np.asarray(grasp.center_px, dtype=float)
    u = grasp.closing_axis
    half = 0.5 * grasp.opening_px
    pts = intersect_horizontal(np.stack([c, c - half * u, c + half * u]), surface_z, intrinsics, X_WC)
    center_W, p_minus, p_plus = pts
    closing = p_plus - p_minus
    rect_opening_m = float(np.linalg.norm(closing[:2]))
    R_WG = top_down_rotation(closing)

    # The object's own extent along the closing axis (a depth scan through the centre).
    extent = None
    if on_object:
        n = max(int(p.scan_factor * half), 2)
        s = np.arange(-n, n + 1, dtype=float)
        zs = _local_heights(depth_m, intrinsics, X_WC, c + s[:, None] * u)
        is_obj = np.isfinite(zs) & (zs > table_z + p.min_object_height_m)
        # Holes count as object so that a missing return does not split the object in two.
        is_obj |= ~np.isfinite(zs)
        i0 = n
        if is_obj[i0]:
            lo = i0
            while lo - 1 >= 0 and is_obj[lo - 1]:
                lo -= 1
            hi = i0
            while hi + 1 < len(s) and is_obj[hi + 1]:
                hi += 1
            ends = intersect_horizontal(np.stack([c + (s[lo] - 0.5) * u, c + (s[hi] + 0.5) * u]),
                                        surface_z, intrinsics, X_WC)
            extent = float(np.linalg.norm((ends[1] - ends[0])[:2]))
    if extent is not None and p.min_part_width_m > 0 and extent < gripper.min_opening_m + p.min_part_width_m:
        raise BackprojectionError(
            f"the part is {1000 * extent:.1f} mm across, under the {1000 * gripper.min_opening_m:.1f} mm "
            f"the closed fingers leave + {1000 * p.min_part_width_m:.0f} mm")

    opening = rect_opening_m * (1.0 + p.opening_margin_frac) + p.opening_margin_m
    if extent is not None:
        opening = max(opening, extent + 2.0 * p.finger_clearance_m)
    opening = float(np.clip(opening, gripper.min_opening_m, gripper.max_opening_m))

    # Grasp height: pad centre below the surface, tips clear of the table. A thin part (a wall,
    # a rim, a handle: narrow along the closing axis) may be sloped below its top edge, where
    # parallel pads would squeeze it out: grasp it just under its top instead.
    z_min = table_z + gripper.tip_depth_m + p.tip_clearance_m
    if on_object and extent is not None and extent < p.thin_extent_m:
        top_z = float(np.percentile(obj, 90))
        z_G = max(top_z - p.thin_grasp_depth_m, z_min)
    else:
        depth_into = min(p.grasp_depth_m, p.max_grasp_fraction * height) if on_object else 0.0
        z_G = max(surface_z - depth_into, z_min)

    # Finger landing: each finger descends on its own footprint (finger thickness along the
    # closing axis, finger width across, at +-opening/2): its tip must stay above whatever the
    # depth image shows there (the table, a bowl's inside, a neighbour).
    if p.finger_landing:
        px_per_m = grasp.opening_px / max(rect_opening_m, 1e-6)
        half_open_px = 0.5 * opening * px_per_m
        ft = 0.5 * gripper.finger_thickness_m * px_per_m
        fw = 0.5 * gripper.finger_width_m * px_per_m
        under = []
        for side in (-1.0, 1.0):
            fc = type(grasp)(tuple(c + side * (half_open_px + ft) * u), grasp.angle_deg,
                             max(2 * ft, 1.0), max(2 * fw, 1.0))
            zf = _local_heights(depth_m, intrinsics, X_WC, _rect_samples(fc, ft, fw))
            zf = zf[np.isfinite(zf)]
            if len(zf):
                under.append(float(np.percentile(zf, 95)))
        if under:
            landing_z = max(under)
            tip_z = landing_z + p.tip_clearance_m
            if tip_z + gripper.tip_depth_m > z_G and p.min_pad_overlap_m > 0:
                # Lifted: is anything left between the pads? A finger that must land on something
                # as high as what lies between them closes above the object (a finger on the
                # household glasses' folded temple or the banana's end: 7 of the detector's 600
                # pick trials, all misses before this check and lifts with the next candidate).
                z_between = _local_heights(depth_m, intrinsics, X_WC,
                                           _rect_samples(grasp, half_open_px, fw))
                z_between = z_between[np.isfinite(z_between)]
                top_between = float(np.percentile(z_between, 99)) if len(z_between) else table_z
                if tip_z > top_between - p.min_pad_overlap_m:
                    raise BackprojectionError(
                        f"a finger would land {1000 * (landing_z - table_z):.1f} mm above the "
                        f"table, its tip above the {1000 * (top_between - table_z):.1f} mm the "
                        f"pads should squeeze")
            z_G = max(z_G, tip_z + gripper.tip_depth_m)

    X_WG = np.eye(4)
    X_WG[:3, :3] = R_WG
    X_WG[:3, 3] = [center_W[0], center_W[1], z_G]
    return GraspPose(X_WG, opening, surface_z, float(table_z), height, grasp, on_object, extent)


# ---- the inverse: a pose -> its image rectangle -------------------------------------------------
def project_grasp_pose(X_WG: np.ndarray, opening_m: float, jaw_m: float,
                       intrinsics: CameraIntrinsics, X_WC: np.ndarray,
                       surface_z: float | None = None, **grasp_kwargs) -> Grasp:
    """The image rectangle of a top-down grasp: centre, closing axis and opening at ``surface_z``
    (default: the grasp frame's own height), jaw = ``jaw_m`` across."""
    X_WG = as_pose_matrix(X_WG)
    X_WC = as_pose_matrix(X_WC)
    c = X_WG[:3, 3].copy()
    if surface_z is not None:
        c[2] = surface_z
    x, y = X_WG[:3, 0], X_WG[:3, 1]
    p_W = np.stack([c, c - 0.5 * opening_m * x, c + 0.5 * opening_m * x,
                    c - 0.5 * jaw_m * y, c + 0.5 * jaw_m * y])
    uv = intrinsics.project(transform_points(invert_pose(X_WC), p_W))
    edge = uv[2] - uv[1]
    angle = math.degrees(math.atan2(edge[1], edge[0]))
    return Grasp(tuple(uv[0]), angle, float(np.hypot(*edge)), float(np.hypot(*(uv[4] - uv[3]))),
                 **grasp_kwargs)
