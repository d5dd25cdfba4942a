"""GG-CNN and GR-ConvNet as peers of our detector (perception/peers, docs/peers.md).

Maps <-> grasps round trip through the input transform, the networks' shapes and sizes, training
on the toy set through ``grasp-station train --model`` (the loss falls, --resume continues the
step, RGB-only data is refused for GG-CNN), checkpoints (round trip, tampered / truncated /
foreign files refused), our detector's interface, and the eval / bench commands on a peer.
"""

from __future__ import annotations

import csv
import math
import os

import cv2
import numpy as np
import pytest
import torch
from cli_errors import one_line_error

from perception.checkpoints import CheckpointError
from perception.datasets import open_dataset
from perception.datasets.toy import write_toy_dataset
from perception.detector import DEFAULT_WEIGHTS
from perception.grasp import Grasp, angle_difference_deg
from perception.peers import MapDetector, get_peer_config, load_map_detector
from perception.peers.config import build_network
from perception.peers.maps import decode_maps, find_peaks, render_maps
from perception.peers.train import train_peer
from perception.preprocess import InputError, base_transform, transform_grasp
from perception.train import TrainingInputError, TrainOptions
from perception.weights import resolve_weights
from station.commands import bench_detector, evaluate, train

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "d", n_images=6, seed=3)


def _args(toy, out, *extra):
    return ["--data", str(toy), "--out", str(out), "--split", "image", "--batch-size", "2", "--workers", "0",
            "--log-every", "1", *extra]


@pytest.fixture(scope="module")
def ggcnn_run(toy, tmp_path_factory):
    """20 steps of GG-CNN at 96 px on the toy set (5 train images, batch 2), no augmentation."""
    out = tmp_path_factory.mktemp("runs") / "ggcnn"
    rc = train.main(_args(toy, out, "--model", "ggcnn", "--input-size", "96", "--epochs", "10", "--warmup", "2",
                          "--lr", "3e-3", "--no-augment", "--no-eval"))
    assert rc == 0
    return out


# ---- maps ---------------------------------------------------------------------------------------
def test_maps_round_trip_through_the_input_transform():
    cfg = get_peer_config("ggcnn")                     # 480 x 480 crop at x 80 -> 300 x 300
    M = base_transform(cfg, (640, 480))
    truths = [Grasp((200.0, 120.0), 0.0, 90.0, 24.0), Grasp((430.5, 140.2), 37.0, 120.0, 30.0),
              Grasp((180.3, 350.8), -62.0, 70.0, 24.0), Grasp((420.0, 360.0), 88.0, 140.0, 28.0)]
    maps = render_maps([transform_grasp(g, M) for g in truths], cfg.input_size, cfg.max_width_px)
    assert maps.shape == (4, 300, 300) and set(np.unique(maps[0])) == {0.0, 1.0}
    assert np.allclose(maps[1][maps[0] == 0], 1.0) and np.allclose(maps[2][maps[0] == 0], 0.0)
    found = decode_maps(maps, M, cfg.max_width_px)
    assert len(found) == len(truths)
    assert all(a.score >= b.score for a, b in zip(found, found[1:]))            # ranked by Q
    for t in truths:
        g = min(found, key=lambda f: math.dist(f.center_px, t.center_px))
        assert math.dist(g.center_px, t.center_px) <= 2.0, (g, t)
        assert angle_difference_deg(g.angle_deg, t.angle_deg) <= 5.0, (g, t)
        assert abs(g.opening_px - t.opening_px) <= 0.05 * t.opening_px, (g, t)
        assert g.jaw_px == pytest.approx(g.opening_px / 2)


def test_q_is_the_centre_third_and_width_is_clipped():
    g = Grasp((50.0, 50.0), 0.0, 60.0, 20.0)
    pos, _, _, width = render_maps([g, Grasp((20.0, 90.0), 0.0, 400.0, 6.0)], 100, 150.0)
    xs = np.nonzero(pos[50])[0]
    assert 19 <= len(xs) <= 21 and abs(xs.mean() - 50) <= 0.5          # 60 / 3 along the closing axis
    ys = np.nonzero(pos[:80, 50])[0]
    assert 19 <= len(ys) <= 21 and abs(ys.mean() - 50) <= 0.5          # the full jaw across it
    assert width[50, 50] == pytest.approx(60 / 150) and width[90, 20] == 1.0


def test_peaks_respect_distance_threshold_and_count():
    q = np.zeros((60, 60), np.float32)
    for (r, c), v in {(10, 10): 0.9, (10, 14): 0.8, (40, 40): 0.7, (50, 10): 0.3, (30, 30): 0.04}.items():
        q[r, c] = v
    pk = find_peaks(q, min_distance=5, threshold=0.05, num_peaks=10)
    assert pk.tolist() == [[10, 10], [40, 40], [50, 10]]
    assert find_peaks(q, 5, 0.05, 2).tolist() == [[10, 10], [40, 40]]
    assert find_peaks(q, 2, 0.5, 10).tolist() == [[10, 10], [10, 14], [40, 40]]


# ---- networks -----------------------------------------------------------------------------------
@pytest.mark.parametrize("arch, mode, size, channels", [("ggcnn", "depth", 300, 1), ("grconvnet", "rgbd", 224, 4),
                                                        ("grconvnet", "depth", 224, 1), ("grconvnet", "rgb", 224, 3)])
def test_output_maps_have_the_input_size(arch, mode, size, channels):
    cfg = get_peer_config(arch, input_mode=mode)
    assert cfg.input_size == size and cfg.in_channels == channels
    net = build_network(cfg).eval()
    with torch.inference_mode():
        y = net(torch.randn(2, channels, size, size))
    assert y.shape == (2, 4, size, size)


def test_parameter_counts():
    count = lambda cfg: sum(p.numel() for p in build_network(cfg).parameters())
    n = count(get_peer_config("grconvnet"))
    assert n == 1_900_900 and abs(n - 1.9e6) < 0.05e6                   # the paper: 1.9 M
    assert count(get_peer_config("ggcnn")) == 62_420                    # the paper: 62 k


def test_config_refuses_what_the_networks_cannot_take():
    with pytest.raises(ValueError, match="depth"):
        get_peer_config("ggcnn", input_mode="rgb")
    with pytest.raises(ValueError, match="multiple of 12"):
        get_peer_config("ggcnn", input_size=128)
    with pytest.raises(ValueError, match="multiple of 4"):
        get_peer_config("grconvnet", input_size=222)


# ---- training -----------------------------------------------------------------------------------
def _losses(run):
    with open(run / "log.csv") as f:
        return [(int(r["step"]), float(r["loss"])) for r in csv.DictReader(f)]


def test_twenty_steps_lower_the_loss(ggcnn_run):
    rows = _losses(ggcnn_run)
    assert [s for s, _ in rows] == list(range(1, 21))
    loss = [v for _, v in rows]
    assert np.mean(loss[-5:]) < 0.6 * np.mean(loss[:3]), loss
    ck = torch.load(ggcnn_run / "last.pt", weights_only=True)
    assert ck["format"] == "grasp-station-map-detector" and ck["step"] == 20 and ck["args"]["model"] == "ggcnn"
    assert ck["config"]["name"] == "ggcnn" and ck["config"]["input_size"] == 96


def test_resume_continues_the_step(toy, tmp_path, capsys):
    out = tmp_path / "gr"
    common = _args(toy, out, "--model", "grconvnet", "--input-size", "64", "--no-eval")
    assert train.main(common + ["--epochs", "1"]) == 0
    assert torch.load(out / "last.pt", weights_only=True)["step"] == 2
    assert train.main(common + ["--epochs", "2", "--resume"]) == 0
    assert torch.load(out / "last.pt", weights_only=True)["step"] == 4
    assert [s for s, _ in _losses(out)] == [1, 2, 3, 4]                 # log.csv appended
    capsys.readouterr()
    rc = train.main(_args(toy, out, "--model", "ggcnn", "--epochs", "3", "--resume"))
    one_line_error(capsys, rc, "grconvnet run, not ggcnn")
    rc = train.main(_args(toy, out, "--epochs", "3", "--resume"))          # without --model: ours
    one_line_error(capsys, rc, "pass its --model")
    det = MapDetector.from_pretrained(out / "model.pt")
    assert det.cfg.name == "grconvnet" and det.cfg.input_mode == "rgbd" and det.cfg.input_size == 64


def _cornell_aug_layout(root):
    (root / "images").mkdir(parents=True)
    (root / "annotations").mkdir()
    img = np.full((224, 224, 3), 200, np.uint8)
    for o in (100, 101, 102, 103, 104):
        stem = f"pcd{o:04d}r_preprocessed_1"
        cv2.imwrite(str(root / "images" / f"{stem}.jpg"), img)
        (root / "annotations" / f"{stem}.txt").write_text("10 50 60 90 80\n")
    return root


def test_ggcnn_refuses_rgb_only_data(tmp_path, capsys):
    data = _cornell_aug_layout(tmp_path / "cornell")
    out = tmp_path / "run"
    rc = train.main(["--model", "ggcnn", "--data", str(data), "--format", "cornell-aug", "--out", str(out)])
    one_line_error(capsys, rc, "--model ggcnn", "no depth")
    assert not out.exists()
    rc = train.main(["--model", "grconvnet", "--data", str(data), "--format", "cornell-aug", "--out", str(out)])
    one_line_error(capsys, rc, "--input-mode rgb")
    with pytest.raises(TrainingInputError, match="no depth"):            # the library refuses too
        train_peer(TrainOptions(model="ggcnn", data=data, format="cornell-aug", split="image", out=out))
    assert not out.exists()


def test_cli_refuses_detector_options_and_bad_sizes(toy, tmp_path, capsys):
    out = tmp_path / "run"
    one_line_error(capsys, train.main(_args(toy, out, "--model", "ggcnn", "--preset", "paper")), "--preset")
    one_line_error(capsys, train.main(_args(toy, out, "--model", "ggcnn", "--input-size", "100")), "multiple of 12")
    one_line_error(capsys, train.main(_args(toy, out, "--input-mode", "depth")), "--model ggcnn")
    assert not out.exists()


# ---- checkpoints and the detector interface -----------------------------------------------------
class _Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def test_checkpoint_round_trip_and_bad_files(tmp_path, toy):
    det = MapDetector.from_config(get_peer_config("grconvnet", input_size=64), seed=1)
    path = tmp_path / "gr.pt"
    det.save(path, half=False)
    back = MapDetector.from_pretrained(path, overrides={"peak_threshold": -10.0})
    assert back.cfg == det.cfg.replace(peak_threshold=-10.0)
    s = open_dataset(toy, "ours", None, "all")[0]
    x, _ = det.preprocess(s.rgb, s.depth_m)
    with torch.inference_mode():
        assert torch.equal(det.model(x[None]), back.model(x[None]))
    ck = torch.load(path, weights_only=True)
    ck["meta"] = {"note": _Payload(tmp_path / "pwned")}
    torch.save(ck, tmp_path / "tampered.pt")
    with pytest.raises(CheckpointError, match="refused"):
        MapDetector.from_pretrained(tmp_path / "tampered.pt")
    assert not (tmp_path / "pwned").exists()
    data = path.read_bytes()
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_map_detector(tmp_path / "truncated.pt")
    if DEFAULT_WEIGHTS.is_file():
        with pytest.raises(CheckpointError, match="not a GG-CNN / GR-ConvNet checkpoint"):
            load_map_detector(DEFAULT_WEIGHTS)
    with pytest.raises(CheckpointError, match="cannot override"):
        MapDetector.from_pretrained(path, overrides={"input_size": 96})


def test_shipped_names_resolve_beside_our_weights():
    for name in ("ggcnn", "grconvnet"):
        p = resolve_weights(name)
        assert p == DEFAULT_WEIGHTS.parent / f"{name}.pt"
        if p.is_file():
            assert load_map_detector(name).cfg.name == name
        else:
            with pytest.raises(FileNotFoundError, match=f"--model {name}"):
                load_map_detector(name)


@pytest.fixture(scope="module")
def toy12(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy12") / "d", n_images=12, seed=3)


@pytest.mark.parametrize("name", ["ggcnn", "grconvnet"])
def test_shipped_peers_rank_a_labelled_grasp_first(name, toy12):
    """The shipped weights work outside their training data: on 12 toy scenes (another renderer)
    their top-1 matches a label on most images (measured: GG-CNN 12, GR-ConvNet 11 of 12; random
    weights: none)."""
    from perception.evaluate import evaluate

    if not resolve_weights(name).is_file():
        pytest.skip(f"models/detector/{name}.pt not present")
    res = evaluate(load_map_detector(name, num_threads=1), open_dataset(toy12, "ours", None, "all"), progress=False)
    assert res["top1_j0.25"] >= 0.75


def test_detect_has_our_detectors_interface(ggcnn_run, toy):
    det = MapDetector.from_pretrained(ggcnn_run / "model.pt", overrides={"peak_threshold": -10.0})
    ds = open_dataset(toy, "ours", None, "all")
    a, b = ds[0], ds[1]
    grasps = det.detect(a.rgb, a.depth_m)
    assert grasps and all(isinstance(g, Grasp) for g in grasps)
    assert all(g.score >= h.score for g, h in zip(grasps, grasps[1:]))
    xs = [g.center_px[0] for g in grasps]
    assert 80 <= min(xs) and max(xs) <= 560                              # camera pixels of the crop
    assert det.detect(a.rgb, a.depth_m, top_k=3) == grasps[:3]
    thr = grasps[len(grasps) // 2].score
    assert det.detect(a.rgb, a.depth_m, score_threshold=thr) == [g for g in grasps if g.score >= thr]
    batch = det.detect([a.rgb, b.rgb], [a.depth_m, b.depth_m])
    assert len(batch) == 2 and len(batch[0]) == len(grasps)
    assert np.allclose([g.center_px for g in batch[0][:5]], [g.center_px for g in grasps[:5]], atol=1e-3)
    holes = a.depth_m.copy()
    holes[:40] = np.nan
    assert isinstance(det.detect(a.rgb, holes, top_k=5, score_threshold=None, nan_as_missing=True), list)
    with pytest.raises(InputError, match="NaN"):
        det.detect(a.rgb, holes)
    with pytest.raises(InputError, match="needs a depth image"):
        det.detect(a.rgb, None)
    got, ms = det.profile(a.rgb, a.depth_m)
    assert got == grasps and set(ms) == {"preprocess", "network", "decoding", "total"}


# ---- eval and bench commands on a peer checkpoint -----------------------------------------------
def test_eval_and_bench_take_a_peer_checkpoint(ggcnn_run, toy, tmp_path, capsys):
    import json
    weights = str(ggcnn_run / "model.pt")
    assert evaluate.main(["--weights", weights, "--data", str(toy), "--split", "image",
                          "--out", str(tmp_path / "ev")]) == 0
    res = json.loads((tmp_path / "ev" / "eval.json").read_text())
    assert res["preset"] == "ggcnn" and res["images"] == 1 and "top1_j0.25" in res
    capsys.readouterr()
    rc = evaluate.main(["--weights", weights, "--data", str(toy), "--null-rule", "total"])
    one_line_error(capsys, rc, "--null-rule")
    js = tmp_path / "bench.json"
    assert bench_detector.main(["--images", "2", "--paper-images", "0", "--threads", "1", "--backends", "torch",
                                "--peers", weights, "--json", str(js)]) == 0
    rows = json.loads(js.read_text())["peers"]
    assert [r["threads"] for r in rows] == [1, 1] and rows[1]["network"].startswith("ggcnn")
    assert all(r[k] > 0 for r in rows for k in ("preprocess_ms", "network_ms", "median_ms"))
    capsys.readouterr()
    one_line_error(capsys, bench_detector.main(["--peers", str(tmp_path / "none.pt"), "--json", str(js)]),
                   "none.pt")
