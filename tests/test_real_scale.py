"""YCB-scale category generators (station.objects.categories.real_scale) and the category sets
that keep the datasets made before them drawing what they drew."""

import json

import numpy as np
import pytest

from station.data import generate
from station.data import spec as dspec
from station.objects import resolve_objects
from station.objects.categories import (
    CATEGORIES,
    CATEGORY_MASS_RANGES,
    CATEGORY_SETS,
    category_id,
    category_object,
    problems,
)
from station.objects.categories.real_scale import REAL_GRASP_MAX_M
from station.objects.spec import mesh_bytes

FIRST_SIXTEEN = ("banana", "glasses", "ball", "tape_roll", "screwdriver", "stapler", "spoon", "bowl",
                 "scissors", "mouse", "mug", "can", "bottle", "box", "marker", "clamp")
REAL_SCALE = ("large_box", "large_can", "large_bottle", "drill", "hammer")
INDICES = range(6)


def _bytes(o) -> bytes:
    return mesh_bytes(o.visual_mesh) + b"".join(mesh_bytes(p) for p in o.collision_pieces)


def _size_claim(category: str, o) -> bool:
    """The real-scale size each class claims (its docstring's ranges)."""
    ext, g = o.extents, o.generator["params"]
    if category == "large_box":
        return ext.max() >= 0.14 and 0.035 <= ext.min() <= 0.09
    if category == "large_can":                 # across the flats of the 24-gon: 0.991 x diameter
        across = ext[:2] if g["resting"] == "upright" else ext[1:]
        return 0.065 <= g["diameter"] <= REAL_GRASP_MAX_M and across.min() >= 0.064
    if category == "large_bottle":
        return ext.max() >= 0.15 and g["width"] >= 0.055
    if category == "drill":                     # YCB: 18 x 19 x 5.5 cm lying on its side
        return np.sort(ext)[1] >= 0.13 and 0.04 <= ext[2] <= 0.07
    return ext[0] >= 0.17 and ext[2] <= 0.033    # hammer: handle along x, lying flat


def test_real_scale_classes_are_appended_to_the_id_scheme():
    assert CATEGORIES == FIRST_SIXTEEN + REAL_SCALE          # append only: old ids keep their class
    assert CATEGORY_SETS == {1: FIRST_SIXTEEN, 2: CATEGORIES}
    assert category_id("large_box", 0) == 40_000 + 16_000 and category_id("clamp", 3) == 55_003
    # station.data.spec repeats the sets (it stays light to import): they agree
    assert dspec.CATEGORY_SET_IDS == tuple(CATEGORY_SETS)
    assert CATEGORY_SETS[dspec.LATEST_CATEGORY_SET] == CATEGORIES


@pytest.mark.parametrize("category", REAL_SCALE)
def test_real_scale_instances_are_valid_deterministic_and_real_sized(category):
    mass_range = CATEGORY_MASS_RANGES[category]
    params = []
    for index in INDICES:
        o = category_object(category, index, seed=0)
        assert problems(o, mass_range, grasp_max_m=REAL_GRASP_MAX_M) == []
        assert all(p.is_convex and p.volume > 0 for p in o.collision_pieces)
        assert o.extents.min() <= REAL_GRASP_MAX_M                # something the fingers span
        assert _size_claim(category, o), (o.name, np.round(o.extents, 3), o.generator["params"])
        params.append(o.generator["params"])
    assert len({json.dumps(p, sort_keys=True) for p in params}) == len(INDICES)
    a = category_object(category, 2, seed=0)
    again = category_object(category, 2, seed=0, cached=False)
    assert again is not a and _bytes(again) == _bytes(a)
    assert (again.mass_kg, again.rgba, again.generator) == (a.mass_kg, a.rgba, a.generator)
    assert _bytes(category_object(category, 2, seed=1, cached=False)) != _bytes(a)


def test_real_scale_resting_poses_vary():
    """Boxes lie on a large face or a side; cans and bottles stand or lie."""
    for category in ("large_box", "large_can", "large_bottle"):
        rest = {category_object(category, i, seed=0).generator["params"]["resting"]
                for i in range(12)}
        assert len(rest) == 2, (category, rest)


# ------------------------------------------------------------------------------------------------
# Datasets made before the YCB-scale classes (no "category_set" in their config) draw as they did
OLD_PLANS_SEED_0 = [(False, [41002, 1655, 54190]),
                    (False, [1230, 55012, 1240, 40147, 47000, 40023]),
                    (True, [54033, 40082, 55079, 46057, 45167]),
                    (False, [49064, 50140, 43147, 54030, 1096, 48022, 1220, 50061, 49066]),
                    (False, [49091, 1155, 43166]),
                    (False, [44070, 52127, 46129, 55091, 52032, 1902])]


def test_an_old_config_draws_the_scenes_it_drew():
    """The first six scenes of seed 0 as the code before the YCB-scale classes planned them."""
    old = dspec.GenConfig(out="x").to_dict()
    assert "category_set" not in old                              # what an old generator.json holds
    cfg = dspec.GenConfig(**old)
    assert cfg.category_set == 1
    universe = dspec.object_universe(cfg)
    assert [dspec.scene_plan(cfg, s, universe) for s in range(6)] == OLD_PLANS_SEED_0
    assert len(universe[1]) == 1000 + 200 * 16 and len(universe[2]) == 840
    # set 2: the same seed now also draws the YCB-scale classes; the old classes' test ids stay
    new = dspec.GenConfig(out="x", category_set=2)
    assert new.to_dict()["category_set"] == 2
    universe2 = dspec.object_universe(new)
    assert universe[2] <= universe2[2] and len(universe2[1]) == 1000 + 200 * 21
    drawn = {i for s in range(40) for i in dspec.scene_plan(new, s, universe2)[1]}
    assert any(i >= category_id("large_box", 0) for i in drawn)


def test_an_old_dataset_resumes_with_its_own_set(tmp_path):
    """A generator.json without "category_set" is set 1: the command line resumes it with set 1
    (check_resume agrees), and a new folder gets the latest set."""
    old_dir, new_dir = tmp_path / "old", tmp_path / "new"
    old_dir.mkdir()
    cfg = dspec.GenConfig(out=str(old_dir), scenes=2, views=1)
    (old_dir / "generator.json").write_text(json.dumps(generate.resume_key(cfg, generate.Engine())))
    assert generate.recorded_category_set(old_dir) == 1
    assert generate.recorded_category_set(new_dir) is None
    generate.check_resume(cfg)
    with pytest.raises(generate.SettingsMismatchError, match="category_set"):
        generate.check_resume(dspec.GenConfig(out=str(old_dir), scenes=2, views=1, category_set=2))
    with pytest.raises(ValueError, match="category_set"):
        dspec.object_universe(dspec.GenConfig(out="x", category_set=3))


def test_the_command_line_gives_a_new_dataset_the_latest_set(tmp_path, monkeypatch):
    """``grasp-station dataset``: set 2 for a new folder, the recorded set for a resumed one (the
    same command finishes an old dataset), ``--category-set`` to choose."""
    from station.commands import dataset_generate

    chosen = []

    def no_work(cfg, **_):
        chosen.append(cfg.category_set)
        raise SystemExit("stopped before the work")

    monkeypatch.setattr(generate, "generate", no_work)
    old = tmp_path / "old"
    old.mkdir()
    made = dspec.GenConfig(out=str(old), scenes=1, views=1)
    (old / "generator.json").write_text(json.dumps(generate.resume_key(made, generate.Engine())))
    for out, extra in ((tmp_path / "new", []), (old, []), (tmp_path / "again", ["--category-set", "1"])):
        dataset_generate.main(["--out", str(out), "--scenes", "1", "--views", "1", "--no-progress",
                               *extra])
    assert chosen == [2, 1, 1]


def test_scene_categories_keep_the_first_sixteen():
    """``--objects categories`` scenes and pick trials draw as before (seed 5, 17 objects: the
    sixteen classes from the mug on, instance 5, then the mug's instance 6)."""
    names = [o.name for o in resolve_objects("categories", 17, 5)]
    assert names == [f"category/{c}/0005" for c in FIRST_SIXTEEN[10:] + FIRST_SIXTEEN[:10]] + \
                    ["category/mug/0006"]
