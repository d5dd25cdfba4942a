"""The drop-off bin for clearing a table: an open box welded on the table, out of the camera's view."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from station.sim.builder import Station, build_station


@dataclass(frozen=True)
class BinSpec:
    """An open box welded on the table, outside the camera's view (drop-off for ``clear``)."""

    center_xy: tuple[float, float] = (0.42, -0.50)
    inner_size_m: tuple[float, float] = (0.20, 0.20)
    wall_height_m: float = 0.07
    wall_thickness_m: float = 0.008
    rgba: tuple[float, float, float, float] = (0.25, 0.35, 0.55, 1.0)
    # The held object's lowest point when it is released: ``release_drop_m`` above the bin's
    # floor, and at least ``min_rim_gap_m`` above its rim. The default 7 cm bin gives 8 cm above
    # the rim (the grasp frame went to 0.30 m whatever the object: a tape roll fell 28 cm, bounced
    # off the pile and out); the 12 cm bin grown for seven scanned YCB objects gives 3 cm, where
    # 8 cm let a 0.4 kg can and a hammer bounce out.
    release_drop_m: float = 0.15
    min_rim_gap_m: float = 0.03

    def release_height_m(self, hang_m: float) -> float:
        """Grasp frame height to release at, for an object hanging ``hang_m`` below the frame (its
        grasp height above the table: it rested on the table when it was grasped)."""
        bottom = max(self.release_drop_m, self.wall_height_m + self.min_rim_gap_m)
        return bottom + max(float(hang_m), 0.0)

    @classmethod
    def for_objects(cls, objects) -> "BinSpec":
        """The default bin, or one scaled up (longer along x, deeper) to hold ``objects``: their
        bounding boxes' total volume must fit below the rim. Five household objects fit the
        default (at most 2.6 of its 2.8 litres); seven scanned YCB objects (a drill, a can, a
        hammer: 7.9 litres) piled above its rim, and the last ones fell off the pile."""
        base = cls()
        need = sum(float(np.prod(o.visual_mesh.extents)) for o in objects if hasattr(o, "visual_mesh"))
        have = base.inner_size_m[0] * base.inner_size_m[1] * base.wall_height_m
        if need <= have:
            return base
        k = math.sqrt(need / have)
        return replace(base, inner_size_m=(base.inner_size_m[0] * k, base.inner_size_m[1]),
                       wall_height_m=base.wall_height_m * k)

    def contains(self, p_W, margin_m: float = 0.02, pile_m: float = 0.15) -> bool:
        """Is a world point inside the bin: its footprint + margin, below the rim + ``pile_m``?
        An object resting on the others counts (a bowl on a 4-object pile had its origin 7.7 cm
        above the rim); clearing judges only once the arm is back home, never holding it."""
        x, y, z = (float(v) for v in p_W)
        hx, hy = self.inner_size_m[0] / 2 + margin_m, self.inner_size_m[1] / 2 + margin_m
        return (abs(x - self.center_xy[0]) <= hx and abs(y - self.center_xy[1]) <= hy
                and z <= self.wall_height_m + pile_m)


def add_bin(plant, spec: BinSpec):
    """Add the bin (floor + four walls, one welded body) to a plant before Finalize."""
    from pydrake.geometry import AddContactMaterial, Box, ProximityProperties
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import SpatialInertia

    inst = plant.AddModelInstance("bin")
    body = plant.AddRigidBody("bin", inst, SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    cx, cy = spec.center_xy
    plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform([cx, cy, 0.0]))
    ix, iy = spec.inner_size_m
    t, h = spec.wall_thickness_m, spec.wall_height_m
    boxes = {"floor": ((ix + 2 * t, iy + 2 * t, t), (0, 0, t / 2)),
             "wall_xp": ((t, iy + 2 * t, h), ((ix + t) / 2, 0, h / 2)),
             "wall_xn": ((t, iy + 2 * t, h), (-(ix + t) / 2, 0, h / 2)),
             "wall_yp": ((ix, t, h), (0, (iy + t) / 2, h / 2)),
             "wall_yn": ((ix, t, h), (0, -(iy + t) / 2, h / 2))}
    props = ProximityProperties()
    AddContactMaterial(dissipation=5.0, friction=CoulombFriction(0.6, 0.6), properties=props)
    for name, (size, p) in boxes.items():
        X = RigidTransform(np.asarray(p, float))
        plant.RegisterVisualGeometry(body, X, Box(*size), f"bin_{name}_visual", np.asarray(spec.rgba))
        plant.RegisterCollisionGeometry(body, X, Box(*size), f"bin_{name}_collision", props)
    return inst


def build_station_with_bin(config=None, objects=None, meshcat=None,
                           bin_spec: BinSpec | None = None) -> Station:
    """``build_station`` with the bin added to the plant (no bin when ``bin_spec`` is None)."""
    extra = None if bin_spec is None else (lambda plant, parser: add_bin(plant, bin_spec))
    return build_station(config, objects, meshcat, extra_models=extra)
