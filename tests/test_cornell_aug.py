"""The augmented Cornell loader (``--format cornell-aug``): labels, angle convention, splits, eval.

The tests marked ``needs_data`` read the real files in ``../shared/data/cornell-aug224`` (seen from
the repository root; ``GRASP_STATION_SHARED_DATA`` overrides the ``shared/data`` folder) and skip
when it is absent. The rest write tiny layouts of their own.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from perception.datasets import FORMATS, open_dataset
from perception.datasets.cornell_aug import (
    SPLITS_DIR,
    CornellAugDataset,
    cls_box_to_grasp,
    compute_split,
    grasp_to_cls_box,
    image_split,
    object_split,
    original_of,
    read_annotation,
)
from perception.evaluate import Evaluation
from perception.grasp import Grasp, angle_difference_deg, matches_any

SHARED = Path(os.environ.get("GRASP_STATION_SHARED_DATA")
              or Path(__file__).resolve().parents[1].parent / "shared" / "data")
DATA = SHARED / "cornell-aug224"
needs_data = pytest.mark.skipif(not (DATA / "annotations").is_dir(), reason=f"{DATA} not present")


def _write_layout(root: Path, originals=(100, 101, 103), augs=3, lines="10 50 60 90 80\n") -> Path:
    (root / "images").mkdir(parents=True)
    (root / "annotations").mkdir()
    img = np.full((224, 224, 3), 200, np.uint8)
    for o in originals:
        for k in range(1, augs + 1):
            stem = f"pcd{o:04d}r_preprocessed_{k}"
            cv2.imwrite(str(root / "images" / f"{stem}.jpg"), img)
            (root / "annotations" / f"{stem}.txt").write_text(lines)
    return root


# ---- labels -------------------------------------------------------------------------------------
def test_class_counts_counter_clockwise():
    g = cls_box_to_grasp(10, 40, 50, 80, 70)                    # class 10 = 0 deg either way
    assert g.angle_deg == 0 and g.center_px == (60, 60) and g.opening_px == 40 and g.jaw_px == 20
    assert cls_box_to_grasp(5, 0, 0, 10, 5).angle_deg == pytest.approx(50.0)    # theta = -50 (y up)
    assert cls_box_to_grasp(15, 0, 0, 10, 5).angle_deg == pytest.approx(-50.0)
    assert cls_box_to_grasp(1, 0, 0, 10, 5).angle_deg == cls_box_to_grasp(19, 0, 0, 10, 5).angle_deg == -90
    for cls in range(1, 19):
        g = cls_box_to_grasp(cls, 10, 20, 50, 35)
        back = grasp_to_cls_box(g)
        assert back[0] == cls and back[1:] == pytest.approx((10, 20, 50, 35))


def test_read_annotation_skips_bad_lines(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("3 1 2 30 12\n0 1 2 3 4\n20 1 2 3 4\n3 nan 2 3 4\n3 5 5 5 9\nbad line\n3 1 2\n2.5 1 2 3 4\n\n")
    gs = read_annotation(p)
    assert len(gs) == 1 and gs[0].angle_deg == pytest.approx(70.0)
    assert read_annotation(tmp_path / "missing.txt") == []


def test_format_registered(tmp_path):
    root = _write_layout(tmp_path / "d")
    assert "cornell-aug" in FORMATS
    ds = open_dataset(root, "cornell-aug", None, "all")
    assert isinstance(ds, CornellAugDataset) and len(ds) == 9 and ds.originals == ["pcd0100", "pcd0101", "pcd0103"]
    s = ds[0]
    assert s.image_id == "pcd0100r_preprocessed_1" and s.rgb.shape == (224, 224, 3) and s.depth_m is None
    assert len(s.grasps) == 1 and s.grasps[0].angle_deg == 0
    with pytest.raises(ValueError, match="imagesets"):
        open_dataset(root, "cornell-aug", "imagesets", "train")
    with pytest.raises(FileNotFoundError, match="not a cornell-aug layout"):
        open_dataset(tmp_path, "cornell-aug", None, "all")


# ---- splits -------------------------------------------------------------------------------------
def _check_split(train, test, originals, fraction=0.2, tol=0.05):
    assert not set(train) & set(test)
    assert set(train) | set(test) == set(originals)
    assert abs(len(test) / len(originals) - fraction) <= tol


def test_split_functions_keep_originals_apart():
    ids = [f"pcd{n:04d}" for n in range(100, 850) if n % 7]     # gaps, like the real ids
    for seed in (0, 1, 5):
        _check_split(*image_split(ids, seed), ids)
        train, test = object_split(ids, seed, block=20)
        _check_split(train, test, ids)
        order = sorted(ids)
        blocks = {order.index(t) // 20 for t in test}           # test = whole contiguous blocks
        assert set(test) == {order[i] for i in range(len(order)) if i // 20 in blocks}
    assert image_split(ids, 3) == image_split(list(reversed(ids)), 3)    # order does not matter
    assert image_split(ids, 0) != image_split(ids, 1)


def test_loader_parts_never_share_an_original(tmp_path):
    root = _write_layout(tmp_path / "d", originals=range(100, 130), augs=2)
    for split in ("image", "object"):
        tr = CornellAugDataset(root, split, "train", splits_dir=None)
        te = CornellAugDataset(root, split, "test", splits_dir=None)
        assert tr.split_source == "computed"
        o_tr = {original_of(r.image_id) for r in tr.records}
        o_te = {original_of(r.image_id) for r in te.records}
        assert not o_tr & o_te and len(tr) + len(te) == 60 and len(te) == 12


# ---- the real files -----------------------------------------------------------------------------
@needs_data
def test_real_files_load():
    ds = open_dataset(DATA, "cornell-aug", None, "all")
    assert len(ds) == 4880 and len(ds.originals) == 610
    for i in (0, 7, 1234, 4879):
        s = ds[i]
        assert s.rgb.shape == (224, 224, 3) and s.rgb.dtype == np.uint8 and s.depth_m is None
        assert s.grasps
        for g in s.grasps:
            assert -10 <= g.center_px[0] <= 234 and -10 <= g.center_px[1] <= 234
            assert 3 < g.opening_px < 150 and 2 < g.jaw_px < 100


@needs_data
def test_real_angle_convention_on_a_picture():
    """pcd0100r_preprocessed_2: a black bar (a remote) lying from lower left to upper right at
    about -45 deg on screen (y down). Its labels have classes 5 and 6; the jaws must close across
    the bar, i.e. the closing axis at about +45 deg: classes read counter-clockwise (+50, +40).
    Read as ``Grasp.from_ivalab`` does (clockwise) they would lie along the bar."""
    stem = "pcd0100r_preprocessed_2"
    gray = cv2.cvtColor(cv2.imread(str(DATA / "images" / f"{stem}.jpg")), cv2.COLOR_BGR2GRAY)
    ys, xs = np.nonzero(gray < 80)                              # the bar's pixels
    pts = np.stack([xs, ys], 1).astype(float)
    pts -= pts.mean(0)
    axis = np.linalg.eigh(pts.T @ pts)[1][:, 1]
    bar_deg = math.degrees(math.atan2(axis[1], axis[0]))
    assert angle_difference_deg(bar_deg, -45.0) < 5.0
    lines = (DATA / "annotations" / f"{stem}.txt").read_text().split("\n")
    assert sorted({int(line.split()[0]) for line in lines if line.strip()}) == [5, 6]
    grasps = read_annotation(DATA / "annotations" / f"{stem}.txt")
    assert sorted({round(g.angle_deg) for g in grasps}) == [40, 50]
    for g in grasps:
        assert angle_difference_deg(g.angle_deg, bar_deg + 90.0) < 10.0       # across the bar
        u, v = (int(round(c)) for c in g.center_px)
        assert gray[v - 2: v + 3, u - 2: u + 3].min() < 80                    # centred on it
        assert g.opening_px > g.jaw_px                                        # wide opening, narrow jaws
    for line in lines:                                                        # the mirrored reading
        if line.strip():
            k, *box = line.split()
            wrong = Grasp.from_ivalab(int(k), *map(float, box))
            assert angle_difference_deg(wrong.angle_deg, bar_deg) < 10.0      # would grip along it


@needs_data
def test_real_splits_and_stored_files():
    ds = open_dataset(DATA, "cornell-aug", None, "all")
    sizes = {"image": (488, 122), "object": (490, 120)}
    for split in ("image", "object"):
        stored = json.loads((SPLITS_DIR / f"{split}.json").read_text())
        computed = compute_split(split, ds.originals)
        assert stored["train"] == computed["train"] and stored["test"] == computed["test"]
        _check_split(stored["train"], stored["test"], ds.originals)
        assert (len(stored["train"]), len(stored["test"])) == sizes[split]
        tr = open_dataset(DATA, "cornell-aug", split, "train")
        te = open_dataset(DATA, "cornell-aug", split, "test")
        assert tr.split_source.endswith(f"{split}.json")
        o_tr = {original_of(r.image_id) for r in tr.records}
        o_te = {original_of(r.image_id) for r in te.records}
        assert not o_tr & o_te and o_tr | o_te == set(ds.originals)
        assert len(tr) == 8 * sizes[split][0] and len(te) == 8 * sizes[split][1]


@needs_data
def test_real_subset_gets_the_stored_split(tmp_path):
    stems = [f"pcd{o:04d}r_preprocessed_{k}" for o in (100, 101, 103, 130, 132, 174) for k in (1, 2)]
    root = tmp_path / "sub"
    for sub, ext in (("images", ".jpg"), ("annotations", ".txt")):
        (root / sub).mkdir(parents=True)
        for s in stems:
            shutil.copy(DATA / sub / f"{s}{ext}", root / sub / f"{s}{ext}")
    stored = set(json.loads((SPLITS_DIR / "object.json").read_text())["test"])
    te = CornellAugDataset(root, "object", "test")
    assert te.split_source.endswith("object.json")
    assert {original_of(r.image_id) for r in te.records} == stored & {s[:7] for s in stems}
    assert CornellAugDataset(root, "object", "test", seed=1).split_source == "computed"


@needs_data
def test_real_eval_of_the_ground_truth_is_perfect():
    """The metric on these labels: the ground truth itself as detections scores top-1 = 1."""
    ds = open_dataset(DATA, "cornell-aug", "image", "test")
    ev = Evaluation()
    for i in range(0, len(ds), 163):
        s = ds[i]
        ev.add([g.with_score(1.0 - 0.01 * k) for k, g in enumerate(s.grasps)], s.grasps, s.label, s.object_ids)
    res = ev.summary()
    assert res["images"] == 6
    for j in ("0.25", "0.30", "0.35", "0.40"):
        assert res[f"top1_j{j}"] == 1.0
    assert res["miss_rate_at_1fppi"] == 0.0


@needs_data
def test_eval_command_part_all(tmp_path, capsys):
    import torch

    from perception.config import get_config
    from perception.detector import Detector
    from station.commands import evaluate as evaluate_cmd

    torch.set_num_threads(1)
    w = tmp_path / "rgb.pt"
    Detector.from_config(get_config("default", input_mode="rgb", input_size=160, rpn_post_nms_top_n_test=50,
                                    detections_per_img=50), seed=0).save(w)
    out = tmp_path / "ev"
    rc = evaluate_cmd.main(["--weights", str(w), "--data", str(DATA), "--format", "cornell-aug", "--part", "all",
                            "--max-images", "3", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    res = json.loads((out / "eval.json").read_text())
    assert res["images"] == 3 and res["format"] == "cornell-aug" and res["part"] == "all"
    assert all(f"top1_j{j}" in res for j in ("0.25", "0.30", "0.35", "0.40"))
    assert res["fppi_curve"] and (out / "miss_rate_vs_fppi.png").is_file()
    # an RG-D detector cannot see these RGB-only images: one line, exit 2
    w2 = tmp_path / "rgd.pt"
    Detector.from_config(get_config("default", input_size=160), seed=0).save(w2)
    rc = evaluate_cmd.main(["--weights", str(w2), "--data", str(DATA), "--format", "cornell-aug"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no depth" in err[0]


@needs_data
def test_shipped_cornell_model_finds_real_grasps():
    # the shipped real-image model (models/detector/CORNELL_RGB_MODEL_CARD.md: 93.0 % top-1 on the
    # 976 image-wise test images) on the first 40 of them: well above chance, RGB only
    from perception.detector import Detector

    det = Detector.from_pretrained("cornell_rgb", backend="torch")
    assert det.cfg.input_mode == "rgb"
    ds = open_dataset(DATA, "cornell-aug", "image", "test")
    hits = 0
    for k in range(40):
        s = ds[k]
        grasps = det.detect(s.rgb, None)
        hits += bool(grasps) and matches_any(grasps[0], s.grasps)
    assert hits >= 24, hits            # >= 60 % (measured 93.0 % on the whole split)


@needs_data
def test_shipped_grconvnet_cornell_model_finds_real_grasps():
    # the shipped GR-ConvNet trained on the real images (models/detector/GRCONVNET_CORNELL_RGB_MODEL_CARD.md)
    # on the first 40 image-wise test images: a correct top grasp on most; the same network with
    # random weights (the same decoding) on almost none
    import torch
    from perception.peers import load_map_detector
    from perception.peers.config import build_network

    det = load_map_detector("grconvnet_cornell_rgb", num_threads=1)
    assert det.cfg.name == "grconvnet" and det.cfg.input_mode == "rgb"
    ds = open_dataset(DATA, "cornell-aug", "image", "test")
    samples = [ds[k] for k in range(40)]
    hits = lambda d: sum(bool(g) and matches_any(g[0], s.grasps)
                         for s, g in zip(samples, d.detect([s.rgb for s in samples], [None] * 40)))
    assert hits(det) >= 28, hits(det)          # measured 37 of these 40 (75.4 % on the whole split)
    torch.manual_seed(0)
    det.model = build_network(det.cfg).eval()                   # untrained: the same decoding, no skill
    assert hits(det) <= 4                      # measured 0 (three random inits)


def test_an_rgb_run_resumes_without_its_options_again(tmp_path):
    """--resume takes the run's own network: an RGB run on cornell-aug resumes without --input-mode
    (the default preset's RG-D input was checked against the images before)."""
    import torch

    from station.commands.train import main as train_main
    root = _write_layout(tmp_path / "aug", originals=tuple(range(100, 110)), augs=1)
    out = tmp_path / "run"
    common = ["--data", str(root), "--format", "cornell-aug", "--split", "image", "--out", str(out),
              "--batch-size", "2", "--workers", "0", "--no-eval", "--set", "backbone_widths=8,16,24,32,48"]
    assert train_main(common + ["--input-mode", "rgb", "--input-size", "128", "--epochs", "1"]) == 0
    assert train_main(common[:-2] + ["--epochs", "2", "--resume"]) == 0
    state = torch.load(out / "last.pt", weights_only=True)
    assert state["step"] == 8 and state["config"]["input_mode"] == "rgb" and state["config"]["input_size"] == 128
