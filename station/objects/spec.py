"""The object model: :class:`ObjectSpec`, object-id ranges, contact constants and the on-disk cache.

An object's geometry is in its frame O (metres, O at the centre of mass, +z up in its natural
resting pose): a visual mesh (watertight for our own shapes, a user's mesh as loaded) and a list of
convex collision pieces that together cover the surface (hollow things stay hollow: a bowl is many
pieces, never one convex hull).
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

# Coulomb friction of every object piece (static, dynamic).
DEFAULT_MU_STATIC = 1.0
DEFAULT_MU_DYNAMIC = 0.9

# Point-contact stiffness of every object piece (N/m). Without it Drake derives one from the
# plant's penetration allowance and a light body's mass: a few kN/m, so 40 N fingers sank 2 mm
# and more into the glasses' rim, the contact normal turned vertical and the pads rode up over
# it (and the bowl wall tilted in the pads). Contact with the table (no explicit stiffness, the
# harmonic mean is dominated by the softer side) is unchanged; gripper pads (models/wsg50.sdf)
# carry the same value, so pad-object contact is ~1e5 N/m.
POINT_CONTACT_STIFFNESS_N_M = 2e5

HOUSEHOLD_ID_BASE = 1        # household ids 1..99
USER_ID_BASE = 100           # user meshes 100..999
RANDOM_ID_BASE = 1000        # random objects 1000 + index (index < 39_000)
CATEGORY_ID_BASE = 40_000    # category instances 40_000 + 1000 * category index + instance index
CATEGORY_ID_STRIDE = 1000    # instances per category; ids stay < 65_536 (uint16 label images)
MODEL_VERSION = "objects-v1"  # bump to invalidate on-disk caches when the file format changes


def cache_root() -> Path:
    """Folder for cached decompositions and SDF files: $GRASP_STATION_CACHE, else ~/.cache/..."""
    env = os.environ.get("GRASP_STATION_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "grasp-station" / "objects"


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    """One graspable object. Geometry is in the object frame O (metres), O at the centre of mass."""
    name: str                                   # "household/banana", "random/000042", "user/mug"
    object_id: int                              # household 1..99, user 100..999, random 1000 + index,
                                                # category 40_000 + 1000 * category + index
    visual_mesh: trimesh.Trimesh
    collision_pieces: list                      # list[trimesh.Trimesh], each convex
    mass_kg: float
    rgba: tuple
    source: str                                 # "household" | "random" | "user" | "category/mug"
    notes: tuple = field(default=())            # free-form provenance, e.g. how the mass was found
    # what the user should be told about their file, one line each (a unit conversion, a mass
    # from the convex hull): said once by the command that loads it, never by the library
    notices: tuple = field(default=())
    # what made it, JSON-ready (e.g. {"generator": "category/mug", "index": 7, "seed": 0,
    # "params": {...}}); None when unknown. Not part of content_hash. Do not mutate.
    generator: dict | None = None

    def with_rgba(self, rgba) -> "ObjectSpec":
        rgba = tuple(float(c) for c in rgba)
        if len(rgba) == 3:
            rgba = rgba + (1.0,)
        if len(rgba) != 4:
            raise ValueError(f"rgba needs 3 or 4 components, got {rgba}")
        return dataclasses.replace(self, rgba=rgba)

    @property
    def short_name(self) -> str:
        return self.name.split("/", 1)[-1]

    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned extents of the visual mesh in O (x, y, z), metres."""
        return np.asarray(self.visual_mesh.extents, dtype=float)

    @property
    def bottom_z(self) -> float:
        """Lowest z of the mesh in O: place O at height -bottom_z above a table to rest on it."""
        return float(self.visual_mesh.bounds[0, 2])

    @property
    def volume_m3(self) -> float:
        return float(abs(self.visual_mesh.volume))

    def content_hash(self) -> str:
        h = hashlib.sha256()
        h.update(MODEL_VERSION.encode())
        h.update(mesh_bytes(self.visual_mesh))
        for p in self.collision_pieces:
            h.update(mesh_bytes(p))
        h.update(np.float64(self.mass_kg).tobytes())
        return h.hexdigest()[:20]


def mesh_bytes(m: trimesh.Trimesh) -> bytes:
    """Vertices (rounded to 1e-9 m) and faces as bytes: the input of every content hash."""
    return (np.ascontiguousarray(np.round(np.asarray(m.vertices, dtype=np.float64), 9)).tobytes()
            + np.ascontiguousarray(np.asarray(m.faces, dtype=np.int64)).tobytes())



def safe_name(text: str) -> str:
    """``text`` with every character but letters, digits, - and _ replaced by _ (model instance
    and file names)."""
    return "".join(c if (c.isalnum() or c in "-_") else "_" for c in text)
