"""Everyday categories: banana, glasses, ball, computer mouse, box (z = 0 the table)."""
from __future__ import annotations

import numpy as np

from station.objects.categories.common import (
    Built,
    band_pieces,
    chamfered_box,
    cylinder_y,
    flat_phase,
    hsv_rgba,
    pick,
    superellipse,
    top_surface_z,
)
from station.objects.meshes import (
    box_between,
    convex_hull_of,
    ellipsoid_points,
    tube_pieces,
)


def banana(rng) -> Built:
    """A curved tapered tube on its side (flat-bottomed sections, so it rests on a curve) + stem."""
    L = rng.uniform(0.13, 0.20)                  # chord
    span = np.radians(rng.uniform(50.0, 85.0))   # bend
    R = L / (2 * np.sin(span / 2))
    rmax = rng.uniform(0.015, 0.021)
    p = rng.uniform(0.45, 0.8)                   # taper exponent (smaller: fuller ends)
    tip_r, stem_r = rng.uniform(0.003, 0.005), rng.uniform(0.004, 0.006)
    sides = pick(rng, [5, 6, 12])                # ridged or round
    n = 18
    s = np.linspace(0.0, 1.0, n + 1)
    ang = -span / 2 + span * s
    rad = tip_r + (rmax - tip_r) * np.sin(np.pi * s) ** p
    rad[-1] = stem_r
    ph = flat_phase(sides)
    centres = np.stack([R * np.sin(ang), R * np.cos(ang) - R, rad * np.cos(np.pi / sides)], axis=1)
    parts = tube_pieces(centres, rad, n_sides=sides, up_hint=(0, 0, 1), phase=ph)
    d = centres[-1] - centres[-2]
    d[2] = 0.0
    d /= np.linalg.norm(d)
    stem_len = rng.uniform(0.015, 0.03)
    sr = rng.uniform(0.7, 0.8) * stem_r * np.cos(np.pi / sides)
    parts += tube_pieces([centres[-1], centres[-1] + stem_len * d], [sr, 0.9 * sr], n_sides=8)
    green = rng.random() < 0.2
    rgba = (hsv_rgba(rng, h=(0.18, 0.25), s=(0.6, 0.9), v=(0.55, 0.85)) if green
            else hsv_rgba(rng, h=(0.11, 0.16), s=(0.6, 0.9), v=(0.75, 0.97)))
    params = dict(chord=L, bend_deg=float(np.degrees(span)), max_radius=rmax, taper=p,
                  sides=sides, stem_length=stem_len, ripe=not green)
    return Built(parts, params, density=rng.uniform(900.0, 1000.0), rgba=rgba)


def glasses(rng) -> Built:
    """Glasses lying flat, temples folded: two superelliptic rims (round .. rectangular), a
    bridge, hinges and two temples across the back of the rims. Lens mass added to the frame's."""
    a = rng.uniform(0.02, 0.03)                  # lens half width
    b = min(rng.uniform(0.014, 0.024), 1.05 * a)
    pexp = rng.uniform(2.0, 4.0)                 # 2: oval, 4: rectangular
    w = rng.uniform(0.0025, 0.006)               # rim width
    T = rng.uniform(0.004, 0.008)                # rim thickness (z)
    g = rng.uniform(0.014, 0.022)                # bridge gap
    cx = a + g / 2
    outer = superellipse(a, b, pexp, 24)
    inner = superellipse(a - w, b - w, pexp, 24)
    parts = []
    for sgn in (-1, 1):
        parts += band_pieces(outer, inner, 0.0, T, centre=(sgn * cx, 0.0))
    by0 = rng.uniform(0.2, 0.5) * b
    arch = rng.uniform(0.002, 0.005)
    br = rng.uniform(0.0016, min(0.0026, T / 2))
    bx = np.linspace(-(g / 2 + 0.002), g / 2 + 0.002, 4)
    by = by0 + arch * np.cos(np.pi * bx / (bx[-1] - bx[0]))
    parts += tube_pieces(np.stack([bx, by, np.full_like(bx, T / 2)], axis=1), br, n_sides=8)
    xo = cx + a
    hy0 = rng.uniform(0.0, 0.3) * b
    hy1 = hy0 + rng.uniform(0.006, 0.01)
    tw, tt = rng.uniform(0.003, 0.005), rng.uniform(0.002, 0.0035)
    temple_len = rng.uniform(0.12, 0.15)
    fold = min(temple_len - 0.02, 2 * xo - rng.uniform(0.008, 0.03))
    ty0 = hy0 + 0.001
    for sgn in (-1, 1):
        parts.append(box_between([min(sgn * (xo - 0.004), sgn * (xo + 0.004)), hy0, 0.0],
                                 [max(sgn * (xo - 0.004), sgn * (xo + 0.004)), hy1, T]))
    for k, sgn in enumerate((-1, 1)):
        z0 = T - 0.001 + k * (tt - 0.0005)
        x_from, x_to = sgn * (xo + 0.002), sgn * (xo + 0.002 - fold)
        parts.append(box_between([min(x_from, x_to), ty0, z0], [max(x_from, x_to), ty0 + tw, z0 + tt]))
        parts.append(box_between([min(sgn * (xo - 0.003), sgn * (xo + 0.003)), hy0 + 0.0005, 0.0],
                                 [max(sgn * (xo - 0.003), sgn * (xo + 0.003)), ty0 + tw + 0.001,
                                  z0 + tt]))
    lens = rng.uniform(0.002, 0.009)             # each
    params = dict(lens_width=2 * a, lens_height=2 * b, lens_shape=pexp, rim_width=w, rim_thickness=T,
                  bridge=g, temple_length=temple_len, lens_mass=lens)
    return Built(parts, params, density=rng.uniform(1100.0, 1350.0),
                 rgba=hsv_rgba(rng, s=(0.1, 0.8), v=(0.08, 0.7)), mass_extra_kg=2 * lens)


_BALLS = {  # kind: (radius range m, effective density range kg/m^3)
    "tennis": ((0.032, 0.0345), (330.0, 390.0)),
    "rubber": ((0.02, 0.035), (900.0, 1100.0)),
    "golf": ((0.0212, 0.0216), (1100.0, 1150.0)),
    "foam": ((0.028, 0.04), (100.0, 250.0)),
    "plastic": ((0.03, 0.044), (60.0, 150.0)),
    "baseball": ((0.036, 0.0375), (660.0, 720.0)),
}


def ball(rng) -> Built:
    """A sphere: tennis, rubber, golf, foam, hollow plastic or baseball sizes and densities."""
    kind = pick(rng, list(_BALLS), p=[0.25, 0.2, 0.1, 0.15, 0.15, 0.15])
    (r0, r1), (d0, d1) = _BALLS[kind]
    r = rng.uniform(r0, r1)
    rgba = {"tennis": lambda: hsv_rgba(rng, h=(0.17, 0.22), s=(0.6, 0.85), v=(0.8, 0.95)),
            "golf": lambda: hsv_rgba(rng, s=(0.0, 0.05), v=(0.9, 0.98)),
            "baseball": lambda: hsv_rgba(rng, h=(0.08, 0.12), s=(0.03, 0.12), v=(0.85, 0.95))}
    colour = rgba.get(kind, lambda: hsv_rgba(rng))()
    parts = [convex_hull_of(ellipsoid_points(r, r, r, 3) + [0, 0, r])]
    return Built(parts, dict(kind=kind, radius=r), density=rng.uniform(d0, d1), rgba=colour,
                 split=False, stable_check=False)


def mouse(rng) -> Built:
    """A computer mouse: half an egg-shaped ellipsoid (hump towards the back, lower front, flat
    sides), optional scroll wheel."""
    L = rng.uniform(0.09, 0.13)
    W = rng.uniform(0.055, 0.075)
    H = rng.uniform(0.03, 0.045)
    shear = rng.uniform(0.1, 0.35)
    squash = rng.uniform(0.2, 0.45)
    side = rng.uniform(0.8, 1.0)
    p = ellipsoid_points(L / 2, W / 2, H, 3)
    p = p[p[:, 2] >= -1e-9]
    p[:, 0] = p[:, 0] - shear * p[:, 2]
    p[:, 2] = np.where(p[:, 0] > 0, p[:, 2] * (1 - squash * 0.8 * p[:, 0] / (L / 2)), p[:, 2])
    p[:, 1] = np.clip(p[:, 1], -side * W / 2, side * W / 2)
    base = p.copy()
    base[:, 2] = 0.0
    body = convex_hull_of(np.vstack([p, base]))
    parts = [body]
    wheel = rng.random() < 0.7
    if wheel:
        rw, ww = rng.uniform(0.005, 0.008), rng.uniform(0.004, 0.007)
        xw = rng.uniform(0.15, 0.35) * L / 2
        zc = top_surface_z(body, xw, 0.0) + rng.uniform(0.0012, 0.0025) - rw
        parts.append(cylinder_y(rw, -ww / 2, ww / 2, x=xw, z=zc, n=16))
    dark = rng.random() < 0.7
    rgba = hsv_rgba(rng, s=(0.0, 0.15), v=(0.08, 0.45)) if dark else hsv_rgba(rng)
    params = dict(length=L, width=W, height=H, hump_shift=shear, front_drop=squash,
                  side_flat=side, wheel=wheel)
    return Built(parts, params, density=rng.uniform(450.0, 900.0), rgba=rgba)


def box(rng) -> Built:
    """A closed box (packaging) on its largest or middle face, chamfered edges, optional lid."""
    d = sorted([rng.uniform(0.05, 0.2), rng.uniform(0.03, 0.09), rng.uniform(0.015, 0.09)],
               reverse=True)
    flat = rng.random() < 0.75
    L, W, H = (d[0], d[1], d[2]) if flat else (d[0], d[2], d[1])
    ch = 0.0 if rng.random() < 0.4 else rng.uniform(0.001, min(0.004, min(W, H) / 4))
    lid = rng.random() < 0.3
    lh = rng.uniform(0.3, 0.5) * H if lid else 0.0
    parts = [chamfered_box(L, W, 0.0, H - lh, ch)]
    if lid:                                      # a lid over the top, a little wider
        o = rng.uniform(0.001, 0.002)
        parts.append(box_between([-L / 2 - o, -W / 2 - o, H - lh], [L / 2 + o, W / 2 + o, H]))
    params = dict(length=L, width=W, height=H, resting="largest face" if flat else "side",
                  chamfer=ch, lid=lid)
    return Built(parts, params, density=rng.uniform(100.0, 700.0), rgba=hsv_rgba(rng))

