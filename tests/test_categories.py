"""Category generators (station.objects.categories) and the default dataset universe built on them."""

import json

import numpy as np
import pytest
import trimesh

from station.data import spec as dspec
from station.objects import HOUSEHOLD_NAMES, household_objects
from station.objects import spec as ospec
from station.objects.categories import (
    CATEGORIES,
    CATEGORY_ID_END,
    CATEGORY_MASS_RANGES,
    CATEGORY_SETS,
    category_id,
    category_object,
    decode_category_id,
    is_category_id,
)
from station.objects.categories.common import GRASP_MAX_M, support_contains_com
from station.objects.categories.real_scale import REAL_GRASP_MAX_M
from station.objects.spec import mesh_bytes

INDICES = (0, 1, 2)


def _bytes(o) -> bytes:
    return mesh_bytes(o.visual_mesh) + b"".join(mesh_bytes(p) for p in o.collision_pieces)


def _dist_to_pieces(pieces, pts):
    out = []
    for p in pieces:
        n = np.asarray(p.face_normals)
        d = np.einsum("ij,ij->i", n, np.asarray(p.triangles_center))
        out.append((pts @ n.T - d).max(axis=1))
    return np.min(np.stack(out), axis=0)


# ------------------------------------------------------------------------------------------------
def test_categories_and_id_scheme():
    assert set(CATEGORIES) >= set(HOUSEHOLD_NAMES) | {"mug", "can", "bottle", "box", "marker",
                                                      "clamp"}
    ids = [category_id(c, i) for c in CATEGORIES for i in (0, 1, 999)]
    assert len(set(ids)) == len(ids)
    assert all(ospec.CATEGORY_ID_BASE <= i < CATEGORY_ID_END <= 65_536 for i in ids)   # uint16 labels
    assert all(decode_category_id(category_id(c, i)) == (c, i) for c in CATEGORIES for i in (0, 7, 999))
    assert category_id("mug", 7) == 40_000 + 1000 * CATEGORIES.index("mug") + 7
    assert not is_category_id(ospec.CATEGORY_ID_BASE - 1) and not is_category_id(999)
    with pytest.raises(ValueError):
        category_id("mug", 1000)
    with pytest.raises(ValueError):
        category_object("teapot", 0)
    # station.data.spec repeats the id ranges (it stays light to import): they agree
    assert (dspec.HOUSEHOLD_ID_BASE, dspec.USER_ID_BASE, dspec.RANDOM_ID_BASE,
            dspec.CATEGORY_ID_BASE, dspec.CATEGORY_ID_STRIDE) == \
           (ospec.HOUSEHOLD_ID_BASE, ospec.USER_ID_BASE, ospec.RANDOM_ID_BASE,
            ospec.CATEGORY_ID_BASE, ospec.CATEGORY_ID_STRIDE)


@pytest.mark.parametrize("category", CATEGORIES)
def test_category_instances_are_valid_objects(category):
    lo, hi = CATEGORY_MASS_RANGES[category]
    household = {o.short_name: o for o in household_objects()}
    for index in INDICES:
        o = category_object(category, index, seed=0)
        assert o.name == f"category/{category}/{index:04d}" and o.source == f"category/{category}"
        assert o.object_id == category_id(category, index)
        g = o.generator
        assert (g["generator"], g["category"], g["index"], g["seed"]) == \
               (f"category/{category}", category, index, 0)
        json.dumps(g)                                                   # JSON-ready
        v = o.visual_mesh
        assert v.is_watertight and v.is_winding_consistent and v.volume > 5e-7
        np.testing.assert_allclose(v.center_mass, 0.0, atol=1e-6)
        assert all(p.is_convex and p.volume > 0 for p in o.collision_pieces)
        assert lo <= o.mass_kg <= hi
        assert 20 < o.mass_kg / v.volume < 8500
        ext = o.extents
        assert 0.02 < ext.max() <= 0.23 and np.hypot(ext[0], ext[1]) <= 0.30
        grasp = GRASP_MAX_M if category in CATEGORY_SETS[1] else REAL_GRASP_MAX_M
        assert (ext.min() < grasp or min(ext[:2]) < grasp
                or category in ("mug", "bowl", "tape_roll"))            # those: by the wall
        assert len(o.rgba) == 4 and all(0 <= c <= 1 for c in o.rgba)
        if category != "ball":
            assert support_contains_com(o, margin=0.0005)               # rests as modelled
        if category in household:                                       # never the fixed one
            assert abs(o.volume_m3 - household[category].volume_m3) > 1e-9
    # collision pieces follow the visual surface (hollow things stay hollow)
    o = category_object(category, 0, seed=0)
    pts, _ = trimesh.sample.sample_surface(o.visual_mesh, 400, seed=1)
    assert np.mean(np.abs(_dist_to_pieces(o.collision_pieces, pts)) < 0.002) > 0.97
    assert sum(p.volume for p in o.collision_pieces) < 1.3 * o.visual_mesh.volume


@pytest.mark.parametrize("category", CATEGORIES)
def test_category_instances_are_deterministic_and_distinct(category):
    a = category_object(category, 0, seed=0)
    again = category_object(category, 0, seed=0, cached=False)
    assert again is not a and _bytes(again) == _bytes(a)
    assert again.mass_kg == a.mass_kg and again.rgba == a.rgba and again.generator == a.generator
    b = category_object(category, 1, seed=0)
    other_seed = category_object(category, 0, seed=1, cached=False)
    assert _bytes(b) != _bytes(a) and _bytes(other_seed) != _bytes(a)
    assert b.generator["params"] != a.generator["params"]


# ------------------------------------------------------------------------------------------------
def test_object_spec_decodes_every_id_range():
    mug = dspec.object_spec(category_id("mug", 3), 0)
    assert mug is category_object("mug", 3, 0) and mug.name == "category/mug/0003"
    assert dspec.object_spec(category_id("clamp", 0), 5).generator["seed"] == 5
    r = dspec.object_spec(1007, 2)
    assert r.name == "random/000007" and r.generator == {"generator": "random", "index": 7, "seed": 2}
    h = dspec.object_spec(1, 0)
    assert h.source == "household" and h.generator == {"generator": "household", "name": h.short_name}
    for bad in (150, 0, CATEGORY_ID_END, 70_000):
        with pytest.raises(ValueError):
            dspec.object_spec(bad, 0)
    assert [dspec.object_kind(i) for i in (3, 150, 1000, 40_000)] == \
           ["household", "user", "random", "category"]


@pytest.mark.parametrize("category_set", dspec.CATEGORY_SET_IDS)
def test_default_dataset_has_no_household_nor_user_object(category_set):
    cfg = dspec.GenConfig(out="unused", category_set=category_set)
    assert cfg.objects == "categories" and cfg.max_objects == 10
    classes = CATEGORY_SETS[category_set]
    hh, gen, test = dspec.object_universe(cfg)
    assert hh == [] and len(gen) == len(set(gen)) == cfg.random_pool + cfg.category_pool * len(classes)
    assert all(i >= ospec.RANDOM_ID_BASE for i in gen)                  # no household, no user id
    for c, ids in dspec.category_ids(cfg).items():                      # each category split 1/5
        assert len([i for i in ids if i in test]) == round(cfg.category_pool * cfg.test_fraction)
    seen, counts, n_test = set(), [], 0
    for s in range(200):
        is_test, ids = dspec.scene_plan(cfg, s, (hh, gen, test))
        assert len(ids) == len(set(ids)) <= 10
        assert all(i >= ospec.RANDOM_ID_BASE for i in ids)
        assert all((i in test) == is_test for i in ids)                 # object-wise split
        seen |= set(ids)
        counts.append(len(ids))
        n_test += is_test
    assert dspec.scene_plan(cfg, 17) == dspec.scene_plan(cfg, 17, (hh, gen, test))
    assert max(counts) == 10 and min(counts) == 0 and 20 < n_test < 65
    kinds = {dspec.object_kind(i) for i in seen}
    assert kinds == {"category", "random"}
    assert {decode_category_id(i)[0] for i in seen if is_category_id(i)} == set(classes)
    # the specs behind a default scene: category instances and random shapes only
    _, ids = next(p for p in (dspec.scene_plan(cfg, s, (hh, gen, test)) for s in range(50))
                  if len(p[1]) >= 6)
    assert all(dspec.object_spec(i, cfg.seed).source.split("/")[0] in ("category", "random")
               for i in ids)


def test_version_1_modes_keep_their_scenes():
    """household / random / mixed keep 0..5 objects: max_objects 10 (the new default) plans the
    same scenes as the old default of 5."""
    for mode in ("household", "random", "mixed"):
        new = dspec.GenConfig(out="unused", seed=3, objects=mode)
        old = dspec.GenConfig(out="unused", seed=3, objects=mode, max_objects=5,
                              category_pool=1, category_fraction=0.0)
        un, uo = dspec.object_universe(new), dspec.object_universe(old)
        assert un == uo
        assert all(dspec.scene_plan(new, s, un) == dspec.scene_plan(old, s, uo) for s in range(60))
    hh, rr, test = dspec.object_universe(dspec.GenConfig(out="unused", seed=3, objects="mixed"))
    assert len([i for i in hh if i in test]) == 2 and len([i for i in rr if i in test]) == 200
    with pytest.raises(ValueError):
        dspec.object_universe(dspec.GenConfig(out="unused", random_pool=40_000))


# ------------------------------------------------------------------------------------------------
def test_one_instance_of_each_category_parses_and_rests_in_drake(tmp_path):
    """Through add_object_to_plant + Parser; dropped 5 mm onto a table (point contact, SAP, 1 ms),
    each comes to rest in its modelled pose."""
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

    from station.objects import add_object_to_plant
    b = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001,
                                                      discrete_contact_approximation="sap"), b)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.05]),
                                    Box(3, 3, 0.1), "table", CoulombFriction(0.8, 0.6))
    parser = Parser(plant)
    specs = [category_object(c, 0, seed=0) for c in CATEGORIES]
    for c in ("large_box", "large_can", "large_bottle"):    # these rest two ways: the other too
        first = specs[CATEGORIES.index(c)].generator["params"]["resting"]
        specs.append(next(o for o in (category_object(c, i, seed=0) for i in range(1, 12))
                          if o.generator["params"]["resting"] != first))
    insts = [add_object_to_plant(plant, parser, s, f"o{i}", cache_dir=tmp_path)
             for i, s in enumerate(specs)]
    plant.Finalize()
    bodies = [plant.get_body(plant.GetBodyIndices(i)[0]) for i in insts]
    for s, body in zip(specs, bodies):
        assert body.default_mass() == pytest.approx(s.mass_kg)
        assert len(plant.GetCollisionGeometriesForBody(body)) == len(s.collision_pieces)
        assert np.all(np.linalg.eigvalsh(body.default_rotational_inertia().CopyToFullMatrix3()) > 0)
    sim = Simulator(b.Build())
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    for i, (s, body) in enumerate(zip(specs, bodies)):
        xy = [(i % 4) * 0.35 - 0.6, (i // 4) * 0.35 - 0.6]
        plant.SetFreeBodyPose(pc, body, RigidTransform(RollPitchYaw(0, 0, 0.7 * i),
                                                       [*xy, -s.bottom_z + 0.005]))
    sim.AdvanceTo(1.0)
    for s, body in zip(specs, bodies):
        X = plant.EvalBodyPoseInWorld(pc, body)
        tilt = np.degrees(np.arccos(np.clip(X.rotation().matrix()[2, 2], -1, 1)))
        assert tilt < 5.0, (s.name, tilt)
        assert abs(X.translation()[2] - (-s.bottom_z)) < 0.002, s.name
        assert np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(pc, body).translational()) < 0.02
