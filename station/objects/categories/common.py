"""Shared pieces of the category generators: the seeded stream, colours, parts, the checks.

A builder takes a numpy Generator and returns a :class:`Built`: convex parts with z = 0 the table
plane in the modelled resting pose (as in station.objects.household), the parameters it drew, an
effective density and a colour. :func:`build_instance` unions the parts, sets the mass, moves O to
the centre of mass and checks the result; a draw that fails a check is redrawn from the same
stream (so an instance is still a pure function of (category, index, seed)).
"""
from __future__ import annotations

import colorsys
import dataclasses
import zlib
from dataclasses import dataclass
from typing import Callable

import numpy as np
import trimesh

from station.objects.meshes import box_between, circle_xy, convex_hull_of, finish_spec, union_of
from station.objects.spec import ObjectSpec

MAX_EXTENT_M = 0.23          # longest side: the workspace square is 0.32 m
MAX_FOOTPRINT_DIAG_M = 0.30  # the footprint fits the square at any yaw
GRASP_MAX_M = 0.09           # some dimension a 110 mm opening closes on, with margin
MAX_ATTEMPTS = 25


@dataclass
class Built:
    parts: list                       # convex trimesh parts, z = 0 the table
    params: dict                      # what was drawn (metres, degrees, names)
    density: float                    # effective kg/m^3 over the visual (union) volume
    rgba: tuple
    split: bool = True                # cut long collision pieces (meshes.split_convex_pieces)
    mass_kg: float | None = None      # overrides density * volume (mixed materials)
    stable_check: bool = True         # a ball has no support polygon
    stable_margin: float = 0.002      # the centre of mass this far inside the support polygon
    mass_extra_kg: float = 0.0        # mass not in the mesh (lenses), added to density * volume
    rim_graspable: bool = False       # a thin wall or rim to close on, whatever the overall size
    grasp_max_m: float = GRASP_MAX_M  # some dimension at most this (real_scale: nearer the opening)


def category_rng(category: str, index: int, seed: int) -> np.random.Generator:
    """The stream of instance ``index`` of ``category`` for dataset ``seed`` (independent of the
    other categories and indices: keyed by a CRC of the name, not its position in the list)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(index),
                                  zlib.crc32(category.encode()), 0x636174])


def hsv_rgba(rng, h=(0.0, 1.0), s=(0.35, 0.9), v=(0.45, 0.95)) -> tuple:
    """A seeded colour (hue wraps around 1)."""
    hue = rng.uniform(*h) % 1.0
    rgb = colorsys.hsv_to_rgb(hue, rng.uniform(*s), rng.uniform(*v))
    return tuple(float(c) for c in rgb) + (1.0,)


def pick(rng, options, p=None):
    """One of ``options`` (a plain Python value, so params stay JSON-ready)."""
    i = int(rng.choice(len(options), p=p))
    return options[i]


def flat_phase(n: int) -> float:
    """Phase of an ``n``-gon (meshes.circle_xy) whose lowest side is flat and horizontal."""
    step = 2 * np.pi / n
    return float((-np.pi / 2 + np.pi / n) % step)


def prism_x(r, x0, x1, n, y=0.0, z=0.0, sy=1.0, phase=None):
    """Prism along x with an n-gon section (radius r, y scaled by sy), flat side down by default."""
    ph = flat_phase(n) if phase is None else phase
    yz = circle_xy(r, n, ph)
    return convex_hull_of([[x, y + sy * a, z + b] for x in (x0, x1) for a, b in yz])


def frustum_x(r0, r1, x0, x1, n, y=0.0, z=0.0, sy=1.0, n1=None, phase=None):
    """Convex hull of an n-gon of radius r0 at x0 and an n1-gon of radius r1 at x1 (flat down)."""
    n1 = n if n1 is None else n1
    p0 = flat_phase(n) if phase is None else phase
    p1 = flat_phase(n1) if phase is None else phase
    pts = [[x0, y + sy * a, z + b] for a, b in circle_xy(r0, n, p0)]
    pts += [[x1, y + sy * a, z + b] for a, b in circle_xy(r1, n1, p1)]
    return convex_hull_of(pts)


def frustum_z(r0, r1, z0, z1, n=24, sy=1.0, centre=(0.0, 0.0)):
    """Convex hull of two horizontal n-gons (radius r0 at z0, r1 at z1), y scaled by sy."""
    cx, cy = centre
    pts = [[cx + a, cy + sy * b, z0] for a, b in circle_xy(r0, n)]
    pts += [[cx + a, cy + sy * b, z1] for a, b in circle_xy(r1, n)]
    return convex_hull_of(pts)


def cylinder_y(r, y0, y1, x=0.0, z=0.0, n=16):
    """Prism with an n-gon section of radius r along y from y0 to y1, axis through (x, z)."""
    xz = circle_xy(r, n)
    return convex_hull_of([[x + a, y, z + b] for y in (y0, y1) for a, b in xz])


def superellipse(a, b, p, n, phase=0.0):
    """``n`` points of |x/a|^p + |y/b|^p = 1 (p = 2 an ellipse, larger: a rounded rectangle), the
    first at angle ``phase``."""
    t = phase + np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    return np.stack([a * np.sign(c) * np.abs(c) ** (2 / p), b * np.sign(s) * np.abs(s) ** (2 / p)],
                    axis=1)


def band_pieces(outer_xy, inner_xy, z0, z1, centre=(0.0, 0.0)):
    """Hulls of the quads between two closed loops of equal length (a rim), extruded z0..z1."""
    cx, cy = centre
    out = []
    n = len(outer_xy)
    for i in range(n):
        j = (i + 1) % n
        pts = [[cx + q[0], cy + q[1], z] for q in (outer_xy[i], outer_xy[j], inner_xy[i], inner_xy[j])
               for z in (z0, z1)]
        out.append(convex_hull_of(pts))
    return out


def top_surface_z(hull: trimesh.Trimesh, x: float, y: float) -> float:
    """Height of the upper surface of a convex hull above (x, y)."""
    nrm = np.asarray(hull.face_normals)
    d = np.einsum("ij,ij->i", nrm, np.asarray(hull.triangles_center))
    up = nrm[:, 2] > 1e-6
    return float(np.min((d[up] - nrm[up, 0] * x - nrm[up, 1] * y) / nrm[up, 2]))


def parts_volume(parts) -> float:
    return float(sum(abs(p.volume) for p in parts))


def chamfered_box(L, W, z0, z1, ch):
    """Box [-L/2, L/2] x [-W/2, W/2] x [z0, z1] with its edges chamfered by ``ch``."""
    if ch <= 0:
        return box_between([-L / 2, -W / 2, z0], [L / 2, W / 2, z1])
    e = np.array([L / 2, W / 2, (z1 - z0) / 2])
    zc = (z0 + z1) / 2
    pts = []
    for ax in range(3):
        k = e.copy()
        k[[i for i in range(3) if i != ax]] -= ch
        pts += [[sx * k[0], sy * k[1], zc + sz * k[2]]
                for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    return convex_hull_of(pts)


def can_bands(r, H, bead, rim_h, ribs):
    """A food can's bands (z0, z1, radius) from the bottom: rim, body (``ribs`` beads between), rim;
    the rims ``bead`` over the body radius ``r``."""
    bands = [(0.0, rim_h, r + bead)]
    z = rim_h
    for k in range(ribs):
        zr = rim_h + (H - 2 * rim_h) * (k + 1) / (ribs + 1)
        bands += [(z, zr - 0.001, r), (zr - 0.001, zr + 0.001, r + 0.0007)]   # 2 mm rib, 0.7 mm out
        z = zr + 0.001
    return bands + [(z, H - rim_h, r), (H - rim_h, H, r + bead)]


# ---------------------------------------------------------------------------------------------
def support_contains_com(spec: ObjectSpec, margin: float = 0.002, tol: float = 1e-3) -> bool:
    """Whether the centre of mass (O) projects at least ``margin`` inside the convex polygon of the
    mesh points touching the table (within ``tol`` of its lowest point)."""
    from scipy.spatial import ConvexHull

    v = np.asarray(spec.visual_mesh.vertices)
    touching = v[v[:, 2] < spec.bottom_z + tol][:, :2]
    if len(touching) < 3:
        return False
    try:
        eq = ConvexHull(touching).equations         # a x + b y + c <= 0 inside, (a, b) unit
    except Exception:                               # collinear: a line contact
        return False
    return bool(np.all(eq[:, 2] <= -margin))


def problems(spec: ObjectSpec, mass_range, stable_check: bool = True,
             stable_margin: float = 0.002, rim_graspable: bool = False,
             grasp_max_m: float = GRASP_MAX_M) -> list[str]:
    """Why ``spec`` is not a valid table object (empty: valid)."""
    out = []
    v = spec.visual_mesh
    if not (v.is_watertight and v.is_winding_consistent):
        out.append("visual mesh not watertight")
    if not v.volume > 5e-7:
        out.append(f"volume {v.volume:.2e} m^3")
    if any(not p.volume > 0 for p in spec.collision_pieces):   # hulls by construction
        out.append("empty collision piece")
    ext = spec.extents
    if ext.max() > MAX_EXTENT_M or float(np.hypot(ext[0], ext[1])) > MAX_FOOTPRINT_DIAG_M:
        out.append(f"too large {np.round(ext, 3)}")
    if ext.min() > grasp_max_m and min(ext[0], ext[1]) > grasp_max_m and not rim_graspable:
        out.append(f"nothing graspable {np.round(ext, 3)}")
    lo, hi = mass_range
    if not lo <= spec.mass_kg <= hi:
        out.append(f"mass {spec.mass_kg:.3f} kg outside {mass_range}")
    density = spec.mass_kg / v.volume if v.volume > 0 else np.inf
    if not 20.0 <= density <= 8500.0:
        out.append(f"density {density:.0f} kg/m^3")
    if stable_check and not support_contains_com(spec, stable_margin):
        out.append("centre of mass outside the support polygon")
    return out


def _json_ready(x):
    if isinstance(x, dict):
        return {str(k): _json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_json_ready(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return round(float(x), 5)
    return x


def build_instance(category: str, index: int, seed: int, object_id: int,
                   builder: Callable[[np.random.Generator], Built], mass_range) -> ObjectSpec:
    """Draw, build and check instance ``index`` of ``category`` (redraws on a failed check)."""
    rng = category_rng(category, index, seed)
    why: list[str] = []
    for attempt in range(MAX_ATTEMPTS):
        b = builder(rng)
        try:
            vis = union_of(b.parts)
        except Exception as e:                          # pragma: no cover - defensive
            why = [f"union failed: {e}"]
            continue
        if not vis.is_watertight or vis.volume <= 0:
            why = ["union not watertight"]
            continue
        lo, hi = mass_range
        mass = b.mass_kg if b.mass_kg is not None else b.density * float(vis.volume)
        mass += b.mass_extra_kg
        mass = float(np.clip(mass, lo, hi))
        params = _json_ready(b.params)
        name = f"category/{category}/{index:04d}"
        notes = (f"generator=category/{category}", f"index={index}", f"seed={seed}",
                 f"attempts={attempt + 1}") + tuple(f"{k}={v}" for k, v in params.items())
        spec = finish_spec(name, object_id, b.parts, mass, b.rgba, f"category/{category}",
                           notes=notes, visual=vis, split=b.split)
        why = problems(spec, mass_range, b.stable_check, b.stable_margin, b.rim_graspable,
                       b.grasp_max_m)
        if why:
            continue
        gen = {"generator": f"category/{category}", "category": category, "index": int(index),
               "seed": int(seed), "attempts": attempt + 1, "params": params}
        return dataclasses.replace(spec, generator=gen)
    raise RuntimeError(f"category {category} instance {index} (seed {seed}): no valid object in "
                       f"{MAX_ATTEMPTS} draws; last: {'; '.join(why)}")
