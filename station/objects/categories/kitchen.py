"""Kitchen categories: mug, bowl, spoon, can, bottle (z = 0 the table, resting upright)."""
from __future__ import annotations

import numpy as np

from station.objects.categories.common import Built, can_bands, frustum_z, hsv_rgba, pick
from station.objects.meshes import (
    convex_hull_of,
    revolved_shell_pieces,
    transformed,
    tube_pieces,
)


def _dedup(points, eps=1e-6):
    out = [np.asarray(points[0], float)]
    for p in points[1:]:
        p = np.asarray(p, float)
        if np.linalg.norm(p - out[-1]) > eps:
            out.append(p)
    return np.asarray(out)


def mug(rng) -> Built:
    """A mug: open revolved shell (slight taper), solid bottom, ring or D handle."""
    r = rng.uniform(0.035, 0.05)                 # outer radius at the bottom
    H = rng.uniform(0.08, 0.11)
    t = rng.uniform(0.003, 0.006)                # wall
    tb = rng.uniform(0.005, 0.010)               # bottom
    taper = rng.uniform(-0.06, 0.12)             # top radius = r * (1 + taper)
    r_top = r * (1 + taper)
    n = 16 if max(r, r_top) < 0.043 else 20
    zs = np.linspace(0.0, H, 4)
    rr = r + (r_top - r) * zs / H
    outer = [[0.0, 0.0]] + [[rr[i], zs[i]] for i in range(4)]
    inner = [[0.0, tb], [rr[0] - t, tb]] + [[rr[i] - t, zs[i]] for i in range(1, 4)]
    parts = revolved_shell_pieces(outer, inner, n=n, merge_first=True)

    def x_out(z):                                # outer wall radius at height z
        return r + (r_top - r) * z / H

    handle = pick(rng, ["ring", "d"])
    hr = rng.uniform(0.004, 0.007)               # handle section radius (radial)
    sv = rng.uniform(1.0, 1.5)                   # section width / depth (wider along y)
    reach = rng.uniform(0.022, 0.04)             # outer wall -> outer edge of the handle
    hv = rng.uniform(0.5, 0.78) * H              # vertical extent of the centre line
    zc = rng.uniform(0.45, 0.6) * H
    z_top = min(zc + hv / 2, H - hr - 0.004)
    z_bot = max(zc - hv / 2, hr + 0.004)
    zc = (z_top + z_bot) / 2
    x_peak = x_out(zc) + reach - hr              # outermost point of the centre line
    if handle == "ring":
        x0 = x_out(zc) + hr                      # chord of the arc (outside the wall)
        s = x_peak - x0
        c = z_top - z_bot
        rho = (c * c / 4 + s * s) / (2 * s)
        cxa, al = x0 + s - rho, np.arctan2(c / 2, rho - s)
        th = np.linspace(al, -al, 12)
        path = [[x_out(z_top) - t / 2, z_top]]
        path += [[cxa + rho * np.cos(a), zc + rho * np.sin(a)] for a in th]
        path += [[x_out(z_bot) - t / 2, z_bot]]
    else:
        cr = rng.uniform(0.35, 0.5) * min(x_peak - x_out(zc), (z_top - z_bot) / 2)
        q = np.linspace(0, np.pi / 2, 5)
        path = [[x_out(z_top) - t / 2, z_top]]
        path += [[x_peak - cr + cr * np.sin(a), z_top - cr + cr * np.cos(a)] for a in q]
        path += [[x_peak - cr + cr * np.cos(a), z_bot + cr - cr * np.sin(a)] for a in q]
        path += [[x_out(z_bot) - t / 2, z_bot]]
    path = _dedup([[x, 0.0, z] for x, z in path])
    parts += tube_pieces(path, hr, n_sides=10, up_hint=(0, 1, 0), scale_v=sv)
    white = rng.random() < 0.3
    rgba = hsv_rgba(rng, s=(0.0, 0.08), v=(0.85, 0.97)) if white else hsv_rgba(rng)
    params = dict(radius=r, height=H, wall=t, bottom=tb, top_radius=r_top, handle=handle,
                  handle_section=hr, handle_width_ratio=sv, handle_reach=reach,
                  handle_z=(z_bot, z_top))
    return Built(parts, params, density=rng.uniform(1900.0, 2400.0), rgba=rgba, rim_graspable=True)


def bowl(rng) -> Built:
    """A bowl: revolved shell between an elliptic and a conical profile, flat foot, open top."""
    R = rng.uniform(0.05, 0.09)
    H = rng.uniform(0.035, min(0.08, R))
    rb = rng.uniform(0.4, 0.65) * R              # flat foot radius
    w = rng.uniform(0.0, 0.5)                    # 0: elliptic profile, 1: conical
    ceramic = rng.random() < 0.6
    t = rng.uniform(0.003, 0.006) if ceramic else rng.uniform(0.002, 0.0035)
    density = rng.uniform(2000.0, 2450.0) if ceramic else rng.uniform(900.0, 1150.0)
    tf = t + rng.uniform(0.001, 0.003)           # floor
    s = np.linspace(0.0, 1.0, 5)
    phi = s * np.pi / 2
    f = (1 - w) * np.sin(phi) + w * s
    g = (1 - w) * (1 - np.cos(phi)) + w * s
    df = (1 - w) * np.cos(phi) * np.pi / 2 + w
    dg = (1 - w) * np.sin(phi) * np.pi / 2 + w
    prof = np.stack([rb + (R - rb) * f, H * g], axis=1)
    tan = np.stack([(R - rb) * df, H * dg], axis=1)
    nrm = np.stack([tan[:, 1], -tan[:, 0]], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    outer = np.vstack([[0.0, 0.0], prof])
    inner = np.vstack([[0.0, tf], prof - t * nrm])
    inner[1:, 1] = np.maximum(inner[1:, 1], tf)
    inner[-1, 1] = outer[-1, 1]                  # flat rim
    parts = revolved_shell_pieces(outer, inner, n=16 if R < 0.07 else 20, merge_first=True)
    white = ceramic and rng.random() < 0.35
    rgba = hsv_rgba(rng, s=(0.0, 0.1), v=(0.85, 0.97)) if white else hsv_rgba(rng)
    params = dict(rim_radius=R, height=H, foot_radius=rb, conical=w,
                  material="ceramic" if ceramic else "plastic", wall=t, floor=tf)
    return Built(parts, params, density=density, rgba=rgba, rim_graspable=True)


def spoon(rng) -> Built:
    """A spoon: elliptic shallow bowl shell and a flat tapered handle sloping to the table."""
    a = rng.uniform(0.018, 0.036)                # bowl half length
    b = a * rng.uniform(0.55, 0.75)              # bowl half width
    depth = rng.uniform(0.007, 0.014)
    steel = rng.random() < 0.7
    t = rng.uniform(0.0012, 0.0018) if steel else rng.uniform(0.0016, 0.0024)
    total = float(np.clip(rng.uniform(0.12, 0.21), 2 * a + 0.07, 0.22))
    Lh = total - 2 * a
    s = np.linspace(0.0, 1.0, 4)
    phi = s * np.pi / 2
    outer = np.stack([np.sin(phi), depth * (1 - np.cos(phi))], axis=1)
    inner = np.stack([np.sin(phi) * (1 - t / b), depth * (1 - np.cos(phi)) + t], axis=1)
    inner[0, 0] = 0.0
    S = np.diag([a, b, 1.0, 1.0])
    parts = [transformed(p, S) for p in revolved_shell_pieces(outer, inner, n=12)]
    th = rng.uniform(0.0018, 0.003) if steel else rng.uniform(0.0025, 0.0035)
    neck = rng.uniform(0.0035, 0.006)
    hw_end = rng.uniform(0.008, 0.014)
    hx = a - 0.003 + np.array([0.0, 0.25, 0.68, 1.0]) * (Lh + 0.003)
    hz = np.array([depth - 0.0005, depth + rng.uniform(0.0, 0.002), rng.uniform(0.4, 0.6) * depth,
                   th / 2 + 0.0007])
    hw = np.array([neck * 1.1, neck, rng.uniform(0.6, 0.8) * hw_end, hw_end])
    for i in range(len(hx) - 1):
        pts = [[hx[j], sy * hw[j], hz[j] + sz * th / 2] for j in (i, i + 1)
               for sy in (-1, 1) for sz in (-1, 1)]
        parts.append(convex_hull_of(pts))
    end = rng.uniform(0.4, 1.0) * hw_end          # rounded end of the handle
    q = np.linspace(-np.pi / 2, np.pi / 2, 7)
    parts.append(convex_hull_of([[hx[-1] + end * np.cos(u), hw_end * np.sin(u), hz[-1] + sz * th / 2]
                                 for u in q for sz in (-1, 1)]))
    rgba = (hsv_rgba(rng, s=(0.0, 0.06), v=(0.7, 0.85)) if steel else hsv_rgba(rng))
    density = rng.uniform(7800.0, 7950.0) if steel else rng.uniform(900.0, 1200.0)
    params = dict(bowl_length=2 * a, bowl_width=2 * b, bowl_depth=depth, shell=t, length=total,
                  handle_thickness=th, handle_end_width=2 * hw_end,
                  material="steel" if steel else "plastic")
    return Built(parts, params, density=density, rgba=rgba, stable_margin=0.0005)


def can(rng) -> Built:
    """A can standing upright: a drink can (necked top, narrowed foot) or a food can (rims, ribs)."""
    kind = pick(rng, ["drink", "food"])
    n = 24
    if kind == "drink":
        r = rng.uniform(0.026, 0.034)
        H = rng.uniform(0.085, 0.16)
        neck_h, neck_r = rng.uniform(0.008, 0.014), rng.uniform(0.8, 0.9) * r
        foot_h, foot_r = rng.uniform(0.004, 0.008), rng.uniform(0.8, 0.9) * r
        parts = [frustum_z(foot_r, r, 0.0, foot_h, n), frustum_z(r, r, foot_h, H - neck_h, n),
                 frustum_z(r, neck_r, H - neck_h, H - 0.0015, n),
                 frustum_z(neck_r, neck_r, H - 0.0016, H, n)]
        extra = dict(neck_height=neck_h, neck_radius=neck_r, foot_height=foot_h, foot_radius=foot_r)
        full = rng.random() < 0.85
        density = rng.uniform(850.0, 1000.0) if full else rng.uniform(40.0, 100.0)
    else:
        r = rng.uniform(0.03, 0.042)
        H = rng.uniform(max(0.04, 0.9 * r), 0.12)
        bead, rim_h = rng.uniform(0.0006, 0.0014), rng.uniform(0.0015, 0.003)
        ribs = pick(rng, [0, 0, 2, 3, 4])
        parts = [frustum_z(rad, rad, z0 - 1e-4 * (k > 0), z1, n)
                 for k, (z0, z1, rad) in enumerate(can_bands(r, H, bead, rim_h, ribs))]
        extra = dict(rim_bead=bead, rim_height=rim_h, ribs=ribs)
        full = rng.random() < 0.85
        density = rng.uniform(900.0, 1150.0) if full else rng.uniform(40.0, 100.0)
    params = dict(kind=kind, radius=r, height=H, full=full, **extra)
    return Built(parts, params, density=density, rgba=hsv_rgba(rng))


def bottle(rng) -> Built:
    """A closed bottle standing upright: foot bevel, body (round, oval or polygonal), domed
    shoulder, neck, cap; effective density from the shell material and a fill level."""
    r = rng.uniform(0.025, 0.042)
    H = rng.uniform(0.12, 0.22)
    section = pick(rng, ["round", "oval", "polygon"], p=[0.6, 0.25, 0.15])
    sy = rng.uniform(0.6, 0.9) if section == "oval" else 1.0
    nb = pick(rng, [6, 8]) if section == "polygon" else 20
    r_n = rng.uniform(0.010, min(0.017, 0.6 * r))
    neck_len = rng.uniform(0.01, 0.04)
    capped = rng.random() < 0.85
    cap_h = rng.uniform(0.01, 0.022) if capped else rng.uniform(0.003, 0.006)
    cap_r = r_n + rng.uniform(0.001, 0.0025)
    shoulder = rng.uniform(0.015, 0.05)
    shoulder = min(shoulder, H - cap_h - neck_len - 0.45 * H)
    z_body = H - cap_h - neck_len - shoulder
    bevel_h, r_foot = rng.uniform(0.003, 0.008), rng.uniform(0.88, 0.96) * r
    rings = [(r_foot, 0.0, sy, nb), (r, bevel_h, sy, nb), (r, z_body, sy, nb)]
    for k in (1, 2, 3):
        ph = k / 3 * np.pi / 2
        blend = k / 3
        rings.append((r_n + (r - r_n) * np.cos(ph), z_body + shoulder * np.sin(ph),
                      sy + (1 - sy) * blend, nb if k < 3 else 20))
    z_neck = z_body + shoulder + neck_len
    rings.append((r_n, z_neck, 1.0, 20))
    parts = []
    for (ra, za, sa, na), (rb_, zb, sb, nb_) in zip(rings[:-1], rings[1:]):
        pa = [[x, sa * y, za] for x, y in _ngon(ra, na)]
        pb = [[x, sb * y, zb] for x, y in _ngon(rb_, nb_)]
        parts.append(convex_hull_of(pa + pb))
    parts.append(frustum_z(cap_r, cap_r, z_neck - min(0.002, cap_h / 2), H, 20))
    glass = rng.random() < 0.25
    shell = rng.uniform(350.0, 550.0) if glass else rng.uniform(50.0, 90.0)
    fill = rng.uniform(0.3, 1.0) if rng.random() < 0.7 else 0.0
    density = shell + fill * rng.uniform(850.0, 1000.0)
    params = dict(radius=r, height=H, section=section, section_ratio=sy, sides=nb,
                  neck_radius=r_n, neck_length=neck_len, shoulder=shoulder, cap=capped,
                  cap_height=cap_h, material="glass" if glass else "plastic", fill=fill)
    return Built(parts, params, density=density, rgba=hsv_rgba(rng))


def _ngon(r, n):
    a = np.arange(n) * 2 * np.pi / n + (np.pi / n if n <= 8 else 0.0)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
