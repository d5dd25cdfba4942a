"""Objects into Drake: OBJ files and a model SDF per object (cached by content), inertia, parsing.

:func:`add_object_to_plant` writes the files once and parses them into a MultibodyPlant as one
free body with one convex collision geometry per piece.
"""
from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np
import trimesh

from perception.reporting import atomic_path, write_text
from station.objects.spec import (
    DEFAULT_MU_DYNAMIC,
    DEFAULT_MU_STATIC,
    POINT_CONTACT_STIFFNESS_N_M,
    ObjectSpec,
    cache_root,
    safe_name,
)
from station.objects.user_meshes import appearance_of, mass_properties


def _write_obj(mesh: trimesh.Trimesh, path: Path):
    """Write `mesh` as an OBJ with per-vertex normals (Drake's render engines refuse an OBJ without
    normals: "OBJ has no normals"), atomically."""
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces) + 1
    lines = [f"# {path.name}"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    lines += [f"vn {x:.6g} {y:.6g} {z:.6g}" for x, y, z in np.asarray(mesh.vertex_normals)]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in f]
    write_text(path, "\n".join(lines) + "\n")


def write_textured_obj(mesh: trimesh.Trimesh, image, kd, d: Path, stem: str = "visual") -> Path:
    """``stem``.obj (v, vt, vn, ``f v/vt/vn``) + ``stem``.mtl (Kd, map_Kd) + ``stem``.png in ``d``;
    returns the OBJ's path. The project's one textured-OBJ writer (the SDF cache, and the sample
    user meshes of station/objects/sample_meshes.py).

    What Drake's RenderEngineVtk (and Meshcat) read from an OBJ: tinyobjloader, one material,
    a PNG diffuse map, texture coordinates on every face corner, normals on every vertex."""
    v = np.asarray(mesh.vertices)
    uv = np.asarray(mesh.visual.uv, dtype=float)
    f = np.asarray(mesh.faces) + 1
    lines = [f"# {stem}.obj", f"mtllib {stem}.mtl", "usemtl textured"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    lines += [f"vt {a:.7g} {b:.7g}" for a, b in uv]
    lines += [f"vn {x:.6g} {y:.6g} {z:.6g}" for x, y, z in np.asarray(mesh.vertex_normals)]
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in f]
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    with atomic_path(d / f"{stem}.png") as tmp:
        tmp.write_bytes(buf.getvalue())
    write_text(d / f"{stem}.mtl", f"newmtl textured\nKa 0 0 0\nKd {kd[0]:.6g} {kd[1]:.6g} {kd[2]:.6g}\n"
                                  f"Ks 0.1 0.1 0.1\nNs 10\nd 1\nillum 2\nmap_Kd {stem}.png\n")
    write_text(d / f"{stem}.obj", "\n".join(lines) + "\n")
    return d / f"{stem}.obj"


def _texture(spec: ObjectSpec):
    """The spec's texture appearance if it still fits its visual mesh (same bounds), else None."""
    look = appearance_of(spec.visual_mesh)
    if look is None or look.kind != "texture" or look.mesh is None:
        return None
    if not np.allclose(look.mesh.bounds, spec.visual_mesh.bounds, atol=1e-6):
        return None        # the visual mesh was moved or scaled since: its texture no longer fits
    return look


def _inertia(spec: ObjectSpec):
    """(com, 3x3 inertia about the com) for the spec's mass, uniform density over the visual mesh
    (watertight: the mesh; else each disconnected part, open parts by their hulls)."""
    m = spec.visual_mesh
    vol = abs(float(m.volume))
    if m.is_watertight and vol > 0:
        com = np.asarray(m.center_mass)
        I = np.asarray(m.moment_inertia) * (spec.mass_kg / vol)
    else:
        vol, com, I = mass_properties(m)
        I = I * (spec.mass_kg / vol)
    return com, I


def write_object_sdf(spec: ObjectSpec, cache_dir: Path | None = None,
                     mu_static: float = DEFAULT_MU_STATIC, mu_dynamic: float = DEFAULT_MU_DYNAMIC,
                     hydroelastic_modulus: float | None = None) -> Path:
    """Write (once, cached by content) the OBJ files and a model SDF; return the SDF's folder."""
    root = Path(cache_dir) if cache_dir is not None else cache_root()
    look = _texture(spec)
    tex = look.texture_key() if look is not None else ""
    key = hashlib.sha256(f"{spec.content_hash()}|{spec.rgba}|{mu_static}|{mu_dynamic}|"
                         f"{hydroelastic_modulus}|{POINT_CONTACT_STIFFNESS_N_M}|{tex}".encode()).hexdigest()[:20]
    d = root / "sdf" / f"{spec.short_name.replace('/', '_')}-{key}"
    sdf = d / "model.sdf"
    if sdf.exists():
        return d
    d.mkdir(parents=True, exist_ok=True)
    if look is not None:
        write_textured_obj(look.mesh, look.image, look.base_rgba, d)
    else:
        _write_obj(spec.visual_mesh, d / "visual.obj")
    for i, p in enumerate(spec.collision_pieces):
        _write_obj(p, d / f"collision_{i:03d}.obj")
    com, I = _inertia(spec)
    r, g, b, a = spec.rgba
    # A textured OBJ brings its own material (MTL + PNG), which Drake's render engines use
    # before any diffuse of the SDF (they warn and ignore it): give none then.
    material = ("" if look is not None else
                f"        <material><diffuse>{r:g} {g:g} {b:g} {a:g}</diffuse></material>\n")
    hydro = ""
    if hydroelastic_modulus is not None:
        hydro = (f"<drake:compliant_hydroelastic/><drake:hydroelastic_modulus>"
                 f"{hydroelastic_modulus:g}</drake:hydroelastic_modulus>"
                 f"<drake:hunt_crossley_dissipation>1.0</drake:hunt_crossley_dissipation>")
    cols = "\n".join(
        f"""      <collision name="collision_{i:03d}">
        <geometry><mesh><uri>collision_{i:03d}.obj</uri><drake:declare_convex/></mesh></geometry>
        <drake:proximity_properties>
          <drake:mu_static>{mu_static:g}</drake:mu_static>
          <drake:mu_dynamic>{mu_dynamic:g}</drake:mu_dynamic>
          <drake:point_contact_stiffness>{POINT_CONTACT_STIFFNESS_N_M:g}</drake:point_contact_stiffness>{hydro}
        </drake:proximity_properties>
      </collision>""" for i in range(len(spec.collision_pieces)))
    text = f"""<?xml version="1.0"?>
<!-- {spec.name} (id {spec.object_id}, {spec.source}); written by station.objects.sdf -->
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
  <model name="__MODEL_NAME__">
    <link name="body">
      <inertial>
        <pose>{com[0]:.9g} {com[1]:.9g} {com[2]:.9g} 0 0 0</pose>
        <mass>{spec.mass_kg:.9g}</mass>
        <inertia>
          <ixx>{I[0, 0]:.9g}</ixx><ixy>{I[0, 1]:.9g}</ixy><ixz>{I[0, 2]:.9g}</ixz>
          <iyy>{I[1, 1]:.9g}</iyy><iyz>{I[1, 2]:.9g}</iyz><izz>{I[2, 2]:.9g}</izz>
        </inertia>
      </inertial>
      <visual name="visual">
        <geometry><mesh><uri>visual.obj</uri></mesh></geometry>
{material}      </visual>
{cols}
    </link>
  </model>
</sdf>
"""
    write_text(sdf, text)
    return d


def add_object_to_plant(plant, parser, spec: ObjectSpec, instance_name: str,
                        cache_dir: Path | None = None, *, mu_static: float = DEFAULT_MU_STATIC,
                        mu_dynamic: float = DEFAULT_MU_DYNAMIC,
                        hydroelastic_modulus: float | None = None):
    """Add `spec` to `plant` as model instance `instance_name` with one free body named "body".

    Visual: the visual OBJ with the spec's colour. Collision: one <mesh> with
    <drake:declare_convex/> per convex piece, friction mu_static / mu_dynamic (default 1.0 / 0.9);
    point contact unless `hydroelastic_modulus` (Pa) is given, which makes the pieces compliant
    hydroelastic. Inertia: uniform density over the visual mesh, scaled to spec.mass_kg.
    Files are written once under cache_dir (default cache_root()) keyed by content hash."""
    d = write_object_sdf(spec, cache_dir, mu_static, mu_dynamic, hydroelastic_modulus)
    text = (d / "model.sdf").read_text()
    name = safe_name(instance_name)
    if name != instance_name:
        raise ValueError(f"instance name {instance_name!r} may only hold letters, digits, - and _")
    # Mesh URIs are relative to the SDF; parse from a per-instance copy so the model name is ours.
    inst_sdf = d / f"instance_{name}.sdf"
    body = text.replace("__MODEL_NAME__", name)
    if not inst_sdf.exists() or inst_sdf.read_text() != body:
        write_text(inst_sdf, body)
    instances = parser.AddModels(str(inst_sdf))
    if len(instances) != 1:
        raise RuntimeError(f"{inst_sdf}: expected one model, got {len(instances)}")
    return instances[0]
