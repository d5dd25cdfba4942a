"""Mesh files like the ones users bring, written on demand: the soak's ``user`` objects and the tests'.

``write_user_mesh_files(folder, seed=0)`` writes one file per kind (:data:`KINDS`) and returns
``{kind: path}``:

* ``seams``: an OBJ capsule cut open at every face (a vertex per face corner, like a scan or a
  textured export) with two faces missing: welded it is still open, so its mass is its hull's;
* ``parts``: a PLY with two disconnected bodies (a box and a cylinder 8 mm apart) and vertex
  colours: one rigid body, its collision the union of both parts' pieces;
* ``textured``: an OBJ + MTL + PNG box with texture coordinates (a two-colour checker), written
  by the one textured-OBJ writer (station/objects/sdf.py), with a white diffuse (Kd 1) as a
  modelling tool writes it;
* ``glb``: a binary glTF block 6 x 4 x 3 cm whose 4 cm side is glTF's up (+Y);
* ``mm``: an STL box 70 x 35 x 30 in millimetres.

Everything is seeded by ``seed`` (sizes vary by a few millimetres between seeds).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from station.objects.sdf import write_textured_obj

KINDS = ("seams", "parts", "textured", "glb", "mm")


def _checker(n: int = 64, cells: int = 4, a=(200, 40, 40), b=(40, 60, 200)):
    from PIL import Image

    i, j = np.indices((n, n)) // (n // cells)
    img = np.where(((i + j) % 2 == 0)[..., None], np.array(a, np.uint8), np.array(b, np.uint8))
    return Image.fromarray(img.astype(np.uint8))


def _box_with_uv(extents) -> trimesh.Trimesh:
    """A box with a vertex per face corner and uvs spanning [0, 1] on each side."""
    box = trimesh.creation.box(extents)
    box.unmerge_vertices()
    v = np.asarray(box.vertices)
    n = np.asarray(box.face_normals)
    uv = np.zeros((len(v), 2))
    for f, face in enumerate(box.faces):
        ax = int(np.argmax(np.abs(n[f])))
        u_ax, v_ax = [k for k in range(3) if k != ax]
        for c in face:
            uv[c] = [(v[c, u_ax] / extents[u_ax]) + 0.5, (v[c, v_ax] / extents[v_ax]) + 0.5]
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=_checker())
    return box


def write_user_mesh_files(folder, seed: int = 0, kinds=KINDS) -> dict[str, Path]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(int(seed))
    j = lambda x: float(x) * (1.0 + rng.uniform(-0.08, 0.08))
    out: dict[str, Path] = {}
    for kind in kinds:
        if kind == "seams":
            m = trimesh.creation.capsule(height=j(0.05), radius=j(0.02), count=[16, 16])
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
            m.unmerge_vertices()                       # every face its own vertices (seams)
            m.update_faces(np.arange(len(m.faces)) > 1)  # two faces missing: open after welding
            m.remove_unreferenced_vertices()
            p = folder / f"scan_seams_{seed}.obj"
            m.export(p)
        elif kind == "parts":
            a = trimesh.creation.box((j(0.04), j(0.035), j(0.04)))
            b = trimesh.creation.cylinder(radius=j(0.016), height=j(0.04))
            b.apply_translation([0.02 + 0.016 + 0.008, 0, 0])
            a.visual.vertex_colors = [30, 160, 60, 255]
            b.visual.vertex_colors = [230, 200, 40, 255]
            m = trimesh.util.concatenate([a, b])
            p = folder / f"two_parts_{seed}.ply"
            m.export(p)
        elif kind == "textured":
            box = _box_with_uv((j(0.06), j(0.04), j(0.045)))
            p = write_textured_obj(box, box.visual.material.image, (1.0, 1.0, 1.0), folder,
                                   stem=f"textured_box_{seed}")
        elif kind == "glb":
            m = trimesh.creation.box((j(0.06), j(0.04), j(0.03)))   # y (4 cm) is glTF's up
            p = folder / f"y_up_block_{seed}.glb"
            m.export(p)
        elif kind == "mm":
            m = trimesh.creation.box((j(70.0), j(35.0), j(30.0)))
            p = folder / f"millimetre_box_{seed}.stl"
            m.export(p)
        else:
            raise ValueError(f"unknown user mesh kind {kind!r}; choose from {KINDS}")
        out[kind] = p
    return out
