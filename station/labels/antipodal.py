"""Antipodal grasps on known geometry: the scene's sampled point cloud, proposals and the grasp check.

Pure numpy / trimesh (no Drake). ``AntipodalScene`` holds a settled scene:

1. Each object's surface is sampled (area-weighted, seeded) in the world frame; every object's
   samples together form the scene's obstacle cloud.
2. ``propose``: antipodal pairs from a surface point ``p`` with a roughly horizontal outward normal
   ``n``; the closing axis ``x_G`` is ``-n`` projected on the horizontal plane (so the closing axis
   is horizontal and the approach is top-down, ``z_G = -z_W``, from the camera side); a ray from
   ``p`` along ``x_G`` gives the opposite surface point ``q``.
   Grasp depth: the pad centre goes to the height of the sampled contact, clipped so the tips stay
   ``tip_clearance_m`` above the table and the pad centre is at least ``pad_below_top_m`` below
   the object's top (so the pads cover the object; for objects lower than that, the tips go as low
   as allowed).
3. ``evaluate``: the grasp against the real gripper geometry (planning/gripper.py) in the grasp
   frame G, returning a ``LabelReason``:
   * closing: the object's points inside the finger band between the open fingers decide where the
     pads touch (first contact from each side); no other object may lie between the fingers;
   * antipodal: the mean surface normal of each contact patch must lie inside the friction cone
     (``mu``) of the closing direction, on both sides;
   * contact height: each patch centred at least ``min_contact_above_tip_m`` above the finger tips
     (else ``tip_contact``); below ``sure_contact_above_tip_m`` the grasp is ``marginal``, which
     labels it neither way;
   * width: the contact width plus the approach margin must fit the stroke;
   * collision: the swept volume of the descent (each finger box at the pre-grasp opening and the
     palm box, extended backwards along ``-z_G``) must be free of every object's points, and the
     finger tips must stay ``tip_clearance_m`` above the table.

station/labels/labelling.py turns these into positives and negatives per object.
"""

from __future__ import annotations

import math

import numpy as np

from planning.gripper import GripperGeometry
from station.labels.geometry import (
    box_corners,
    finger_boxes_G,
    grasp_frame,
    palm_box_G,
    sample_surface,
)
from station.labels.label_types import LabellerParams, LabelReason


class AntipodalScene:
    """The sampled scene ``objects`` = [(spec, X_WO 4x4), ...] and the antipodal grasp check on it.

    ``spec`` needs ``visual_mesh`` (trimesh in the object frame); objects are addressed by their
    index ``k`` in ``objects``. ``rng`` draws the surface samples (and nothing else).
    """

    def __init__(self, objects, gripper: GripperGeometry, table_z: float, params: LabellerParams,
                 rng: np.random.Generator):
        self.gripper, self.table_z, self.params = gripper, float(table_z), params
        self.specs, self.meshes, self.coms = [], [], []
        pts, nrm, own = [], [], []
        for k, (spec, X_WO) in enumerate(objects):
            mesh = spec.visual_mesh.copy()
            mesh.apply_transform(np.asarray(X_WO, dtype=float))
            n = int(np.clip(mesh.area / params.sample_spacing_m ** 2, 500, params.max_samples_per_object))
            p, nn = sample_surface(mesh, n, rng)
            pts.append(p)
            nrm.append(nn)
            own.append(np.full(len(p), k))
            self.specs.append(spec)
            self.meshes.append(mesh)
            try:
                com = np.asarray(mesh.center_mass, dtype=float) if mesh.is_watertight else mesh.centroid
            except Exception:  # noqa: BLE001 - degenerate meshes: fall back to the centroid
                com = mesh.centroid
            self.coms.append(com)
        self.points = np.concatenate(pts) if pts else np.zeros((0, 3))
        self.normals = np.concatenate(nrm) if nrm else np.zeros((0, 3))
        self.owner = np.concatenate(own) if own else np.zeros(0, dtype=int)
        self.cos_mu = math.cos(math.atan(params.mu))
        self._local: dict = {}
        self._local_xyz: dict = {}
        self._own_pts: dict = {}
        g = gripper
        self.reach_m = math.hypot(g.palm_size_m[0] / 2, g.palm_size_m[1] / 2) + 0.02

    # -- the check of one grasp ----------------------------------------------------------------
    def evaluate(self, k: int, X_WG: np.ndarray, pre_open: float,
                 graze_m: float = 0.0) -> tuple[LabelReason, dict]:
        """Check grasp frame X_WG with fingers descending at ``pre_open`` on object ``k``.

        Returns (reason, info); info has xl, xr (contact x in G), the contact width, the alignment
        cosines and the quality. ``graze_m`` narrows the descending fingers and palm by that much
        on each side (x and y in G) for the collision test: what only grazes them is not a collision.
        """
        g, p = self.gripper, self.params
        R, o = X_WG[:3, :3], X_WG[:3, 3]
        info: dict = {}
        # table: the lowest corner of the finger boxes (pre-grasp and closed) above the table
        corners = np.concatenate([box_corners(*b) for b in finger_boxes_G(pre_open, g)]
                                 + [box_corners(*palm_box_G(g))])
        if np.min(corners @ R.T[:, 2] + o[2]) < self.table_z + p.tip_clearance_m - 1e-9:
            return LabelReason.TABLE, info
        pts, nrm, owner = self.local(k)
        infl = 0.5 * p.sample_spacing_m
        hw = g.finger_width_m / 2
        px, py, _ = g.palm_size_m
        if R[2, 2] < -0.999:
            # top-down (z_G = -z_W): the swept columns are vertical, only points inside the
            # gripper's xy footprint can matter
            r = math.hypot(max(px / 2, pre_open / 2 + g.finger_thickness_m), max(py / 2, hw)) + 2 * infl
            # ... and only points that can lie above the finger tips (z_G < tip, allowing for the
            # approach's tilt of up to 2.6 degrees within the radius r): those lower touch nothing
            c = -float(R[2, 2])
            reach_z = (g.tip_depth_m + infl + math.sqrt(max(0.0, 1.0 - c * c)) * r) / c
            near = self._near(k, o, r, o[2] - reach_z - 1e-6)
        else:
            near = np.arange(len(pts))
        P = (pts[near] - o) @ R
        own = owner[near]
        x, y, z = P[:, 0], P[:, 1], P[:, 2]
        # descent swept volumes: finger boxes and palm, extended backwards along -z_G
        h = pre_open / 2
        e = infl - graze_m
        in_y = np.abs(y) < hw + e
        above_tip = z < g.tip_depth_m + infl
        fingers = in_y & above_tip & (((x > h - e) & (x < h + g.finger_thickness_m + e))
                                      | ((x < -h + e) & (x > -h - g.finger_thickness_m - e)))
        palm = (np.abs(x) < px / 2 + e) & (np.abs(y) < py / 2 + e) & (z < g.palm_face_z_m + infl)
        if np.any(fingers | palm):
            return LabelReason.COLLISION, info
        band = (np.abs(y) < hw) & (z > g.palm_face_z_m) & (z < g.tip_depth_m) & (np.abs(x) < h)
        if np.any(band & (own != k)):
            return LabelReason.TWO_OBJECTS, info
        mine = band & (own == k)
        if not np.any(mine):
            return LabelReason.OFF_OBJECT, info
        xm = x[mine]
        xr, xl = float(xm.max()), float(xm.min())
        width = xr - xl
        info.update(xl=xl, xr=xr, width=width)
        if width < g.min_opening_m + p.min_width_m:      # the closed fingers' gap, then the margin
            return LabelReason.TOO_THIN, info
        if p.pre_opening_m(width, g.max_opening_m) is None:
            return LabelReason.TOO_WIDE, info
        Nm = nrm[near][mine] @ R
        zm = z[mine]
        pr, pl = xm > xr - p.patch_tolerance_m, xm < xl + p.patch_tolerance_m
        # the contacts must sit on the pads, not at the very finger tips
        contact_above_tip_m = g.tip_depth_m - max(zm[pr].mean(), zm[pl].mean())
        if contact_above_tip_m < p.min_contact_above_tip_m:
            return LabelReason.TIP_CONTACT, info
        nr = Nm[pr].mean(axis=0)
        nl = Nm[pl].mean(axis=0)
        cr = float(nr[0] / max(np.linalg.norm(nr), 1e-12))
        cl = float(-nl[0] / max(np.linalg.norm(nl), 1e-12))
        info.update(cos_r=cr, cos_l=cl)
        if min(cr, cl) < self.cos_mu:
            return LabelReason.NOT_ANTIPODAL, info
        if contact_above_tip_m < p.sure_contact_above_tip_m:
            # A patch centred within 1.5 mm of a tip: the household scissors' narrow grasps across
            # both blades (the lower blade floats 0.5 mm above the tips) lifted 17 of 25 with the
            # arm. Re-judged on their own samples, this rule marks all 8 that failed and 13 of the
            # 17 that lifted marginal (1 of 55 wide ones); the positives it keeps lifted 56 of 58.
            # Too unsure for a positive, lifts too often for a negative.
            return LabelReason.MARGINAL, info
        # quality: alignment inside the cone, times how close the centre of mass is to the jaw line
        align = (min(cr, cl) - self.cos_mu) / (1 - self.cos_mu)
        com_G = (self.coms[k] - o) @ R
        arm = abs(com_G[1])
        info["quality"] = float((0.3 + 0.7 * align) * math.exp(-arm / 0.04))
        return LabelReason.OK, info

    def local(self, k: int):
        """Scene points that can matter for grasps on object k (cached)."""
        if k not in self._local:
            own = self.owner == k
            c = self.points[own, :2].mean(axis=0)
            r = float(np.sqrt(((self.points[own, :2] - c) ** 2).sum(axis=1).max()))
            reach = r + self.reach_m + self.gripper.max_opening_m / 2 + 0.01
            m = ((self.points[:, :2] - c) ** 2).sum(axis=1) < reach ** 2
            self._local[k] = (self.points[m], self.normals[m], self.owner[m])
            self._local_xyz[k] = tuple(self.points[m, i].copy() for i in range(3))
        return self._local[k]

    def _near(self, k: int, o: np.ndarray, r: float, z_min: float) -> np.ndarray:
        """Ascending indices of ``local(k)``'s points closer than ``r`` to ``o`` in xy and not
        below ``z_min``.

        On contiguous copies of x, y and z: the scan over a strided (N, 3) slice was 56 % of the
        labeller's time (up to 9,000 points per object); this one is 7x faster. The points it
        leaves out cannot touch the gripper, so every check gives the same answer."""
        x, y, z = self._local_xyz[k]
        dx, dy = x - o[0], y - o[1]
        return np.flatnonzero((dx * dx + dy * dy < r * r) & (z >= z_min))

    def _object_points(self, k: int) -> np.ndarray:
        """Object k's own surface samples (cached)."""
        if k not in self._own_pts:
            self._own_pts[k] = self.points[self.owner == k]
        return self._own_pts[k]

    def band_extent(self, k: int, X_WG: np.ndarray) -> tuple[float, float] | None:
        """(min, max) x_G of object k's points in the finger band within the stroke, or None."""
        g = self.gripper
        R, o = X_WG[:3, :3], X_WG[:3, 3]
        P = (self._object_points(k) - o) @ R
        m = ((np.abs(P[:, 1]) < g.finger_width_m / 2) & (P[:, 2] > g.palm_face_z_m)
             & (P[:, 2] < g.tip_depth_m) & (np.abs(P[:, 0]) < g.max_opening_m))
        if not np.any(m):
            return None
        return float(P[m, 0].min()), float(P[m, 0].max())

    # -- proposals -----------------------------------------------------------------------------
    def eligible(self, k: int) -> np.ndarray:
        """Indices of object k's samples that may start a proposal: normals near-horizontal."""
        idx = np.flatnonzero(self.owner == k)
        tilt_ok = np.abs(self.normals[idx, 2]) < math.sin(math.radians(self.params.max_normal_tilt_deg))
        return idx[tilt_ok]

    def closing_axes(self, samples: np.ndarray) -> np.ndarray:
        """Unit closing axes (N, 3) of proposals from ``samples``: their inward normals, horizontal."""
        d = -self.normals[samples].copy()
        d[:, 2] = 0.0
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return d

    def propose(self, k: int, rng: np.random.Generator, samples: np.ndarray | None = None):
        """Antipodal proposals for object ``k``: (X_WG, pre_open, ray width) tuples.

        From ``proposals_per_object`` of its ``eligible`` samples drawn with ``rng``, or from the
        given ``samples`` (indices into the scene's points)."""
        p, g = self.params, self.gripper
        idx = self.eligible(k)
        if samples is not None:
            pick = np.asarray(samples, dtype=int)
        elif len(idx):
            pick = rng.choice(idx, size=min(p.proposals_per_object, len(idx)), replace=False)
        else:
            pick = idx
        if len(pick) == 0:
            return []
        pts = self.points[pick]
        d = self.closing_axes(pick)
        jit = np.radians(rng.uniform(-p.yaw_jitter_deg, p.yaw_jitter_deg, len(d)))
        c, s = np.cos(jit), np.sin(jit)
        d = np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], np.zeros(len(d))])
        mesh = self.meshes[k]
        origins = pts + 1e-4 * d
        with np.errstate(divide="ignore", invalid="ignore"):
            loc, ray_i, _ = mesh.ray.intersects_location(origins, d, multiple_hits=False)
        hit = np.full(len(d), np.nan)
        if len(ray_i):
            hit[ray_i] = np.einsum("ij,ij->i", loc - pts[ray_i], d[ray_i])
        out = []
        z_lo = self.table_z + p.tip_clearance_m + g.tip_depth_m + 1e-4
        for i in range(len(d)):
            w = hit[i]
            if not np.isfinite(w) or w <= 0:
                continue
            centre = pts[i] + d[i] * (w / 2)
            # grasp depth: pads at the sampled contact's height, tips above the table, pads
            # at least pad_below_top_m below the object's top
            z_top = self._top_near(k, centre[:2], d[i])
            zc = float(np.clip(pts[i][2], z_lo, max(z_lo, z_top - p.pad_below_top_m)))
            centre[2] = zc
            X = grasp_frame(centre, d[i])
            pre = min(w + 2 * p.approach_margin_m, g.max_opening_m)
            out.append((X, pre, float(w)))
        return out

    def _top_near(self, k: int, xy: np.ndarray, d: np.ndarray) -> float:
        """Highest point of object k inside the finger band around the closing line through xy."""
        P = self._object_points(k)
        rel = P[:, :2] - xy
        across = np.abs(rel[:, 0] * -d[1] + rel[:, 1] * d[0])
        along = np.abs(rel @ d[:2])
        m = (across < self.gripper.finger_width_m / 2) & (along < self.gripper.max_opening_m / 2)
        return float(P[m, 2].max()) if np.any(m) else float(P[:, 2].max())


