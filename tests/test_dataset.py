"""Dataset generation: deterministic, resumable, split rules, exporters, depth-noise model, and
the dataset commands' answers to bad input."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_errors import one_line_error as _one_line_error

from perception.grasp import Grasp
from station import cli
from station.commands import (
    bench_dataset,
    dataset_export,
    dataset_generate,
    dataset_validate,
)
from station.data import appearance as ap
from station.data import export, generate, spec, views
from station.data.generate import SettingsMismatchError


def _digest(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted((root / "images").iterdir()):
        out[p.name] = hashlib.sha256(p.read_bytes()).hexdigest()
    for p in sorted((root / "splits").iterdir()):
        out["splits/" + p.name] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _empty_scene_index(cfg: spec.GenConfig) -> int:
    return next(s for s in range(500) if not spec.scene_plan(cfg, s)[1])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    cfg = spec.GenConfig(out=str(root), scenes=2, views=2, seed=0, command="test")
    assert all(spec.scene_plan(cfg, s)[1] for s in range(2))       # both scenes have objects
    res = generate.generate(cfg, workers=1, progress=False)
    return cfg, root, res


def test_layout_and_fields(tiny):
    cfg, root, res = tiny
    m = json.loads((root / "manifest.json").read_text())
    assert m["format"] == "grasp-station-dataset" and m["version"] == 1 and m["seed"] == 0
    assert [im["id"] for im in m["images"]] == ["000000", "000001", "000002", "000003"]
    for im in m["images"]:
        iid = im["id"]
        meta = json.loads((root / "images" / f"{iid}.json").read_text())
        rgb = cv2.imread(str(root / "images" / f"{iid}_rgb.png"), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(root / "images" / f"{iid}_depth.png"), cv2.IMREAD_UNCHANGED)
        label = cv2.imread(str(root / "images" / f"{iid}_label.png"), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
        assert depth.dtype == np.uint16 and label.dtype == np.uint16
        h_mm = 1000 * meta["X_WC"][2][3]                               # the camera's height
        assert 550 < h_mm < 1050                                       # 0.6-1.0 m (+ jitter)
        assert 0.85 * h_mm < np.median(depth[depth > 0]) < 1.3 * h_mm  # mostly the table, in mm
        assert (depth == 0).mean() > 0.001                             # the sensor model drops pixels
        assert set(np.unique(label)) - {0} <= set(im["object_ids"])
        assert meta["positives"], iid
        for g in meta["positives"]:
            gg = Grasp.from_dict(g)
            assert gg.object_id in im["object_ids"]
            assert np.all(gg.corners() >= 0)
        assert len(meta["grasps_3d"]) == len(meta["positives"])
        assert {"intrinsics", "X_WC", "depth_scale_m", "objects", "negatives"} <= set(meta)
    for name in ("image_train", "image_test", "object_train", "object_test"):
        assert (root / "splits" / f"{name}.txt").is_file()


def test_deterministic_and_resumable(tiny, tmp_path):
    cfg, root, _ = tiny
    before = _digest(root)
    # interrupt simulation: the manifest and one whole sample are gone, plus a stale temp file
    (root / "manifest.json").unlink()
    for p in (root / "images").glob("000003*"):
        p.unlink()
    (root / "images" / ".000003_rgb.123.tmp.png").write_bytes(b"partial")
    res = generate.generate(cfg, workers=1, progress=False)
    assert res["written"] == 1
    assert not (root / "images" / ".000003_rgb.123.tmp.png").exists()   # a dead run's temp: removed
    assert _digest(root) == before
    # a fresh run into another folder gives the same bytes
    cfg2 = spec.GenConfig(**{**cfg.to_dict(), "out": str(tmp_path / "again")})
    generate.generate(cfg2, workers=1, progress=False)
    assert _digest(tmp_path / "again") == before


def test_same_bytes_whatever_the_worker_count(tiny, tmp_path):
    cfg, root, _ = tiny                                        # written with workers=1
    cfg2 = spec.GenConfig(**{**cfg.to_dict(), "out": str(tmp_path / "two")})
    res = generate.generate(cfg2, workers=2, progress=False)
    assert res["written"] == cfg.scenes * cfg.views
    assert _digest(tmp_path / "two") == _digest(root)


def test_a_v1_folder_is_not_finished_by_v2(tmp_path):
    cfg = spec.GenConfig(out=str(tmp_path), scenes=1, views=1, seed=0)
    (tmp_path / "generator.json").write_text(json.dumps(cfg.resume_key()))   # no engine: v1
    with pytest.raises(SettingsMismatchError, match="engine None"):
        generate.check_resume(cfg)
    (tmp_path / "generator.json").write_text(json.dumps(generate.resume_key(cfg, generate.LEGACY)))
    generate.check_resume(cfg, generate.LEGACY)                              # same engine: fine
    with pytest.raises(SettingsMismatchError, match="engine"):
        generate.check_resume(cfg)


def test_camera_poses():
    from station.sim.config import StationConfig

    X = StationConfig().X_WC
    assert np.allclose(ap.look_at(X[:3, 3], [0.55, 0.0, 0.0]), X, atol=1e-12)   # the nominal camera
    rng = np.random.default_rng(0)
    for _ in range(200):
        Y = ap.sample_camera(rng, (0.55, 0.0), (0.6, 1.0), 18.0, 180.0, 0.03)
        R = Y[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
        assert 0.6 <= Y[2, 3] <= 1.0
        assert np.degrees(np.arccos(-R[2, 2])) <= 18.0 + 1e-9               # optical axis tilt
        # the optical axis meets the table near the aim point
        t = Y[:3, 3] + R[:, 2] * (Y[2, 3] / -R[2, 2])
        assert np.hypot(t[0] - 0.55, t[1]) < 0.2


def test_bench_runs_both_generators(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = bench_dataset.main(["--scenes", "1", "--views", "2", "--baseline-views", "1",
                             "--workers", "1", "--seed", "0", "--json", "b.json"])
    assert rc == 0, capsys.readouterr().err
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["runs"]["baseline"]["images"] == 1 and b["runs"]["new"]["images"] == 2
    assert b["runs"]["baseline"]["engine"]["name"] == "v1" and b["runs"]["new"]["engine"]["name"] == "v2"
    for run in b["runs"].values():
        assert set(run["stages"]) == {*generate.STAGES, "other", "workers"}
        assert sum(st["share"] for st in run["stages"].values()) == pytest.approx(1.0)
    assert b["ratio_vs_baseline"] > 0 and b["cpu_ratio_vs_baseline"] > 0 and b["images_per_s"] > 0
    out = capsys.readouterr().out
    assert "images/s" in out and "generator v1" in out


def test_refuses_to_mix_settings(tiny):
    cfg, root, _ = tiny
    other = spec.GenConfig(**{**cfg.to_dict(), "seed": 1})
    before = _digest(root)
    with pytest.raises(SettingsMismatchError, match="seed 0 \\(now 1\\)"):
        generate.generate(other, workers=1, progress=False)
    assert _digest(root) == before and (root / "manifest.json").is_file()


def test_empty_scene_has_no_positives(tmp_path):
    cfg = spec.GenConfig(out=str(tmp_path), scenes=1, views=1, seed=0)
    s = _empty_scene_index(cfg)
    generate.generate_scene(cfg, s)
    meta = json.loads((tmp_path / "images" / f"{spec.image_id(cfg, s, 0)}.json").read_text())
    assert meta["objects"] == [] and meta["positives"] == [] and meta["negatives"] == []


def test_object_wise_split_rule():
    cfg = spec.GenConfig(out="unused", seed=3, objects="mixed")
    hh, rr, test = spec.object_universe(cfg)
    assert len([i for i in hh if i in test]) == 2 and len([i for i in rr if i in test]) == 200
    n_test = 0
    for s in range(300):
        is_test, ids = spec.scene_plan(cfg, s)
        assert len(ids) == len(set(ids)) <= 5
        assert all((i in test) == is_test for i in ids)
        n_test += is_test
    assert 35 < n_test < 90                                          # about 1/5 of the scenes


def test_cornell_export(tiny, tmp_path):
    cfg, root, _ = tiny
    n = export.export_cornell(root, tmp_path / "cornell")
    assert n == 4
    m = json.loads((root / "manifest.json").read_text())
    for k, im in enumerate(m["images"]):
        stem = tmp_path / "cornell" / f"pcd{k:04d}"
        assert Path(f"{stem}r.png").is_file()
        d = cv2.imread(f"{stem}d.tiff", cv2.IMREAD_UNCHANGED)
        assert d.dtype == np.float32 and d.shape == (480, 640)
        meta = json.loads((root / "images" / f"{im['id']}.json").read_text())
        h = meta["X_WC"][2][3]                                          # the camera's height
        assert np.all(d > 0.1) and 0.85 * h < np.median(d) < 1.3 * h   # metres, holes in-painted
        lines = Path(f"{stem}cpos.txt").read_text().split("\n")
        pts = np.array([[float(v) for v in l.split()] for l in lines if l.strip()])
        assert len(pts) == 4 * len(meta["positives"])
        for j, g in enumerate(meta["positives"]):
            quad = pts[4 * j: 4 * j + 4]
            # first edge p1 -> p2 runs along the closing axis and is the opening
            e = quad[1] - quad[0]
            assert np.hypot(*e) == pytest.approx(g["opening_px"], abs=0.01)
            assert np.hypot(*(quad[2] - quad[1])) == pytest.approx(g["jaw_px"], abs=0.01)
            back = Grasp.from_corners(quad)
            assert abs((back.angle_deg - g["angle_deg"] + 90) % 180 - 90) < 0.01
        assert Path(f"{stem}cneg.txt").is_file()
    assert (tmp_path / "cornell" / "z.txt").is_file()


def test_ivalab_export(tiny, tmp_path):
    cfg, root, _ = tiny
    n = export.export_ivalab(root, tmp_path / "ival")
    assert n == 4
    dk = tmp_path / "ival" / "devkit" / "data"
    img = cv2.imread(str(dk / "Images" / "000000.png"))
    assert img.shape == (227, 227, 3)
    rows = [l.split() for l in (dk / "Annotations" / "000000.txt").read_text().splitlines()]
    assert rows
    for r in rows:
        cls, x1, y1, x2, y2 = int(r[0]), *map(float, r[1:])
        assert 1 <= cls <= 19 and x2 > x1 and y2 > y1
    assert (dk / "ImageSets" / "train.txt").is_file()
    mo = tmp_path / "ival" / "multiobject"
    assert (mo / "rgbd" / "depth_000000.png").is_file()
    assert (mo / "annotations" / "rgb_000000_annotations.txt").is_file()


def test_depth_noise_model():
    rng = np.random.default_rng(0)
    z = np.full((120, 200), 0.8, np.float32)
    z[40:80, 60:140] = 0.7                                             # a box 10 cm proud
    rgb = np.full((120, 200, 3), 150, np.uint8)
    rgb[:20, :20] = 5                                                  # a black patch
    n = ap.depth_noise(z, rgb, 615.0, rng)
    assert (n[:20, :20] == 0).mean() > 0.4                             # dark surface drops out
    edge = np.zeros_like(z, bool)
    edge[38:82, 58:62] = True
    assert (n[edge] == 0).mean() > 0.2                                 # missing at depth edges
    assert (n[50:70, 141:146] == 0).mean() > 0.5                       # stereo shadow beside the box
    flat = n[90:118, 150:198]
    assert 0.0005 < flat[flat > 0].std() < 0.005
    # noise grows with distance
    far = ap.depth_noise(np.full((100, 100), 1.8, np.float32), None, 615.0, np.random.default_rng(1))
    near = ap.depth_noise(np.full((100, 100), 0.5, np.float32), None, 615.0, np.random.default_rng(1))
    assert far[far > 0].std() > 2 * near[near > 0].std()


def test_jittered_camera_never_sees_its_own_housing():
    # the housing stays welded at the nominal X_WC; a lens lifted 20 mm sat inside it (all dark,
    # depth 100 % missing, no labels) before the housing lost its perception role
    from station.sim.builder import build_station
    from station.sim.config import StationConfig
    from station.sim.placement import capture

    cfg = StationConfig().with_robot(include=False)
    st = build_station(cfg, objects=[])
    ctx = st.diagram.CreateDefaultContext()
    X = cfg.X_WC.copy()
    X[2, 3] += 0.02
    views.set_camera(st, ctx, X)
    cap = capture(st, ctx)
    assert np.isfinite(cap.depth_m).all()
    assert cap.depth_m[240, 320] == pytest.approx(0.82, abs=0.002)   # the table, not the housing


def test_broken_view_is_an_error():
    depth = np.full((48, 64), 0.8, np.float32)
    label = np.zeros((48, 64), np.int32)
    label[10:20, 10:20] = 1003
    X = np.eye(4)
    views.check_view(label, depth, [1003, 1007], 0, 0, X)          # one of two objects seen: fine
    views.check_view(np.zeros_like(label), depth, [], 0, 0, X)     # empty table: fine
    with pytest.raises(views.BrokenViewError, match="none of the 2 object"):
        views.check_view(np.zeros_like(label), depth, [1003, 1007], 2, 0, X)
    half_missing = depth.copy()
    half_missing[:30] = np.nan
    with pytest.raises(views.BrokenViewError, match="depth is missing"):
        views.check_view(label, half_missing, [1003], 3, 1, X)


# ---- bad input: one line on stderr, exit status 2, nothing written -------------------------------


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() if p.is_file() else b"<dir>"
            for p in sorted(root.rglob("*"))}


def test_out_onto_a_file_is_refused(capsys, tmp_path):
    f = tmp_path / "precious.txt"
    f.write_bytes(b"precious")
    rc = dataset_generate.main(["--out", str(f), "--scenes", "1", "--views", "1", "--no-progress"])
    _one_line_error(capsys, rc, "grasp-station dataset:", str(f), "is a file, expected an output directory")
    assert _tree(tmp_path) == {"precious.txt": b"precious"}
    rc = dataset_generate.main(["--out", str(f / "sub"), "--scenes", "1", "--no-progress"])
    _one_line_error(capsys, rc, "is a file, expected a directory")
    assert _tree(tmp_path) == {"precious.txt": b"precious"}


def test_resume_with_other_settings_is_refused(capsys, tiny):
    cfg, root, _ = tiny
    before = _tree(root)
    for extra in (["--seed", "1"], ["--objects", "random"], ["--views", "3"]):
        argv = ["--out", str(root), "--scenes", str(cfg.scenes), "--views", str(cfg.views),
                "--workers", "1", "--no-progress", *extra]
        rc = dataset_generate.main(argv)
        _one_line_error(capsys, rc, "grasp-station dataset:", str(root), "other settings",
                        "use another --out")
        assert _tree(root) == before                               # the manifest is kept too


def test_resume_with_a_broken_generator_json_is_refused(capsys, tmp_path):
    (tmp_path / "generator.json").write_text("{not json")
    rc = dataset_generate.main(["--out", str(tmp_path), "--scenes", "1", "--no-progress"])
    _one_line_error(capsys, rc, "generator.json", "not valid JSON")
    assert _tree(tmp_path) == {"generator.json": b"{not json"}


@pytest.mark.parametrize("module, argv, option", [
    (dataset_generate, ["--out", "o", "--scenes", "0"], "--scenes"),
    (dataset_generate, ["--out", "o", "--views", "0"], "--views"),
    (dataset_generate, ["--out", "o", "--workers", "0"], "--workers"),
    (dataset_generate, ["--out", "o", "--random-pool", "0"], "--random-pool"),
    (dataset_generate, ["--out", "o", "--seed", "-1"], "--seed"),
    (dataset_generate, ["--out", "o", "--scenes", "two"], "--scenes"),
    (dataset_validate, ["d", "--positives", "-1"], "--positives"),
    (dataset_validate, ["d", "--negatives", "-1"], "--negatives"),
    (bench_dataset, ["--scenes", "0"], "--scenes"),
    (bench_dataset, ["--views", "0"], "--views"),
    (bench_dataset, ["--workers", "0"], "--workers"),
])
def test_out_of_range_numbers_are_refused(capsys, tmp_path, monkeypatch, module, argv, option):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        module.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_export_and_validate_of_a_missing_dir_are_refused(capsys, tmp_path):
    nope = tmp_path / "nope"
    rc = dataset_export.main(["--format", "cornell", "--src", str(nope), "--out", str(tmp_path / "x")])
    _one_line_error(capsys, rc, "grasp-station dataset export:", str(nope), "dataset folder not found")
    rc = dataset_validate.main([str(nope)])
    _one_line_error(capsys, rc, "grasp-station dataset validate:", str(nope), "dataset folder not found")
    (tmp_path / "empty").mkdir()
    rc = dataset_export.main(["--format", "ivalab", "--src", str(tmp_path / "empty"),
                              "--out", str(tmp_path / "x")])
    _one_line_error(capsys, rc, "manifest.json", "not found")
    rc = dataset_validate.main([str(tmp_path / "empty")])
    _one_line_error(capsys, rc, "not a dataset folder")
    assert _tree(tmp_path) == {"empty": b"<dir>"}


def test_export_onto_a_file_is_refused(capsys, tiny, tmp_path):
    _, root, _ = tiny
    f = tmp_path / "precious.txt"
    f.write_bytes(b"precious")
    rc = dataset_export.main(["--format", "cornell", "--src", str(root), "--out", str(f)])
    _one_line_error(capsys, rc, str(f), "is a file")
    assert _tree(tmp_path) == {"precious.txt": b"precious"}


def test_export_sample_is_seeded_and_sized(tiny, tmp_path):
    cfg, root, _ = tiny
    a = export.export_cornell(root, tmp_path / "a", max_images=2, seed=3)
    b = export.export_cornell(root, tmp_path / "b", max_images=2, seed=3)
    assert a == b == 2
    ia = (tmp_path / "a" / "export_index.txt").read_text()
    assert ia == (tmp_path / "b" / "export_index.txt").read_text()
    ids = [line.split()[1] for line in ia.splitlines()]
    assert ids == sorted(ids)                                          # the sample keeps id order
    assert export.sample_images([{"id": i} for i in range(5)], None, 0) == [{"id": i} for i in range(5)]


def test_card_counts_classes_and_runs(tiny, capsys):
    cfg, root, _ = tiny
    m = json.loads((root / "manifest.json").read_text())
    runs = json.loads((root / "generation_runs.json").read_text())
    # the fixture's run first (other tests of this module resume the same folder after it)
    assert runs[0]["written"] == 4 and runs[0]["command"] == "test" and runs[0]["wall_s"] > 0
    classes = json.loads((root / "classes.json").read_text())
    # every object of the manifest is counted once, and every positive label once
    assert sum(c["instances_train"] + c["instances_test"] for c in classes) == len(m["objects"])
    assert sum(c["positives"] for c in classes) == m["counts"]["positives"]
    text = (root / "CARD.md").read_text()
    assert "| images | scenes |" in text and f"| {m['counts']['images']} | 2 |" in text
    assert all(f"| {c['class']} |" in text for c in classes)
    # the sub-command rewrites it and can log an older run
    assert cli.main(["dataset", "card", str(root), "--log-run", "60", "--workers", "2"]) == 0
    assert len(json.loads((root / "generation_runs.json").read_text())) == len(runs) + 1
    assert f"over {len(runs) + 1} run(s)" in (root / "CARD.md").read_text()


def test_card_rate_counts_the_images_its_runs_wrote(tiny):
    """A run killed before its record leaves images without time: the rate is of the images the
    recorded runs wrote, not of every image over their time."""
    from station.data.card import card_text

    _, root, _ = tiny
    m = json.loads((root / "manifest.json").read_text())
    run = {"finished": "t", "wall_s": 2.0, "written": 1, "workers": 1, "commit": "c", "command": "x"}
    assert m["counts"]["images"] > 1
    assert "(0.50 images/s written)" in card_text(m, [], [run], "tiny")


def test_labels_follow_the_hand_of_the_scenario(tiny, tmp_path, capsys):
    """``GenConfig.gripper`` (``dataset --config``'s hand) makes the labels for that hand: one that
    closes to a 20 mm gap labels no contact under 20 + 4 mm, where ours (closing to 0) labels some
    on the same scene; the folder records it and refuses a resume with another hand."""
    from dataclasses import asdict

    from planning.gripper import GripperGeometry

    cfg, root, _ = tiny
    gapped = asdict(GripperGeometry(min_opening_m=0.020, closed_gap_m=0.020))
    other = spec.GenConfig(**{**cfg.to_dict(), "out": str(tmp_path / "gapped"), "scenes": 1,
                              "views": 1, "gripper": gapped})
    generate.generate(other, workers=1, progress=False)

    def widths(folder: Path) -> list[float]:
        meta = json.loads((folder / "images" / f"{spec.image_id(cfg, 0, 0)}.json").read_text())
        return [g["opening_m"] for g in meta["grasps_3d"]]

    ours, theirs = widths(root), widths(tmp_path / "gapped")
    assert theirs and min(theirs) >= 0.024 - 1e-9
    assert min(ours) < 0.024
    assert json.loads((tmp_path / "gapped" / "generator.json").read_text())["gripper"]["min_opening_m"] == 0.020
    with pytest.raises(SettingsMismatchError, match="gripper"):
        generate.generate(spec.GenConfig(**{**other.to_dict(), "gripper": None}), workers=1, progress=False)
    # the command: --package-path needs --config; --config gives the scenario's hand
    assert cli.main(["dataset", "--out", str(tmp_path / "x"), "--package-path", f"p={tmp_path}"]) == 2
    assert "--package-path: only with --config" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert dataset_generate.labelled_gripper("models/scenarios/default.yaml", [])["min_opening_m"] == 0.0
