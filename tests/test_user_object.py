"""User object entries: NAME=PATH, folder names for generic stems, real masses from model files."""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh

from station.objects import load_user_meshes
from station.objects.user_object import object_name, split_entry, user_object

YCB = Path(__file__).resolve().parents[2] / "shared" / "ycb_dev"

URDF = """<?xml version="1.0"?>
<robot name="model.urdf"><link name="baseLink">
  <inertial><origin xyz="0 0 0"/><mass value="{mass}"/>
    <inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
  <visual><geometry><mesh filename="{mesh}" scale="1 1 1"/></geometry></visual>
</link></robot>
"""


@pytest.fixture(autouse=True)
def _cache_env(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("GRASP_STATION_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


def _box(folder: Path, stem: str = "textured_simple_reoriented") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.obj"
    trimesh.creation.box(extents=(0.05, 0.04, 0.03)).export(path)
    return path


def test_generic_stems_take_the_folder_name(tmp_path):
    assert object_name(_box(tmp_path / "YcbBanana")) == "YcbBanana"
    assert object_name(_box(tmp_path / "Mug_7" / "meshes", "model")) == "Mug_7"
    assert object_name(_box(tmp_path / "x", "collision_vhacd")) == "x"
    assert object_name(_box(tmp_path / "x", "my cup")) == "my_cup"


def test_name_equals_path(tmp_path):
    path = _box(tmp_path / "a")
    assert split_entry(f"cup={path}") == ("cup", path)
    assert split_entry(str(path)) == (None, path)
    odd = _box(tmp_path / "b=c", "model")              # a real path holding '=' stays a path
    assert split_entry(str(odd)) == (None, odd)
    spec, = load_user_meshes([f"cup={path}"])
    assert spec.name == "user/cup"


def test_mass_from_a_model_file_beside_the_mesh(tmp_path):
    path = _box(tmp_path / "YcbThing")
    (tmp_path / "YcbThing" / "model.urdf").write_text(URDF.format(mass=0.404, mesh=path.name))
    obj = user_object(path)
    assert (obj.mass_kg, obj.mass_from) == (0.404, "model.urdf")
    spec, = load_user_meshes([path])
    assert spec.mass_kg == pytest.approx(0.404)
    assert any("0.404 kg from model.urdf" in n for n in spec.notices)


def test_mass_estimated_without_a_model_file_and_said(tmp_path):
    path = _box(tmp_path / "plain")
    spec, = load_user_meshes([path], density_kg_m3=500.0)
    assert spec.mass_kg == pytest.approx(500.0 * 0.05 * 0.04 * 0.03, rel=1e-6)
    assert any("estimated from its volume" in n for n in spec.notices)


def test_unusable_model_files_fall_back_to_the_estimate(tmp_path):
    path = _box(tmp_path / "bad")
    (tmp_path / "bad" / "model.urdf").write_text("<robot><link name='a'><inertial>"
                                                 "<mass value='heavy'/></inertial></link></robot>")
    (tmp_path / "bad" / "other.sdf").write_text("not xml <")
    assert user_object(path).mass_kg is None


def test_two_models_that_disagree_give_no_mass(tmp_path):
    path = _box(tmp_path / "two")
    for name, mass in (("a.urdf", 0.1), ("b.urdf", 0.2)):
        (tmp_path / "two" / name).write_text(URDF.format(mass=mass, mesh="elsewhere.obj"))
    assert user_object(path).mass_kg is None


@pytest.mark.skipif(not YCB.is_dir(), reason=f"{YCB} (scanned YCB objects) is not on this machine")
def test_ycb_folders_give_names_and_real_masses():
    obj = user_object(YCB / "YcbPowerDrill" / "textured_simple_reoriented.obj")
    assert (obj.name, obj.mass_kg) == ("YcbPowerDrill", pytest.approx(0.895))
    assert user_object(YCB / "YcbHammer" / "collision_vhacd.obj").name == "YcbHammer"


def test_a_nearly_convex_scan_collides_as_its_hull_in_few_pieces(tmp_path):
    """A 102 mm x 140 mm can: one hull, cut to at most half its height (9 pieces, not V-HACD's
    24 cut to 4 cm: 89); a hull-only file's convex parts are used as they are."""
    can = trimesh.creation.cylinder(radius=0.051, height=0.14, sections=48)
    path = tmp_path / "can" / "model.obj"
    path.parent.mkdir()
    can.export(path)
    spec, = load_user_meshes([path])
    assert len(spec.collision_pieces) <= 12
    assert max(max(p.extents) for p in spec.collision_pieces) <= 0.07 + 1e-9
    hulls = trimesh.util.concatenate([trimesh.creation.box(extents=(0.1, 0.03, 0.03)),
                                      trimesh.creation.box(extents=(0.03, 0.03, 0.1))
                                      .apply_translation((0.2, 0.0, 0.0))])
    hull_file = tmp_path / "hammer" / "collision_vhacd.obj"
    hull_file.parent.mkdir()
    hulls.export(hull_file)
    spec, = load_user_meshes([hull_file])
    assert any("convex hull" in n for n in spec.notes) and len(spec.collision_pieces) <= 8
    assert spec.name == "user/hammer"
