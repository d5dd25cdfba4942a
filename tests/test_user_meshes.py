"""Meshes as users have them: open scans with seams, several bodies in one file, a textured
OBJ + MTL + PNG, a +Y-up GLB and a millimetre STL, each through ``grasp-station scene``; a pick
trial (open loop, oracle) for the GLB and the millimetre STL."""

from __future__ import annotations

import json
import logging

import cv2
import numpy as np
import pytest

from station.objects import load_user_meshes
from station.objects.sample_meshes import write_user_mesh_files


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return write_user_mesh_files(tmp_path_factory.mktemp("meshes"), seed=0)


@pytest.fixture(autouse=True)
def _cache_env(cache, monkeypatch):
    monkeypatch.setenv("GRASP_STATION_CACHE", str(cache))


@pytest.fixture(scope="module")
def specs(files, cache):
    import os
    old = os.environ.get("GRASP_STATION_CACHE")
    os.environ["GRASP_STATION_CACHE"] = str(cache)
    try:
        return {k: load_user_meshes([p])[0] for k, p in files.items()}
    finally:
        if old is None:
            os.environ.pop("GRASP_STATION_CACHE")
        else:
            os.environ["GRASP_STATION_CACHE"] = old


def _scene(path, out) -> dict:
    from station.commands.scene import main

    rc = main(["--objects", str(path), "--count", "1", "--no-robot", "--out", str(out)])
    assert rc == 0
    for name in ("rgb.png", "depth.png", "depth.npy", "label.png", "scene.json", "overview.png"):
        assert (out / name).is_file(), name
    meta = json.loads((out / "scene.json").read_text())
    label = cv2.imread(str(out / "label.png"), cv2.IMREAD_UNCHANGED)
    assert (label == 100).sum() > 200, "the object is not in view"
    return meta


def test_open_scan_with_seams(files, specs, tmp_path):
    o = specs["seams"]
    assert not o.visual_mesh.is_watertight
    assert any("convex hull" in n for n in o.notes)            # mass from the hull, said so
    assert len(o.collision_pieces) > 1
    _scene(files["seams"], tmp_path / "s")


def test_several_bodies_stay_one_rigid_body(files, specs, tmp_path, caplog):
    import trimesh

    o = specs["parts"]
    assert any("2 disconnected parts kept as one rigid body" in n for n in o.notes)
    # collision pieces cover both parts and never bridge the 8 mm gap between them
    gap_x = o.visual_mesh.split(only_watertight=False)
    assert len(gap_x) == 2
    xs = sorted(tuple(p.bounds[:, 0]) for p in gap_x)
    mid = np.array([(xs[0][1] + xs[1][0]) / 2, 0.0, 0.0])
    inside = [trimesh.Trimesh(p.vertices, p.faces).contains(mid[None])[0] for p in o.collision_pieces]
    assert not any(inside)
    assert any(p.bounds[0, 0] < xs[0][1] for p in o.collision_pieces)
    assert any(p.bounds[1, 0] > xs[1][0] for p in o.collision_pieces)
    # vertex colours -> the mean colour (green box, yellow cylinder)
    assert o.rgba != (0.7, 0.6, 0.5, 1.0) and o.rgba[1] > o.rgba[2]
    with caplog.at_level(logging.INFO, logger="station.objects.user_meshes"):
        load_user_meshes([files["parts"]])
    assert sum("disconnected parts kept as one rigid body" in r.message for r in caplog.records) == 1
    _scene(files["parts"], tmp_path / "p")


def test_textured_obj_renders_its_texture(files, specs, tmp_path):
    o = specs["textured"]
    assert any("appearance: texture" in n for n in o.notes)
    _scene(files["textured"], tmp_path / "t")
    rgb = cv2.imread(str(tmp_path / "t" / "rgb.png"))[..., ::-1].astype(int)
    label = cv2.imread(str(tmp_path / "t" / "label.png"), cv2.IMREAD_UNCHANGED)
    px = rgb[label == 100]
    red = np.mean(px[:, 0] > px[:, 2] + 40)
    blue = np.mean(px[:, 2] > px[:, 0] + 40)
    assert red > 0.15 and blue > 0.15, (red, blue)       # the checker, not one flat colour


def test_glb_is_turned_z_up(files, specs, tmp_path, caplog):
    import trimesh

    raw = trimesh.load(str(files["glb"]), force="mesh")
    o = specs["glb"]
    assert o.extents[2] == pytest.approx(raw.extents[1], rel=1e-6)   # glTF's +Y is our +Z
    assert o.extents[1] == pytest.approx(raw.extents[2], rel=1e-6)
    with caplog.at_level(logging.INFO, logger="station.objects.user_meshes"):
        load_user_meshes([files["glb"]])
    assert sum("+Y up" in r.message for r in caplog.records) == 1
    _scene(files["glb"], tmp_path / "g")


def test_millimetre_stl_is_scaled(files, specs, tmp_path, caplog):
    import trimesh

    raw = trimesh.load(str(files["mm"]), force="mesh")
    o = specs["mm"]
    np.testing.assert_allclose(np.sort(o.extents), np.sort(raw.extents) * 1e-3, rtol=1e-6)
    with caplog.at_level(logging.INFO, logger="station.objects.user_meshes"):
        load_user_meshes([files["mm"]])
    lines = [r.message for r in caplog.records if "millimetres" in r.message]
    assert len(lines) == 1 and str(files["mm"]) in lines[0]
    (forced,) = load_user_meshes([files["mm"]], scale=0.0005)      # an explicit scale wins
    np.testing.assert_allclose(np.sort(forced.extents), np.sort(raw.extents) * 5e-4, rtol=1e-6)
    with pytest.raises(ValueError, match="too large for the table"):   # 65 m taken as metres
        load_user_meshes([files["mm"]], units="as-given")
    _scene(files["mm"], tmp_path / "m")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["glb", "mm"])
def test_pick_trial_completes(specs, kind):
    from station.loop.sources import make_source
    from station.trials.driver import run_trial
    from station.trials.executors import OpenLoopExecutor

    ex = OpenLoopExecutor(None, [specs[kind]])
    r = run_trial(ex, make_source("oracle"), 0, trial=0, seed=0, policy="top1", wall_limit_s=60)
    assert str(r.reason) != "error", r.message
    json.dumps(r.to_dict())
