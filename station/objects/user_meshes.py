"""User meshes (OBJ/STL/PLY/GLB/glTF/OFF files) as objects, with a disk-cached convex decomposition.

A user mesh is used as given for the visual; its collision pieces come from V-HACD
(``trimesh.decomposition.convex_decomposition``, vhacdx backend), cached on disk by content hash
because a decomposition takes seconds per object.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from perception.reporting import atomic_path
from station.objects.meshes import convex_hull_of, split_convex_pieces
from station.objects.spec import (
    MODEL_VERSION,
    USER_ID_BASE,
    ObjectSpec,
    cache_root,
    mesh_bytes,
)
from station.objects.user_object import user_object

log = logging.getLogger(__name__)


def convex_decomposition_cached(mesh: trimesh.Trimesh, cache_dir: Path | None = None,
                                label: str = "mesh", **vhacd_kwargs):
    """V-HACD convex decomposition of `mesh`, cached on disk by the mesh's content hash.

    Returns (pieces, method, seconds) where method is "vhacd", "vhacd (cached)" or "convex hull"."""
    params = dict(maxConvexHulls=24, resolution=100_000, maxNumVerticesPerCH=48,
                  minimumVolumePercentErrorAllowed=1.0)
    params.update(vhacd_kwargs)
    h = hashlib.sha256(mesh_bytes(mesh) + json.dumps(params, sort_keys=True).encode()
                       + MODEL_VERSION.encode()).hexdigest()[:24]
    d = Path(cache_dir) if cache_dir is not None else cache_root()
    f = d / "decomp" / f"{h}.npz"
    if f.exists():
        try:
            z = np.load(f)
            n = int(z["n"])
            pieces = [trimesh.Trimesh(z[f"v{i}"], z[f"f{i}"], process=False) for i in range(n)]
            return pieces, "vhacd (cached)", 0.0
        except Exception:                                        # corrupt cache: recompute
            pass
    t0 = time.perf_counter()
    pieces = []
    try:
        from trimesh.decomposition import convex_decomposition
        res = convex_decomposition(mesh, **params)
        if isinstance(res, dict):
            res = [res]
        for r in res:
            p = r if isinstance(r, trimesh.Trimesh) else trimesh.Trimesh(**r)
            if len(p.faces) >= 4 and p.volume > 1e-12:
                pieces.append(convex_hull_of(p.vertices))
    except Exception as e:                                        # noqa: BLE001
        log.info("%s: convex decomposition failed (%s); using its convex hull", label, e)
        pieces, failed = [], True
    else:
        failed = False
    dt = time.perf_counter() - t0
    method = "vhacd"
    if not pieces:
        if not failed:
            log.info("%s: convex decomposition gave no pieces; using its convex hull", label)
        pieces = [mesh.convex_hull]
        method = "convex hull"
    else:
        try:
            f.parent.mkdir(parents=True, exist_ok=True)
            arrs = {"n": np.array(len(pieces))}
            for i, p in enumerate(pieces):
                arrs[f"v{i}"] = np.asarray(p.vertices)
                arrs[f"f{i}"] = np.asarray(p.faces)
            with atomic_path(f) as tmp:
                np.savez(tmp, **arrs)
        except OSError as e:                                      # read-only cache: just go on
            log.warning("could not write decomposition cache %s: %s", f, e)
    return pieces, method, dt


_USER_FORMATS = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
_Y_UP_FORMATS = (".glb", ".gltf")          # glTF 2.0: +Y is up (trimesh keeps the file's axes)
MILLIMETRE_EXTENT_M = 2.0                  # a file longer than this is taken as millimetres
MAX_DECOMPOSED_PARTS = 8                   # more disconnected parts: one convex hull per part
DEBRIS_VOLUME_FRACTION = 1e-3              # parts smaller than this (hull volume): visual only
# A solid this close to its hull's volume collides as the hull: V-HACD cut the 102 mm can scan
# (92 % of its hull) into 24 pieces and a tennis-ball hull into 24, for nothing but contact cost.
CONVEX_VOLUME_FRACTION = 0.9
# Collision pieces are cut to at most the larger of these (station.objects.meshes.split_convex_pieces:
# several contact points on a flat support); a fixed 4 cm cut a 14 cm can into 64 pieces.
SPLIT_EXTENT_M = 0.04
SPLIT_FRACTION = 0.5                       # of the object's largest extent
DEFAULT_RGBA = (0.7, 0.6, 0.5, 1.0)

# glTF's +Y up -> our +Z up: +90 deg about x (y -> z, z -> -y)
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0, 0.0],
                         [0.0, 0.0, -1.0, 0.0],
                         [0.0, 1.0, 0.0, 0.0],
                         [0.0, 0.0, 0.0, 1.0]])


@dataclass(eq=False)
class MeshAppearance:
    """How a user mesh looks, kept beside its welded geometry for the visual OBJ.

    ``mesh`` is the file's mesh as loaded (not welded: a vertex per uv, so texture seams stay
    sharp) moved into the same frame O as the spec's ``visual_mesh``; ``kind`` is "texture"
    (uv + image: written as OBJ + MTL + PNG, which Drake's VTK renderer and Meshcat texture),
    "vertex colours" or "material colour" (Drake's OBJ path has no per-vertex colour: the mean
    colour becomes the diffuse rgba); ``rgba`` is the mean colour in [0, 1]."""

    mesh: trimesh.Trimesh | None
    kind: str
    rgba: tuple
    image: object = None                   # PIL image of the diffuse texture (kind "texture")
    base_rgba: tuple = (1.0, 1.0, 1.0, 1.0)  # the material's colour factor (the MTL's Kd)

    def texture_key(self) -> str:
        """Content hash of what the visual OBJ would hold beyond the geometry."""
        h = hashlib.sha256(self.kind.encode() + np.float64(self.rgba).tobytes())
        if self.kind == "texture" and self.mesh is not None:
            h.update(mesh_bytes(self.mesh))
            h.update(np.ascontiguousarray(np.asarray(self.mesh.visual.uv, np.float64)).tobytes())
            h.update(self.image.tobytes())
        return h.hexdigest()[:16]


def appearance_of(mesh: trimesh.Trimesh) -> MeshAppearance | None:
    """The appearance a spec's visual mesh carries (``metadata["appearance"]``), if any."""
    a = getattr(mesh, "metadata", {}).get("appearance")
    return a if isinstance(a, MeshAppearance) else None


def _rgba01(c) -> tuple:
    c = np.asarray(c, dtype=float).reshape(-1)[:4]
    if c.size == 3:
        c = np.r_[c, 255.0 if c.max() > 1.0 else 1.0]
    if c.max() > 1.0:
        c = c / 255.0
    return tuple(float(x) for x in np.clip(c, 0.0, 1.0))


def _appearance(loaded: trimesh.Trimesh, path: Path) -> MeshAppearance | None:
    """Texture, vertex / face colours or material colour of the file's mesh; None if it has none."""
    vis = getattr(loaded, "visual", None)
    try:
        if isinstance(vis, trimesh.visual.TextureVisuals):
            mat = vis.material
            image = getattr(mat, "image", None)
            base = getattr(mat, "baseColorFactor", None)
            if base is None:
                base = getattr(mat, "diffuse", None)
            base_rgba = _rgba01(base) if base is not None else (1.0, 1.0, 1.0, 1.0)
            uv = vis.uv
            if image is not None and uv is not None and len(uv) == len(loaded.vertices):
                colours = vis.to_color().vertex_colors          # the texture sampled at the uvs
                mean = _rgba01(np.asarray(colours, float).mean(axis=0))
                rgba = tuple(m * b for m, b in zip(mean, base_rgba))
                return MeshAppearance(loaded.copy(), "texture", rgba[:3] + (1.0,),
                                      image.convert("RGB"), base_rgba)
            main = getattr(mat, "main_color", None)
            if main is not None:
                return MeshAppearance(None, "material colour", _rgba01(main)[:3] + (1.0,))
            return None
        if isinstance(vis, trimesh.visual.ColorVisuals) and vis.kind in ("vertex", "face"):
            cols = vis.vertex_colors if vis.kind == "vertex" else vis.face_colors
            return MeshAppearance(None, f"{vis.kind} colours",
                                  _rgba01(np.asarray(cols, float).mean(axis=0))[:3] + (1.0,))
    except Exception as e:                                        # noqa: BLE001 - looks only
        log.warning("%s: could not read the mesh's colours (%s); using the default colour", path, e)
    return None


def _load_mesh_file(path: Path) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """(welded, as loaded): the file's triangles as one mesh, vertices welded by position (see
    _weld_seams), and the mesh as loaded (its uv and colours kept, for the appearance)."""
    if not path.exists():
        raise FileNotFoundError(f"mesh file not found: {path}")
    if not path.is_file():
        raise ValueError(f"mesh path is not a file: {path}")
    if path.suffix.lower() not in _USER_FORMATS:
        raise ValueError(f"{path}: unsupported mesh format {path.suffix!r} "
                         f"(use one of {', '.join(_USER_FORMATS)})")
    try:
        loaded = trimesh.load(str(path), force="mesh")
    except Exception as e:
        raise ValueError(f"{path}: could not read mesh ({type(e).__name__}: {e})") from e
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(geoms) if geoms else None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0 or len(loaded.vertices) < 4:
        raise ValueError(f"{path}: file holds no triangle mesh (empty or unreadable)")
    v = np.asarray(loaded.vertices, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{path}: mesh has non-finite vertex coordinates")
    m = _weld_seams(trimesh.Trimesh(vertices=v, faces=np.asarray(loaded.faces), process=False))
    if len(m.faces) == 0 or np.ptp(m.vertices, axis=0).max() <= 0:
        raise ValueError(f"{path}: mesh is degenerate (no area)")
    return m, loaded


def _weld_seams(m: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge vertices at the same position, whatever their uv or normal, in place.

    Textured exports (glTF, scans) duplicate a vertex for every uv / normal it has, so a closed
    surface is cut open along each texture seam and would not test watertight, so its mass
    would come from the convex hull."""
    m.merge_vertices(merge_tex=True, merge_norm=True)
    m.update_faces(m.nondegenerate_faces())        # faces collapsed by the weld, if any
    m.remove_unreferenced_vertices()
    return m


def solid_parts(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """The solids a mesh's mass is spread over: the mesh itself if it is watertight, else each
    disconnected part (a watertight part as is, an open one as its convex hull), without the
    debris (parts under DEBRIS_VOLUME_FRACTION of the total): the hull of the whole file would
    fill the gap between two separate parts."""
    if mesh.is_watertight and mesh.volume > 0:
        return [mesh]
    parts = mesh.split(only_watertight=False) if len(mesh.faces) else []
    if len(parts) <= 1:
        return [mesh.convex_hull]
    solids = []
    for p in parts:
        if len(p.faces) >= 4 and p.is_watertight and p.volume > 0:
            solids.append(p)
        else:
            try:
                solids.append(p.convex_hull)
            except Exception:                                     # noqa: BLE001 - flat: no solid
                continue
    vols = np.array([abs(float(s.volume)) for s in solids])
    if not len(vols) or vols.sum() <= 0:
        return [mesh.convex_hull]
    return [s for s, v in zip(solids, vols) if v >= DEBRIS_VOLUME_FRACTION * vols.sum()]


def mass_properties(mesh: trimesh.Trimesh) -> tuple[float, np.ndarray, np.ndarray]:
    """(volume, centre of mass, inertia about the centre of mass at unit density) over
    ``solid_parts(mesh)``, the parts combined with the parallel-axis theorem."""
    solids = solid_parts(mesh)
    vols = np.array([abs(float(s.volume)) for s in solids])
    coms = np.array([np.asarray(s.center_mass) for s in solids])
    volume = float(vols.sum())
    com = (vols[:, None] * coms).sum(axis=0) / volume
    inertia = np.zeros((3, 3))
    for s, v, c in zip(solids, vols, coms):
        d = c - com
        inertia += np.asarray(s.moment_inertia) + v * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return volume, com, inertia


def _nearly_convex(m: trimesh.Trimesh) -> bool:
    """Is `m` within CONVEX_VOLUME_FRACTION of its hull's volume (a can, a ball, a box, or a part
    that already is a convex hull, as in the collision files of scanned-object sets)?"""
    try:
        hull = m.convex_hull
        return m.is_watertight and hull.volume > 0 and m.volume >= CONVEX_VOLUME_FRACTION * hull.volume
    except Exception:                                             # noqa: BLE001 - flat: not a solid
        return False


def _collision_pieces(m: trimesh.Trimesh, cache_dir, label: str):
    """Convex pieces of `m`: its hull when it is nearly convex; V-HACD of the whole mesh for one
    part, of each part for a few disconnected parts (a nearly convex part: its hull), each part's
    convex hull for many. Returns (pieces, method, seconds, n)."""
    parts = m.split(only_watertight=False)
    solids = [p for p in parts if len(p.faces) >= 4]
    if len(solids) <= 1:
        if _nearly_convex(m):
            return [m.convex_hull], "convex hull (nearly convex)", 0.0, 1
        pieces, method, dt = convex_decomposition_cached(m, cache_dir=cache_dir, label=label)
        return pieces, method, dt, 1
    hull_vol = np.array([abs(float(p.convex_hull.volume)) if len(p.vertices) >= 4 else 0.0
                         for p in solids])
    keep = [p for p, v in zip(solids, hull_vol) if v >= DEBRIS_VOLUME_FRACTION * hull_vol.sum()]
    if len(keep) > MAX_DECOMPOSED_PARTS:
        return [p.convex_hull for p in keep], "convex hull per part", 0.0, len(keep)
    pieces, methods, dt = [], set(), 0.0
    per = max(4, 24 // len(keep))
    for k, p in enumerate(keep):
        if _nearly_convex(p):
            pieces.append(p.convex_hull)
            methods.add("convex hull")
            continue
        ps, meth, t = convex_decomposition_cached(p, cache_dir=cache_dir, label=f"{label} part {k}",
                                                  maxConvexHulls=per)
        pieces += ps
        methods.add(meth)
        dt += t
    return pieces, " + ".join(sorted(methods)) + " per part", dt, len(keep)


def load_user_meshes(entries, scale: float | None = None, density_kg_m3: float = 600.0,
                     cache_dir: Path | None = None, *, units: str = "auto") -> list[ObjectSpec]:
    """Load OBJ/STL/PLY/GLB/glTF/OFF meshes as objects (ids 100, 101, ... in the given order).

    ``entries``: paths, ``NAME=PATH`` strings or ``UserObject`` (station/objects/user_object.py:
    the name from the folder when the file stem is generic, the mass from a model file beside it).

    * Axes: glTF (.glb / .gltf) is +Y up: it is turned +90 deg about x so +Y becomes +Z.
    * Units: the mesh is scaled by `scale`. With no explicit scale (None or 1.0, the config
      default) and ``units="auto"``, a mesh longer than MILLIMETRE_EXTENT_M (2 m) is taken to be
      in millimetres and scaled by 0.001; ``units="as-given"`` (or any scale but 1) keeps it.
    * Seams: vertices are welded by position (see _weld_seams).
    * Several disconnected parts in one file stay ONE rigid body (a mug and its separately modelled
      handle, a pair of dice: the file is one object to the user): its collision is the union of
      each part's convex decomposition (never one hull over the gaps), its mass the sum of each
      part's (watertight part: its volume; open part: its hull's). Split the file for separate
      objects.
    * Mass: the model file's when one beside the mesh declares it, else density x volume over
      those solids; O is moved to the centre of mass.
    * Appearance: a texture (uv + image) is kept for the visual OBJ (OBJ + MTL + PNG, see
      station.objects.sdf); vertex / face colours or a material colour become the object's
      mean rgba (Drake's OBJ path has no per-vertex colour).
    Each assumption is a log line (INFO: a library never prints) and a note; the ones a user
    must hear (a unit conversion, glTF's axes turned, a mass from a hull, a suspicious size) are
    also the spec's ``notices``, one line each, which the command line says once per run."""
    if isinstance(entries, (str, os.PathLike)):
        entries = [entries]
    if scale is not None and (not np.isfinite(scale) or scale <= 0):
        raise ValueError(f"scale must be positive, got {scale}")
    if units not in ("auto", "as-given"):
        raise ValueError(f"units must be 'auto' or 'as-given', got {units!r}")
    explicit = scale is not None and scale != 1.0
    specs = []
    for i, entry in enumerate(entries):
        obj = user_object(entry)
        path = obj.path
        m, loaded = _load_mesh_file(path)
        T = np.eye(4)
        notes = [f"file={path}"]
        notices = []
        if path.suffix.lower() in _Y_UP_FORMATS:
            T = Y_UP_TO_Z_UP @ T
            notes.append("glTF +Y up turned to +Z up")
            notices.append(f"{path}: glTF is +Y up; turned +90 deg about x so its +Y is our +Z")
            log.info("%s", notices[-1])
        s = 1.0 if scale is None else float(scale)
        raw_len = float(np.ptp(m.vertices, axis=0).max())
        if not explicit and units == "auto" and raw_len > MILLIMETRE_EXTENT_M:
            s = 0.001
            notes.append("units: millimetres (auto)")
            notices.append(f"{path}: {raw_len:.4g} units long, so taken to be in millimetres: scaled "
                           "by 0.001 (give another scale to override, e.g. --scale 0.01 for centimetres)")
            log.info("%s", notices[-1])
        notes.append(f"scale={s:g}")
        if s != 1.0:
            T = np.diag([s, s, s, 1.0]) @ T
        if not np.allclose(T, np.eye(4)):
            m.apply_transform(T)
        trimesh.repair.fix_normals(m)
        n_parts = len(m.split(only_watertight=False))
        if m.is_watertight and m.volume > 0:
            volume, com = float(m.volume), np.asarray(m.center_mass)
            notes.append("mass from the watertight mesh volume")
            log.info("%s: mass and centre of mass from the welded mesh (watertight)", path)
        else:
            volume, com, _ = mass_properties(m)
            how = "its convex hull" if n_parts <= 1 else "each part (watertight: its volume, open: its hull)"
            notes.append(f"mass from {how} (mesh not watertight)")
            notices.append(f"{path}: mesh is not watertight after welding seams; mass and centre of "
                           f"mass from {how}")
            log.info("%s", notices[-1])
        if volume <= 0:
            raise ValueError(f"{path}: mesh has no volume")
        ext = m.extents
        if ext.max() > MILLIMETRE_EXTENT_M:      # nothing that long fits the table (and splitting
            raise ValueError(                    # its collision pieces would take hours)
                f"{path}: object is {ext.max():.3f} m long after scale={s:g}, too large for the "
                f"table; wrong units? (use the scale option)")
        if ext.max() > 1.0 or ext.max() < 0.005:
            notices.append(f"{path}: object is {ext.max():.3f} m long after scale={s:g}; wrong units? "
                           "(use the scale option)")
            log.info("%s", notices[-1])
        m.apply_translation(-com)
        T = trimesh.transformations.translation_matrix(-com) @ T
        pieces, method, dt, n_solid = _collision_pieces(m, cache_dir, str(path))
        if n_parts > 1:
            notes.append(f"{n_parts} disconnected parts kept as one rigid body")
            log.info("%s: %d disconnected parts kept as one rigid body (collision: the union of "
                     "%d parts' convex pieces; split the file for separate objects)",
                     path, n_parts, n_solid)
        if method.startswith("convex hull") and n_solid <= MAX_DECOMPOSED_PARTS:
            notices.append(f"{path}: convex decomposition gave nothing; collision from its convex hull")
        n_raw = len(pieces)
        pieces = split_convex_pieces(pieces, max(SPLIT_EXTENT_M, SPLIT_FRACTION * float(ext.max())))
        notes.append(f"collision: {method}, {n_raw} pieces ({len(pieces)} after splitting), "
                     f"{dt:.2f} s")
        rgba = DEFAULT_RGBA
        look = _appearance(loaded, path)
        if look is not None:
            if look.mesh is not None:
                look.mesh.apply_transform(T)
            rgba = look.rgba
            m.metadata["appearance"] = look
            notes.append(f"appearance: {look.kind}")
            log.info("%s: %s kept for rendering%s", path, look.kind,
                     " (OBJ + MTL + PNG)" if look.kind == "texture" else
                     f" as its mean colour {tuple(round(c, 3) for c in rgba[:3])}")
        if obj.mass_kg is not None:
            mass_kg = obj.mass_kg
            said = f"{path}: mass {mass_kg:.3g} kg from {obj.mass_from}"
        else:
            mass_kg = density_kg_m3 * volume
            said = (f"{path}: mass {mass_kg:.3g} kg estimated from its volume at {density_kg_m3:g} "
                    "kg/m^3 (a URDF or SDF with an <inertial> beside the mesh gives the real one)")
        notes.append(said.split(": ", 1)[1])
        notices.append(said)
        specs.append(ObjectSpec(name=f"user/{obj.name}", object_id=USER_ID_BASE + i, visual_mesh=m,
                                collision_pieces=pieces, mass_kg=mass_kg,
                                rgba=rgba, source="user", notes=tuple(notes),
                                notices=tuple(notices)))
    return specs
