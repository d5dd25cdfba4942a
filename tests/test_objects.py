"""Tests for station/objects: household set, random generator, user meshes, Drake parsing."""

import logging

import numpy as np
import pytest
import trimesh

from station.objects import (
    HOUSEHOLD_MASS_RANGES,
    HOUSEHOLD_NAMES,
    ObjectSpec,
    add_object_to_plant,
    household_objects,
    load_user_meshes,
    random_objects,
    resolve_objects,
    write_object_sdf,
)
from station.objects.random_shapes import _obb_extents

NON_CONVEX = ("banana", "glasses", "tape_roll", "screwdriver", "stapler", "spoon", "bowl",
              "scissors")


def _signed_dist_to_piece(piece: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    """Max over the hull's facet planes: exact inside (<= 0), a lower bound on the distance outside."""
    hull = piece.convex_hull
    n = np.asarray(hull.face_normals)
    d = np.einsum("ij,ij->i", n, np.asarray(hull.triangles_center))
    return (pts @ n.T - d).max(axis=1)


def _dist_to_pieces(pieces, pts):
    return np.min(np.stack([_signed_dist_to_piece(p, pts) for p in pieces]), axis=0)


@pytest.fixture(scope="module")
def household():
    return {o.short_name: o for o in household_objects()}


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASP_STATION_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


# ------------------------------------------------------------------------------------------------
def test_household_set_is_the_papers_ten(household):
    assert set(HOUSEHOLD_NAMES) >= {"banana", "glasses", "ball", "tape_roll", "screwdriver",
                                    "stapler", "spoon", "bowl", "scissors", "mouse"}
    ids = [o.object_id for o in household.values()]
    assert len(set(ids)) == len(ids) and all(1 <= i <= 99 for i in ids)
    assert all(o.source == "household" and o.name == f"household/{k}" for k, o in household.items())


@pytest.mark.parametrize("name", HOUSEHOLD_NAMES)
def test_household_object_valid(household, name):
    o = household[name]
    v = o.visual_mesh
    assert v.is_watertight and v.is_winding_consistent
    assert v.volume > 1e-6                                      # > 1 cm^3, outward normals
    np.testing.assert_allclose(v.center_mass, 0.0, atol=1e-6)  # O at the centre of mass
    lo, hi = HOUSEHOLD_MASS_RANGES[name]
    assert lo <= o.mass_kg <= hi
    density = o.mass_kg / v.volume
    assert 200 < density < 8500, density
    ext = o.extents
    assert 0.03 <= ext.max() <= 0.25
    # graspable from above by a 110 mm gripper: some horizontal dimension below ~9 cm
    assert min(ext[0], ext[1]) < 0.09 or ext.min() < 0.09
    assert ext[2] < 0.09
    assert len(o.rgba) == 4 and all(0 <= c <= 1 for c in o.rgba)
    for p in o.collision_pieces:
        assert p.is_convex and p.volume > 0


@pytest.mark.parametrize("name", HOUSEHOLD_NAMES)
def test_household_normals_point_outward(household, name):
    m = household[name].visual_mesh
    pts, fi = trimesh.sample.sample_surface(m, 200, seed=2)
    outside = ~m.contains(pts + 0.0015 * m.face_normals[fi])
    assert outside.mean() > 0.93                         # thin crevices (temples, blades) aside


@pytest.mark.parametrize("name", [n for n in HOUSEHOLD_NAMES if n != "ball"])
def test_household_object_rests_stably(household, name):
    """The centre of mass projects inside the support polygon (the points touching the table)."""
    o = household[name]
    v = np.asarray(o.visual_mesh.vertices)
    touching = v[v[:, 2] < o.bottom_z + 1e-3][:, :2]
    assert len(touching) >= 3
    from scipy.spatial import ConvexHull, Delaunay
    hull = ConvexHull(touching)
    tri = Delaunay(touching[hull.vertices])
    assert tri.find_simplex([[0.0, 0.0]])[0] >= 0, "centre of mass outside the support polygon"


@pytest.mark.parametrize("name", NON_CONVEX)
def test_collision_pieces_follow_the_surface(household, name):
    o = household[name]
    assert len(o.collision_pieces) > 1
    pts, _ = trimesh.sample.sample_surface(o.visual_mesh, 1500, seed=1)
    d = _dist_to_pieces(o.collision_pieces, pts)
    assert np.mean(np.abs(d) < 0.002) > 0.98
    # and the pieces are not much larger than the object (no single hull)
    assert sum(p.volume for p in o.collision_pieces) < 1.3 * o.visual_mesh.volume
    hull_vol = o.visual_mesh.convex_hull.volume
    if name in ("bowl", "tape_roll", "glasses", "scissors", "spoon", "banana"):
        assert o.visual_mesh.volume < 0.8 * hull_vol


def test_hollow_objects_stay_hollow(household):
    bowl = household["bowl"]
    inside_bowl = np.array([[0.0, 0.0, bowl.bottom_z + 0.03]])
    assert _dist_to_pieces(bowl.collision_pieces, inside_bowl)[0] > 0.01
    assert not bowl.visual_mesh.contains(inside_bowl)[0]
    tape = household["tape_roll"]
    c = np.array([[0.0, 0.0, 0.0]])
    assert _dist_to_pieces(tape.collision_pieces, c)[0] > 0.03
    g = household["glasses"]
    v = np.asarray(g.visual_mesh.vertices)
    # the lens openings: points at the centres of the two rims
    for x in (-0.033, 0.033):                               # rims at x = +-33 mm, 40 mm tall
        p = np.array([[x, v[:, 1].min() + 0.012, g.bottom_z + 0.003]])
        assert _dist_to_pieces(g.collision_pieces, p)[0] > 0.005


# ------------------------------------------------------------------------------------------------
def _same(a: ObjectSpec, b: ObjectSpec):
    return (a.name == b.name and a.object_id == b.object_id and a.mass_kg == b.mass_kg
            and a.rgba == b.rgba and np.array_equal(a.visual_mesh.vertices, b.visual_mesh.vertices)
            and len(a.collision_pieces) == len(b.collision_pieces))


def test_random_objects_deterministic_and_distinct():
    a = random_objects(6, seed=7)
    b = random_objects(6, seed=7)
    assert all(_same(x, y) for x, y in zip(a, b))
    c = random_objects(2, seed=7, start_index=3)
    assert _same(c[0], a[3]) and _same(c[1], a[4])
    assert [o.object_id for o in a] == [1000 + i for i in range(6)]
    assert [o.name for o in a] == [f"random/{i:06d}" for i in range(6)]
    vols = [round(o.volume_m3, 9) for o in a]
    assert len(set(vols)) == len(vols)
    other = random_objects(6, seed=8)
    assert not any(np.isclose(x.volume_m3, y.volume_m3) for x, y in zip(a, other))


def test_random_objects_sizes_and_validity():
    for o in random_objects(25, seed=3, start_index=500):
        assert o.source == "random"
        assert o.visual_mesh.is_watertight and o.visual_mesh.volume > 0
        e = _obb_extents(o.visual_mesh)
        assert 0.03 - 1e-6 <= e[2] <= 0.15 + 1e-6
        assert 0.015 - 1e-6 <= e[0] <= 0.08 + 1e-6          # a graspable side
        assert 0.02 <= o.mass_kg <= 0.8
        assert all(p.is_convex for p in o.collision_pieces)
        pts, _ = trimesh.sample.sample_surface(o.visual_mesh, 300, seed=0)
        assert np.mean(np.abs(_dist_to_pieces(o.collision_pieces, pts)) < 0.002) > 0.97


# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def torus_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("meshes")
    t = trimesh.creation.torus(major_radius=0.04, minor_radius=0.012, major_sections=32,
                               minor_sections=12)
    t.apply_translation([0.3, -0.2, 0.1])                   # off-centre: loading recentres it
    p = d / "torus.obj"
    t.export(p)
    return p, t


def test_user_mesh_torus(torus_file, cache):
    path, t = torus_file
    (o,) = load_user_meshes([path], density_kg_m3=500.0)
    assert o.source == "user" and o.name == "user/torus" and 100 <= o.object_id <= 999
    assert o.mass_kg == pytest.approx(500.0 * t.volume, rel=1e-3)
    np.testing.assert_allclose(o.visual_mesh.center_mass, 0.0, atol=1e-6)
    assert any("watertight mesh volume" in n for n in o.notes)
    assert len(o.collision_pieces) > 1                      # decomposed, not a single hull
    assert _dist_to_pieces(o.collision_pieces, np.zeros((1, 3)))[0] > 0.01   # the hole is open
    pts, _ = trimesh.sample.sample_surface(o.visual_mesh, 1000, seed=0)
    assert np.mean(np.abs(_dist_to_pieces(o.collision_pieces, pts)) < 0.004) > 0.9
    # cached: the second load does not decompose again
    (o2,) = load_user_meshes([path], density_kg_m3=500.0)
    assert any("cached" in n for n in o2.notes)


def test_user_mesh_scale(torus_file, cache):
    path, t = torus_file
    (o,) = load_user_meshes(str(path), scale=0.5)
    np.testing.assert_allclose(o.extents, t.extents * 0.5, rtol=1e-6)
    assert o.mass_kg == pytest.approx(600.0 * t.volume * 0.125, rel=1e-3)


def test_user_mesh_not_watertight_uses_hull(tmp_path, cache, caplog):
    box = trimesh.creation.box([0.05, 0.04, 0.03])
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2])   # one side missing
    p = tmp_path / "open_box.stl"
    open_box.export(p)
    with caplog.at_level(logging.INFO, logger="station.objects"):
        (o,) = load_user_meshes([p], density_kg_m3=1000.0)
    assert o.mass_kg == pytest.approx(1000.0 * 0.05 * 0.04 * 0.03, rel=1e-3)
    assert any("convex hull" in n for n in o.notes)
    (rec,) = [r for r in caplog.records if "mass" in r.getMessage()]
    # a log line at INFO (a library never prints: spawned workers would say it once each); the
    # user hears it from the spec's notices, which the command line says once per run
    assert rec.levelno == logging.INFO and "not watertight" in rec.getMessage()
    assert any("not watertight" in n for n in o.notices)


def _seamed_obj(path, lid: bool):
    """A textured can exported like a glTF scan: every triangle has its own three vertices (uv
    seams everywhere), so the file's surface is open at every edge until welded."""
    can = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=24)
    keep = np.ones(len(can.faces), bool) if lid else ~(can.face_normals[:, 2] > 0.5)
    tri = can.triangles[keep].reshape(-1, 3)
    uv = np.random.default_rng(0).uniform(0.0, 1.0, (len(tri), 2))
    m = trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3),
                        visual=trimesh.visual.TextureVisuals(uv=uv), process=False)
    assert not m.is_watertight
    m.export(path)
    assert "vt " in path.read_text()
    return can


@pytest.mark.parametrize("lid", [True, False], ids=["closed", "open"])
def test_user_mesh_with_texture_seams_parses_and_renders(tmp_path, cache, caplog, lid):
    """Split vertices are welded before the watertight test, and the visual OBJ always has
    normals, so Drake's render engine accepts it (it threw "OBJ has no normals" before)."""
    from pydrake.geometry import MakeRenderEngineVtk, RenderEngineVtkParams
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder
    path = tmp_path / "can.obj"
    can = _seamed_obj(path, lid)
    with caplog.at_level(logging.INFO, logger="station.objects"):
        (o,) = load_user_meshes([path], density_kg_m3=1000.0)
    (rec,) = [r for r in caplog.records if "mass" in r.getMessage()]
    if lid:                                   # welded: closed again, mass from its own volume
        assert o.visual_mesh.is_watertight
        assert o.mass_kg == pytest.approx(1000.0 * can.volume, rel=1e-6)
        assert "welded mesh" in rec.getMessage() and rec.levelno == logging.INFO
    else:                                     # a can without its lid: hull volume, warned
        assert not o.visual_mesh.is_watertight
        assert o.mass_kg == pytest.approx(1000.0 * can.volume, rel=1e-6)
        assert "convex hull" in rec.getMessage() and rec.levelno == logging.INFO
        assert any("not watertight" in n for n in o.notices)
    d = write_object_sdf(o, cache_dir=cache)
    obj = (d / "visual.obj").read_text()
    assert obj.count("\nvn ") == obj.count("\nv ")
    b = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(b, 0.001)
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    inst = add_object_to_plant(plant, Parser(plant), o, "can", cache_dir=cache)
    plant.Finalize()
    b.Build()
    (bi,) = plant.GetBodyIndices(inst)
    assert plant.get_body(bi).default_mass() == pytest.approx(o.mass_kg)


def test_user_mesh_errors_name_the_file(tmp_path, cache):
    missing = tmp_path / "nope.obj"
    with pytest.raises(FileNotFoundError, match="nope.obj"):
        load_user_meshes([missing])
    broken = tmp_path / "broken.stl"
    broken.write_bytes(b"solid x\n facet normal garbage\n not a mesh \x00\x01\x02")
    with pytest.raises(ValueError, match="broken.stl"):
        load_user_meshes([broken])
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(ValueError, match="empty.obj"):
        load_user_meshes([empty])
    bad_ply = tmp_path / "junk.ply"
    bad_ply.write_text("ply\nformat ascii 1.0\nelement vertex 99\nend_header\n1 2\n")
    with pytest.raises(ValueError, match="junk.ply"):
        load_user_meshes([bad_ply])


def test_resolve_objects(torus_file, cache):
    h3 = resolve_objects("household", 3, seed=1)
    assert len(h3) == 3 and len({o.name for o in h3}) == 3
    assert [o.name for o in resolve_objects("household", 3, seed=1)] == [o.name for o in h3]
    assert len(resolve_objects("household", 12, seed=0)) == 10
    r = resolve_objects("random", 2, seed=4)
    assert [o.object_id for o in r] == [1000, 1001]
    u = resolve_objects([str(torus_file[0])], 3, seed=0)
    assert len(u) == 3 and all(o.name == "user/torus" for o in u)


def test_with_rgba(household):
    o = household["ball"].with_rgba((1, 0, 0))
    assert o.rgba == (1.0, 0.0, 0.0, 1.0) and household["ball"].rgba != o.rgba
    assert o.visual_mesh is household["ball"].visual_mesh


# ------------------------------------------------------------------------------------------------
def test_add_object_to_plant(household, tmp_path):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder
    plant, _ = AddMultibodyPlantSceneGraph(DiagramBuilder(), 0.001)
    parser = Parser(plant)
    specs = [household["bowl"], household["banana"], household["bowl"]] + random_objects(1, 0)
    insts = [add_object_to_plant(plant, parser, s, f"object_{i}", cache_dir=tmp_path)
             for i, s in enumerate(specs)]
    plant.Finalize()
    assert len(set(int(i) for i in insts)) == len(specs)
    for s, inst in zip(specs, insts):
        (bi,) = plant.GetBodyIndices(inst)
        body = plant.get_body(bi)
        assert body.is_floating_base_body()
        assert body.default_mass() == pytest.approx(s.mass_kg)
        assert len(plant.GetCollisionGeometriesForBody(body)) == len(s.collision_pieces)
        I = body.default_rotational_inertia().CopyToFullMatrix3()
        assert np.all(np.linalg.eigvalsh(I) > 0)
    # the files are cached by content: one folder per distinct spec
    assert len(list((tmp_path / "sdf").iterdir())) == 3


def test_household_objects_settle_on_a_table(household, tmp_path):
    """Dropped 5 mm above a table (point contact, SAP, 1 ms), each object comes to rest upright."""
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import (
        AddMultibodyPlant,
        CoulombFriction,
        MultibodyPlantConfig,
    )
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    b = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001,
                                                      discrete_contact_approximation="sap"), b)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.05]),
                                    Box(2, 2, 0.1), "table", CoulombFriction(0.8, 0.6))
    parser = Parser(plant)
    specs = list(household.values())
    insts = [add_object_to_plant(plant, parser, s, f"o{i}", cache_dir=tmp_path)
             for i, s in enumerate(specs)]
    plant.Finalize()
    sim = Simulator(b.Build())
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    bodies = [plant.get_body(plant.GetBodyIndices(i)[0]) for i in insts]
    for i, (s, body) in enumerate(zip(specs, bodies)):
        xy = [(i % 5) * 0.3 - 0.6, (i // 5) * 0.3 - 0.15]
        plant.SetFreeBodyPose(pc, body, RigidTransform(RollPitchYaw(0, 0, 0.7 * i),
                                                       [*xy, -s.bottom_z + 0.005]))
    sim.AdvanceTo(1.0)
    for s, body in zip(specs, bodies):
        X = plant.EvalBodyPoseInWorld(pc, body)
        tilt = np.degrees(np.arccos(np.clip(X.rotation().matrix()[2, 2], -1, 1)))
        assert tilt < 5.0, (s.name, tilt)
        assert abs(X.translation()[2] - (-s.bottom_z)) < 0.002, s.name
        assert np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(pc, body).translational()) < 0.02
