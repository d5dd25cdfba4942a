"""The detector: decoding, input errors, checkpoints, overfitting, the paper preset."""

import json

import numpy as np
import pytest
import torch

from perception.config import DetectorConfig, get_config
from perception.datasets import DetectionTrainSet, collate, open_dataset
from perception.datasets.toy import write_toy_dataset
from perception.detector import CheckpointError, Detector, save_checkpoint
from perception.grasp import class_to_angle
from perception.model import build_model
from perception.preprocess import InputError

torch.set_num_threads(1)
SMALL = dict(input_size=160, rpn_post_nms_top_n_test=50, detections_per_img=50)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "d", n_images=6, seed=3)


@pytest.fixture(scope="module")
def small_det():
    return Detector.from_config(get_config("default", **SMALL), seed=0)


def test_postprocess_decodes_classes_to_angles_exactly(small_det):
    det = small_det
    s = det.cfg.input_size / 480.0
    labels = torch.arange(1, 20)
    boxes = torch.tensor([[40.0, 60.0, 80.0, 70.0]]).repeat(19, 1)
    out = det.postprocess({"boxes": boxes, "labels": labels, "scores": torch.linspace(0.9, 0.1, 19)},
                          det.preprocess(np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32))[1])
    assert [g.score for g in out] == sorted([g.score for g in out], reverse=True)
    for k, g in zip(range(1, 20), out):
        expect = class_to_angle(k)
        assert g.angle_deg == pytest.approx(-90.0 if k == 19 else expect, abs=1e-6)  # 90 wraps to -90
        # box centre (60, 65) in the 160 input -> camera pixels: /s + crop offset (80, 0)
        assert g.center_px == pytest.approx((60 / s + 80, 65 / s), abs=1e-4)
        assert g.opening_px == pytest.approx(40 / s, abs=1e-4) and g.jaw_px == pytest.approx(10 / s, abs=1e-4)


def test_null_class_rejects_and_classes_1_R_share_nms(small_det):
    heads = small_det.model.roi_heads
    props = [torch.tensor([[10.0, 10.0, 50.0, 30.0]] * 3)]
    logits = torch.full((3, 20), -10.0)
    logits[0, 0] = 5.0          # null wins -> rejected even though class 3 is high too
    logits[0, 3] = 4.0
    logits[1, 1] = 5.0          # class 1 ...
    logits[2, 19] = 4.0         # ... and class 19: same orientation, same box -> NMS keeps one
    boxes, scores, labels = heads.postprocess_detections(logits, torch.zeros(3, 80), props, [(160, 160)])
    assert labels[0].tolist() == [1]
    assert scores[0][0] > 0.9


def test_detect_ranked_batched_and_round_trip(small_det, toy, tmp_path):
    ds = open_dataset(toy, "ours", None, "all")
    a, b = ds[0], ds[1]
    single = small_det.detect(a.rgb, a.depth_m)
    batch = small_det.detect([a.rgb, b.rgb], [a.depth_m, b.depth_m])
    assert len(batch) == 2
    assert [g.score for g in single] == sorted((g.score for g in single), reverse=True)
    assert len(batch[0]) == len(single)
    path = tmp_path / "w.pt"
    small_det.save(path, half=False)
    back = Detector.from_pretrained(path)
    again = back.detect(a.rgb, a.depth_m)
    assert np.allclose([g.center_px for g in again], [g.center_px for g in single], atol=1e-3)


def test_input_errors_are_clear(small_det):
    rgb = np.zeros((480, 640, 3), np.uint8)
    depth = np.full((480, 640), 0.7, np.float32)
    with pytest.raises(InputError, match="3 channels"):
        small_det.detect(np.zeros((480, 640, 4), np.uint8), depth)
    with pytest.raises(InputError, match="3 channels"):
        small_det.detect(np.zeros((480, 640), np.uint8), depth)
    bad = depth.copy()
    bad[10, 10] = np.nan
    with pytest.raises(InputError, match="NaN"):
        small_det.detect(rgb, bad)
    assert isinstance(small_det.detect(rgb, bad, nan_as_missing=True), list)
    with pytest.raises(InputError, match="float metres"):
        small_det.detect(rgb, np.full((480, 640), 700, np.uint16))
    with pytest.raises(InputError, match="needs a depth"):
        small_det.detect(rgb, None)
    with pytest.raises(InputError, match="does not match"):
        small_det.detect(rgb, depth[:100])
    with pytest.raises(InputError, match="uint8"):
        small_det.detect(rgb.astype(np.float32) / 255, depth)


def test_checkpoint_errors(small_det, tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        Detector.from_pretrained(tmp_path / "nope.pt")
    p = tmp_path / "w.pt"
    small_det.save(p)
    with pytest.raises(CheckpointError, match="not the requested 'paper'"):
        Detector.from_pretrained(p, preset="paper")
    ck = torch.load(p, weights_only=True)
    ck["version"] = 99
    torch.save(ck, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        Detector.from_pretrained(tmp_path / "v.pt")
    torch.save({"model": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a grasp-station detector"):
        Detector.from_pretrained(tmp_path / "other.pt")
    # weights of one network inside a config describing another
    other = get_config("default", **SMALL).replace(head_hidden=64)
    save_checkpoint(tmp_path / "mix.pt", other, small_det.model.state_dict())
    with pytest.raises(CheckpointError, match="do not fit"):
        Detector.from_pretrained(tmp_path / "mix.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        Detector.from_pretrained(tmp_path / "junk.pt")


def test_loss_falls_when_overfitting(toy):
    torch.manual_seed(0)
    cfg = get_config("default", **SMALL)
    ds = open_dataset(toy, "ours", None, "all")
    ds.records = ds.records[:3]
    batch = collate([DetectionTrainSet(ds, cfg, None)[i] for i in range(3)])
    model = build_model(cfg).train()
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(30):
        loss = sum(model(*batch).values())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:3]), losses


def test_config_round_trip_and_validation():
    cfg = get_config("paper")
    assert DetectorConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        DetectorConfig.from_dict({**cfg.to_dict(), "bogus": 1})
    with pytest.raises(ValueError):
        get_config("default", input_mode="bgr")
    assert get_config("default", input_mode="rgbd").in_channels == 4


def test_paper_preset_builds_runs_and_trains_one_step():
    torch.manual_seed(0)
    cfg = get_config("paper", input_size=128, rpn_pre_nms_top_n_train=200, rpn_post_nms_top_n_train=64,
                     rpn_post_nms_top_n_test=32, box_batch_size_per_image=32, anchor_sizes=(32, 64, 96))
    model = build_model(cfg)
    assert model.backbone[-1][-1].conv3.out_channels == 1024           # layer3: 1024 channels
    x = torch.randint(0, 255, (1, 3, 128, 128), dtype=torch.uint8)
    tgt = [{"boxes": torch.tensor([[30.0, 50.0, 90.0, 70.0]]), "labels": torch.tensor([4])}]
    model.train()
    opt = torch.optim.SGD(model.parameters(), lr=1e-4, momentum=0.9)
    losses = model(x, tgt)
    assert set(losses) == {"loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_box_reg"}
    sum(losses.values()).backward()
    opt.step()
    model.eval()
    with torch.inference_mode():
        out = model(x)
    assert set(out[0]) == {"boxes", "labels", "scores"}


def test_the_box_loss_weight_scales_the_box_loss_in_the_sum_only():
    from perception.train import train_step

    cfg = get_config("default", input_size=128)
    x = torch.randint(0, 255, (1, 3, 128, 128), dtype=torch.uint8)
    tgt = [{"boxes": torch.tensor([[30.0, 50.0, 90.0, 70.0]]), "labels": torch.tensor([4])}]

    def step(weight: float) -> tuple[dict, float]:
        torch.manual_seed(0)
        model = build_model(cfg).train()
        opt = torch.optim.SGD(model.parameters(), lr=0.0)
        torch.manual_seed(1)                                      # the same proposals are sampled
        return train_step(model, opt, x, tgt, 0.0, torch.device("cpu"), 0, {"loss_box_reg": weight})

    plain, plain_sum = step(1.0)
    heavy, heavy_sum = step(3.0)
    assert heavy == plain                                         # reported as the network gives them
    assert plain["loss_box_reg"] > 0                              # the ground truth is a proposal
    assert plain_sum == pytest.approx(sum(plain.values()))
    assert heavy_sum == pytest.approx(sum(plain.values()) + 2.0 * plain["loss_box_reg"])


def test_rgb_and_rgbd_modes_run(toy):
    ds = open_dataset(toy, "ours", None, "all")
    s = ds[0]
    for mode in ("rgb", "rgbd"):
        det = Detector.from_config(get_config("default", input_mode=mode, **SMALL))
        assert isinstance(det.detect(s.rgb, s.depth_m if mode == "rgbd" else None), list)


def test_train_cli_checkpoints_and_resumes(toy, tmp_path):
    from station.commands.train import main as train_main
    out = tmp_path / "run"
    common = ["--data", str(toy), "--out", str(out), "--split", "image", "--input-size", "128",
              "--batch-size", "2", "--workers", "0", "--log-every", "1", "--no-eval"]
    ablation = ["--set", "backbone_widths=8,16,24,32,48", "--set", "anchor_sizes=8,16,24"]
    assert train_main(common + ["--epochs", "1", "--box-loss-weight", "2", *ablation]) == 0
    first = torch.load(out / "last.pt", weights_only=True)        # plain tensors/containers only
    assert first["step"] == 2 and (out / "model.pt").is_file()
    assert train_main(common + ["--epochs", "2", "--resume"]) == 0
    second = torch.load(out / "last.pt", weights_only=True)
    assert second["step"] == 4
    assert second["args"]["box_loss_weight"] == 2.0              # the resumed run keeps its loss
    rows = (out / "log.csv").read_text().strip().splitlines()
    assert rows[0].startswith("step,") and len(rows) == 5       # header + 4 steps, appended on resume
    det = Detector.from_pretrained(out / "model.pt", preset="default")
    assert det.cfg.input_size == 128
    assert det.cfg.backbone_widths == (8, 16, 24, 32, 48) and det.cfg.anchor_sizes == (8, 16, 24)
    assert det.model.backbone.out_channels == 48                         # the network built is the --set one


def test_config_overrides_are_typed_like_the_preset():
    from perception.config import parse_override
    assert parse_override("backbone_widths=12, 24,32,64,96") == ("backbone_widths", (12, 24, 32, 64, 96))
    assert parse_override("aspect_ratios=0.2,0.5,1") == ("aspect_ratios", (0.2, 0.5, 1.0))
    assert parse_override("input_size=256") == ("input_size", 256)
    assert parse_override("box_nms_thresh=0.5") == ("box_nms_thresh", 0.5)
    assert parse_override("crop_xywh=none") == ("crop_xywh", None)
    assert parse_override("null_rule=total") == ("null_rule", "total")
    for bad, needle in [("input_size=3.5", "input_size='3.5': expected an integer"),
                        ("anchor_sizes=8,x,32", "expected comma-separated integers"),
                        ("name=mine", "FIELD one of"), ("input_size", "expected FIELD=VALUE")]:
        with pytest.raises(ValueError, match=needle):
            parse_override(bad)


def test_validation_curve_is_written_and_does_not_change_the_training(toy, tmp_path):
    from perception.validation import read_val_log
    from station.commands.train import main as train_main
    common = ["--data", str(toy), "--split", "image", "--input-size", "128", "--batch-size", "2",
              "--workers", "0", "--log-every", "1", "--no-eval", "--epochs", "1"]
    assert train_main(common + ["--out", str(tmp_path / "plain")]) == 0
    # --val-minutes large: the points are the start (the initial weights) and the end
    assert train_main(common + ["--out", str(tmp_path / "val"), "--val-images", "2", "--val-minutes", "600"]) == 0
    rows = read_val_log(tmp_path / "val" / "val.csv")
    assert [r["step"] for r in rows] == [0, 2] and all(r["images"] == 1 for r in rows)  # the toy's held-out part
    assert all(r["top1_j0.25"] is None or 0.0 <= r["top1_j0.25"] <= 1.0 for r in rows)
    assert (tmp_path / "val" / "training_curves.png").stat().st_size > 0
    a = torch.load(tmp_path / "plain" / "model.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "val" / "model.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)               # same seed, same weights
    # a resumed run keeps its validation sample and appends to the curve
    assert train_main(common[:-1] + ["2", "--out", str(tmp_path / "val"), "--resume"]) == 0
    assert [r["step"] for r in read_val_log(tmp_path / "val" / "val.csv")] == [0, 2, 4]


def test_init_starts_from_the_given_weights_and_mix_data_adds_the_second_set(toy, tmp_path):
    from station.commands.train import main as train_main
    common = ["--split", "image", "--input-size", "128", "--batch-size", "2", "--workers", "0",
              "--log-every", "1", "--no-eval", "--epochs", "1"]
    assert train_main(["--data", str(toy), "--out", str(tmp_path / "a"), *common]) == 0
    src = torch.load(tmp_path / "a" / "model.pt", weights_only=True)
    # lr 0: a fine-tuning run that cannot move must end where its --init weights were
    assert train_main(["--data", str(toy), "--out", str(tmp_path / "b"), "--init", str(tmp_path / "a" / "model.pt"),
                       "--lr", "0", *common]) == 0
    got = torch.load(tmp_path / "b" / "model.pt", weights_only=True)
    assert got["config"]["input_size"] == 128
    params = [k for k, v in src["state_dict"].items() if v.is_floating_point() and "running_" not in k]
    for k in params:                          # (batch-norm statistics move even at lr 0)
        assert torch.equal(src["state_dict"][k], got["state_dict"][k]), k
    # without --init the same lr-0 run keeps its fresh weights, which are not those
    assert train_main(["--data", str(toy), "--out", str(tmp_path / "d"), "--lr", "0", *common]) == 0
    fresh = torch.load(tmp_path / "d" / "model.pt", weights_only=True)["state_dict"]
    assert not all(torch.equal(src["state_dict"][k], fresh[k]) for k in params)
    # mixed batches: the toy set twice at fraction 0.5 doubles the epoch (2 images -> 4 -> 2 steps)
    assert train_main(["--data", str(toy), "--out", str(tmp_path / "c"), "--mix-data", str(toy),
                       "--mix-fraction", "0.5", *common]) == 0
    run = json.loads((tmp_path / "c" / "run.json").read_text())
    assert run["train_images"] == 2 * json.loads((tmp_path / "a" / "run.json").read_text())["train_images"]
    assert torch.load(tmp_path / "c" / "last.pt", weights_only=True)["step"] == run["steps_per_epoch"]


def test_mixed_train_set_draws_its_share_per_epoch():
    from perception.datasets import MixedTrainSet

    class Set:
        def __init__(self, tag, n):
            self.tag, self.n, self.epoch = tag, n, None

        def __len__(self):
            return self.n

        def set_epoch(self, e):
            self.epoch = e

        def __getitem__(self, i):
            return (self.tag, i)

    real, synth = Set("real", 30), Set("synth", 1000)
    mixed = MixedTrainSet(real, synth, 0.25, seed=0)
    assert len(mixed) == 40                                       # 30 real + 10 synthetic = 25 %
    first = [mixed[i] for i in range(len(mixed))]
    assert [t for t, _ in first].count("real") == 30 and first[:30] == [("real", i) for i in range(30)]
    mixed.set_epoch(1)
    assert real.epoch == synth.epoch == 1
    second = [mixed[i] for i in range(30, 40)]
    assert second != first[30:]                                   # a new draw each epoch ...
    mixed.set_epoch(0)
    assert [mixed[i] for i in range(40)] == first                 # ... and the same one for the same epoch
    with pytest.raises(ValueError):
        MixedTrainSet(real, synth, 1.0)


def test_detect_cli_draws_and_bench_runs(small_det, toy, tmp_path, capsys):
    import json

    from station.commands.bench_detector import main as bench_main
    from station.commands.detect import main as detect_main
    w = tmp_path / "w.pt"
    small_det.save(w)
    out = tmp_path / "vis.png"
    rgb = toy / "images" / "000000_rgb.png"
    depth = toy / "images" / "000000_depth.png"
    assert detect_main(["--weights", str(w), "--rgb", str(rgb), "--depth", str(depth), "--out", str(out),
                        "--json", str(tmp_path / "g.json")]) == 0
    import cv2
    assert cv2.imread(str(out)).shape == (480, 640, 3)
    assert "grasps" in json.loads((tmp_path / "g.json").read_text())
    capsys.readouterr()
    assert detect_main(["--weights", str(w), "--rgb", str(rgb), "--depth", str(tmp_path / "none.png")]) == 2
    assert "none.png: depth image not found" in capsys.readouterr().err
    j = tmp_path / "bench.json"
    assert bench_main(["--weights", str(w), "--data", str(toy), "--images", "3", "--paper-images", "0",
                       "--threads", "1", "--json", str(j)]) == 0
    assert json.loads(j.read_text())["rows"][0]["images"] == 3


def test_null_rule_total_keeps_spread_angle_mass(small_det):
    import copy
    heads = copy.deepcopy(small_det.model.roi_heads)
    props = [torch.tensor([[10.0, 10.0, 50.0, 30.0]])]
    logits = torch.full((1, 20), 0.0)
    logits[0, 0] = 2.0          # p(null) ~ 0.28: best single class, but < the 19 angle classes together
    logits[0, 5] = 0.5
    _, _, labels = heads.postprocess_detections(logits, torch.zeros(1, 80), props, [(160, 160)])
    assert labels[0].numel() == 0                       # paper rule: rejected
    heads.null_rule = "total"
    _, scores, labels = heads.postprocess_detections(logits, torch.zeros(1, 80), props, [(160, 160)])
    assert labels[0].tolist() == [5] and 0.7 < float(scores[0][0]) < 0.75


def test_null_fallback_keeps_the_least_null_when_all_are_rejected(small_det):
    import copy
    heads = copy.deepcopy(small_det.model.roi_heads)
    heads.null_rule = "total"
    props = [torch.tensor([[10.0, 10.0, 50.0, 30.0], [100.0, 100.0, 140.0, 120.0], [60.0, 60.0, 90.0, 80.0]])]
    logits = torch.full((3, 20), -10.0)
    logits[:, 0] = 5.0                                  # every proposal: null
    logits[0, 4], logits[1, 7], logits[2, 2] = 4.0, 3.0, 1.0
    _, _, labels = heads.postprocess_detections(logits, torch.zeros(3, 80), props, [(160, 160)])
    assert labels[0].numel() == 0                       # the paper: no grasp
    heads.null_fallback = 2
    _, scores, labels = heads.postprocess_detections(logits, torch.zeros(3, 80), props, [(160, 160)])
    assert labels[0].tolist() == [4, 7]                 # the two least null, best first
    assert float(scores[0][0]) > float(scores[0][1]) and float(scores[0][0]) < 0.5
    logits[2, 2] = 9.0                                  # one passes the rule: no fallback at all
    _, _, labels = heads.postprocess_detections(logits, torch.zeros(3, 80), props, [(160, 160)])
    assert labels[0].tolist() == [2]
    with pytest.raises(ValueError, match="null_fallback"):
        small_det.cfg.replace(null_fallback=-1)


def test_shipped_weights_load_and_detect(toy):
    from perception.detector import DEFAULT_WEIGHTS
    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("models/detector/default.pt not present")
    det = Detector.from_pretrained()
    assert det.cfg.name == "default" and det.cfg.null_rule == "total"   # chosen by the pick trials (model card)
    assert det.cfg.null_fallback == 3                                   # likewise (the household bowl)
    assert DEFAULT_WEIGHTS.stat().st_size < 30e6
    s = open_dataset(toy, "ours", None, "all")[0]
    grasps = det.detect(s.rgb, s.depth_m)
    assert all(0 <= g.center_px[0] < 640 and 0 <= g.center_px[1] < 480 for g in grasps)
