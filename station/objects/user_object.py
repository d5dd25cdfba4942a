"""What a user's ``--objects`` entry names: ``PATH`` or ``NAME=PATH``, the object's name and, when
a model file beside the mesh declares it, its real mass.

Scanned-object sets keep one folder per object with the same file names in each (YCB:
``textured_simple_reoriented.obj``, Google Scanned Objects: ``meshes/model.obj``), so a generic
file stem gives way to the folder's name. Their packagings also carry the measured mass in a
``model.urdf`` / ``model.sdf`` next to the mesh; a density estimate is only the fallback.
"""
from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from station.objects.spec import safe_name

# File stems that say nothing about the object (the folder's name is used instead).
GENERIC_STEM = re.compile(r"^(model|mesh|meshes|object|scene|untitled|textured.*|collision.*|"
                          r"google_16k|nontextured.*|poisson.*|tsdf.*)$", re.IGNORECASE)
# Folders that hold the mesh inside an object's folder (GSO: <object>/meshes/model.obj).
GENERIC_FOLDER = re.compile(r"^(meshes|mesh|models|google_16k|poisson|tsdf|textured)$", re.IGNORECASE)
MODEL_SUFFIXES = (".urdf", ".sdf")


@dataclass(frozen=True)
class UserObject:
    """One mesh file as an object: its path, its name, and the mass a model file gave (or None)."""

    path: Path
    name: str
    mass_kg: float | None = None
    mass_from: str = ""                   # the model file the mass was read from


def split_entry(entry) -> tuple[str | None, Path]:
    """``NAME=PATH`` -> (NAME, PATH); a plain path (even one holding '=') -> (None, PATH)."""
    text = os.fspath(entry)
    if "=" in text and not Path(text).expanduser().exists():
        name, _, path = text.partition("=")
        if name and path:
            return name, Path(path).expanduser()
    return None, Path(text).expanduser()


def object_name(path: Path) -> str:
    """The file stem, or the object folder's name when the stem is generic."""
    if not GENERIC_STEM.match(path.stem):
        return safe_name(path.stem) or "mesh"
    folder = path.resolve().parent
    while GENERIC_FOLDER.match(folder.name) and folder.parent != folder:
        folder = folder.parent
    return safe_name(folder.name) or safe_name(path.stem) or "mesh"


def _declared_mass(model: Path, mesh: Path) -> float | None:
    """The mass of the one link of ``model`` whose geometry names ``mesh``'s file (or of its only
    link with an inertial when none names it); None when the file says nothing usable."""
    try:
        root = ET.parse(model).getroot()
    except (ET.ParseError, OSError):
        return None
    links = [el for el in root.iter("link")]
    named, massive = [], []
    for link in links:
        mass = _link_mass(link)
        if mass is None:
            continue
        massive.append(mass)
        refs = [el.get("filename") or (el.findtext("uri") or "") for el in link.iter("mesh")]
        if any(Path(r.strip()).name == mesh.name for r in refs if r):
            named.append(mass)
    found = named or massive
    return found[0] if len(found) == 1 else None


def _link_mass(link) -> float | None:
    inertial = link.find("inertial")
    if inertial is None:
        return None
    el = inertial.find("mass")
    text = None if el is None else (el.get("value") or el.text)
    try:
        mass = float(text)
    except (TypeError, ValueError):
        return None
    return mass if 0.0 < mass < 1e3 else None


def sidecar_mass(mesh: Path) -> tuple[float, Path] | None:
    """(mass, model file) from a URDF / SDF beside ``mesh`` (or one folder up, for a mesh kept in
    a ``meshes/`` folder) that declares it; None when there is none or it is ambiguous."""
    folders = [mesh.parent]
    if GENERIC_FOLDER.match(mesh.parent.name):
        folders.append(mesh.parent.parent)
    for folder in folders:
        models = sorted(p for p in folder.iterdir() if p.suffix.lower() in MODEL_SUFFIXES) \
            if folder.is_dir() else []
        masses = {(m, f) for f in models if (m := _declared_mass(f, mesh)) is not None}
        if len({m for m, _ in masses}) == 1:
            return min(masses, key=lambda mf: str(mf[1]))
    return None


def user_object(entry) -> UserObject:
    """The ``UserObject`` an ``--objects`` entry (``PATH`` or ``NAME=PATH``) stands for."""
    if isinstance(entry, UserObject):
        return entry
    name, path = split_entry(entry)
    found = sidecar_mass(path) if path.is_file() else None
    return UserObject(path, safe_name(name) if name else object_name(path),
                      None if found is None else found[0], "" if found is None else found[1].name)
