"""YCB-scale categories: large food boxes, food cans, squeeze bottles, a power drill, a hammer.

The first sixteen classes are small objects; the household objects on a real table (the YCB set's
cracker and sugar boxes, coffee and soup cans, mustard and bleach bottles, drill, hammer) are
larger and heavier, and a detector trained without them does not see them. These draw them at
real scale, their sizes and masses anchored on the YCB measurements named in each docstring,
within common.problems' limits: the longest side at most 0.23 m (MAX_EXTENT_M: the 25 cm bleach
bottle and the 33 cm YCB hammer are drawn shorter), and some side within REAL_GRASP_MAX_M.
z = 0 the table.
"""
from __future__ import annotations

import numpy as np

from station.objects.categories.common import (
    Built,
    can_bands,
    chamfered_box,
    frustum_z,
    hsv_rgba,
    parts_volume,
    pick,
    prism_x,
    superellipse,
)
from station.objects.meshes import box_between, circle_xy, convex_hull_of

# the WSG's 0.107 m home opening (scene.wsg_home_opening_m) less 2 mm a side: a 10.2 cm coffee can
# still fits between the fingers
REAL_GRASP_MAX_M = 0.103
STEEL = 7850.0


def large_box(rng) -> Built:
    """A food box (cracker 21 x 16 x 7 cm, 0.41 kg; sugar 17.5 x 9 x 4.4 cm, 0.51 kg; cereal) on
    a large face or on its long side; the thickness (3.5-9 cm) is what the fingers close on."""
    L = rng.uniform(0.14, 0.23)
    W = rng.uniform(0.08, min(0.17, L))          # flat: 0.23 x 0.17 m still fits at any yaw
    T = rng.uniform(0.035, 0.09)
    flat = rng.random() < 0.65
    foot, H = (W, T) if flat else (T, W)
    ch = rng.uniform(0.001, 0.003)
    dense = rng.random() < 0.35                  # sugar: 0.51 kg / 0.69 l = 740 kg/m^3
    density = rng.uniform(500.0, 800.0) if dense else rng.uniform(120.0, 300.0)  # crackers: 175
    params = dict(length=L, width=W, thickness=T, resting="largest face" if flat else "side",
                  chamfer=ch, contents="dense" if dense else "dry")
    return Built([chamfered_box(L, foot, 0.0, H, ch)], params, density=density, rgba=hsv_rgba(rng),
                 grasp_max_m=REAL_GRASP_MAX_M)


def large_can(rng) -> Built:
    """A food can (soup 6.6 x 10.1 cm, 0.35 kg; coffee 10.2 x 14 cm, 0.41 kg): rims and ribs,
    standing, or lying with a flat of its 24-gon down (it rests where it was put)."""
    n = 24
    D = rng.uniform(0.065, REAL_GRASP_MAX_M)     # across the rims
    H = rng.uniform(max(0.05, 0.6 * D), 0.16)
    bead, rim_h = rng.uniform(0.001, 0.002), rng.uniform(0.002, 0.004)
    ribs = pick(rng, [0, 2, 3, 5])
    lying = rng.random() < 0.35
    bands = can_bands(D / 2 - bead, H, bead, rim_h, ribs)
    if lying:                                    # the axis along x, the rims' flats on the table
        zc = D / 2 * np.cos(np.pi / n)
        parts = [prism_x(rad, z0 - H / 2 - 1e-4 * (k > 0), z1 - H / 2, n, z=zc)
                 for k, (z0, z1, rad) in enumerate(bands)]
    else:
        parts = [frustum_z(rad, rad, z0 - 1e-4 * (k > 0), z1, n)
                 for k, (z0, z1, rad) in enumerate(bands)]
    contents = pick(rng, ["wet", "dry", "empty"], p=[0.6, 0.3, 0.1])
    density = rng.uniform(*{"wet": (950.0, 1100.0),           # soup: 0.35 kg / 0.35 l
                            "dry": (300.0, 600.0),            # coffee: 0.41 kg / 1.14 l = 360
                            "empty": (40.0, 100.0)}[contents])
    params = dict(diameter=D, height=H, rim_bead=bead, rim_height=rim_h, ribs=ribs,
                  resting="side" if lying else "upright", contents=contents)
    return Built(parts, params, density=density, rgba=hsv_rgba(rng), grasp_max_m=REAL_GRASP_MAX_M)


def large_bottle(rng) -> Built:
    """A squeeze bottle (mustard 9.5 x 5.8 x 19 cm, 0.6 kg; bleach 10 x 6.5 x 25 cm, 1.1 kg): a
    flattened body (a rounded rectangle, its wide faces flat), a shoulder to a round neck, a screw
    cap or a spout; standing, or lying on a wide face."""
    a = rng.uniform(0.0275, 0.05)                # half width
    b = a * rng.uniform(0.55, 0.75)              # half depth
    p = rng.uniform(2.5, 5.0)                    # 2.5: oval-ish .. 5: nearly rectangular
    H = rng.uniform(0.15, 0.23)
    r_n = min(rng.uniform(0.011, 0.016), 0.7 * b)
    cap = pick(rng, ["screw", "spout"])
    cap_h = rng.uniform(0.015, 0.03) if cap == "screw" else rng.uniform(0.025, 0.04)
    shoulder = rng.uniform(0.12, 0.25) * H
    z_body = H - cap_h - shoulder

    def ring(ak, bk, pk, z):
        """A section at height z, the wide faces flat at |y| = 0.96 b; its points half a step off
        the axes (a vertex on a plane the collision pieces are cut along leaves holes in them)."""
        xy = superellipse(ak, bk, pk, 24, phase=np.pi / 24)
        xy[:, 1] = np.clip(xy[:, 1], -0.96 * b, 0.96 * b)
        return [[x, y, z] for x, y in xy]

    rings = [ring(0.94 * a, 0.94 * b, p, 0.0), ring(a, b, p, 0.006), ring(a, b, p, z_body)]
    for t in (1 / 3, 2 / 3, 1.0):                # the shoulder: quarter circle to the neck
        ph = t * np.pi / 2
        rings.append(ring(r_n + (a - r_n) * np.cos(ph), r_n + (b - r_n) * np.cos(ph),
                          p + (2.0 - p) * t, z_body + shoulder * np.sin(ph)))
    parts = [convex_hull_of(r0 + r1) for r0, r1 in zip(rings[:-1], rings[1:])]
    z_neck, r_c = z_body + shoulder, r_n + rng.uniform(0.001, 0.003)
    top = r_c if cap == "screw" else rng.uniform(0.25, 0.4) * r_c
    parts.append(frustum_z(r_c, top, z_neck - 0.002, H, 20))
    lying = rng.random() < 0.4
    if lying:                                    # (x, y, z) -> (z, x, y): a wide face down
        parts = [convex_hull_of(np.asarray(q.vertices)[:, [2, 0, 1]] + [-H / 2, 0.0, 0.96 * b])
                 for q in parts]
    fill = rng.uniform(0.3, 1.0) if rng.random() < 0.85 else 0.0
    density = rng.uniform(50.0, 90.0) + fill * rng.uniform(1000.0, 1100.0)   # HDPE shell + sauce
    params = dict(width=2 * a, depth=2 * b, height=H, section=p, neck_radius=r_n, cap=cap,
                  cap_height=cap_h, shoulder=shoulder, fill=fill,
                  resting="side" if lying else "upright")
    return Built(parts, params, density=density, rgba=hsv_rgba(rng), grasp_max_m=REAL_GRASP_MAX_M)


def drill(rng) -> Built:
    """A cordless drill lying on its side (YCB: 18 x 19 x 5.5 cm, 0.9 kg): motor body along x
    with a chuck, a pistol grip leaning back down to a battery block; body and battery on the
    table (x forward, -y from the body to the battery, z its thickness)."""
    n = 12
    rb = rng.uniform(0.024, 0.031)               # body radius
    Lb = rng.uniform(0.12, 0.16)
    Lc, rc = rng.uniform(0.02, 0.035), rng.uniform(0.45, 0.6) * rb
    zc = rb * np.cos(np.pi / n)                  # a flat of the body on the table
    parts = [prism_x(rb, -0.4 * Lb, 0.6 * Lb, n, z=zc),
             prism_x(0.7 * rb, 0.6 * Lb - 0.002, 0.6 * Lb + 0.008, n, z=zc),
             prism_x(rc, 0.6 * Lb + 0.006, 0.6 * Lb + Lc, n, z=zc)]
    gw, gt = rng.uniform(0.028, 0.038), rng.uniform(0.6, 0.8) * 2 * rb   # grip width, thickness
    gl, lean = rng.uniform(0.07, 0.10), np.radians(rng.uniform(8.0, 20.0))
    y_top, x_bot = -0.5 * rb, -gl * np.sin(lean)
    y_bot = y_top - gl * np.cos(lean)
    parts.append(convex_hull_of([[x + dx, y, zc + dz] for x, y in ((0.0, y_top), (x_bot, y_bot))
                                 for dx in (-gw / 2, gw / 2) for dz in (-gt / 2, gt / 2)]))
    bx, by = rng.uniform(0.07, 0.10), rng.uniform(0.03, 0.05)
    bt = rng.uniform(0.9, 1.1) * 2 * zc          # battery thickness, about the body's
    xb = x_bot + rng.uniform(0.0, 0.2) * bx      # battery a little forward of the grip
    parts.append(box_between([xb - bx / 2, y_bot - by, 0.0], [xb + bx / 2, y_bot + 0.004, bt]))
    density = rng.uniform(1100.0, 1600.0)        # YCB's 0.9 kg / the 0.6-0.7 l of one its size
    params = dict(body_radius=rb, body_length=Lb, chuck_length=Lc, grip_length=gl,
                  grip_lean_deg=float(np.degrees(lean)), battery=(bx, by, bt))
    return Built(parts, params, density=density, rgba=hsv_rgba(rng, s=(0.6, 0.95)),
                 grasp_max_m=REAL_GRASP_MAX_M)


def hammer(rng) -> Built:
    """A claw hammer lying flat (YCB: 33 cm, 0.67 kg; here up to 0.23 m, a short-handled one):
    a tapered handle along -x, a steel head across its end (a round face on -y, a claw wedge on
    +y); handle and head on the table."""
    Lh = rng.uniform(0.15, 0.198)                # handle, to the head
    hw, ht = rng.uniform(0.022, 0.03), rng.uniform(0.022, 0.032)   # head width (x), height (z)
    eye = rng.uniform(0.025, 0.035)              # the block round the handle's end (y)
    face_len, claw_len = rng.uniform(0.03, 0.045), rng.uniform(0.035, 0.06)
    xc, zc = hw / 2, ht / 2
    head = [box_between([0.0, -eye / 2, 0.0], [hw, eye / 2, ht]),
            convex_hull_of([[xc + u, y, zc + v] for y, r in ((-eye / 2 + 0.002, 0.42 * ht),
                                                             (-eye / 2 - face_len, 0.48 * ht))
                            for u, v in circle_xy(r, 12)]),
            convex_hull_of([[x, eye / 2 - 0.002, z] for x in (0.0, hw) for z in (0.0, ht)]
                           + [[x, eye / 2 + claw_len, z] for x in (0.2 * hw, 0.8 * hw)
                              for z in (0.0, 0.25 * ht)])]
    wb, wn = rng.uniform(0.028, 0.036), rng.uniform(0.02, 0.026)   # handle width: butt, neck
    tb, tn = rng.uniform(0.8, 1.0) * ht, rng.uniform(0.6, 0.8) * ht   # its thickness
    handle = [convex_hull_of([[x, sy * w / 2, z] for x, w, t in ((-Lh, wb, tb), (0.002, wn, tn))
                              for sy in (-1, 1) for z in (0.0, t)])]
    wood = rng.random() < 0.5
    rho = rng.uniform(600.0, 800.0) if wood else rng.uniform(1300.0, 1600.0)   # else fibreglass
    mass = STEEL * parts_volume(head) + rho * parts_volume(handle)
    params = dict(handle_length=Lh, head_length=eye + face_len + claw_len, head_width=hw,
                  head_height=ht, handle_width=(wb, wn), handle="wood" if wood else "fibreglass")
    return Built(head + handle, params, density=0.0, rgba=hsv_rgba(rng), mass_kg=mass,
                 grasp_max_m=REAL_GRASP_MAX_M)
