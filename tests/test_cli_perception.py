"""The detector commands (train, eval, detect, bench detector) on bad input, and safe checkpoints.

Bad input: exit status 2, exactly one line on stderr naming the problem, no traceback, and an
output file that existed before is left as it was. Checkpoints load with weights_only=True: a
truncated file and a tampered one (a pickled object that would run code) are refused clearly.
"""

import json
import os

import pytest
import torch
from cli_errors import one_line_error

from perception.config import get_config
from perception.datasets.toy import write_toy_dataset
from perception.detector import (
    DEFAULT_WEIGHTS,
    CheckpointError,
    Detector,
    load_checkpoint,
)
from station.commands import bench_detector, detect, evaluate, train

torch.set_num_threads(1)
SMALL = dict(input_size=160, rpn_post_nms_top_n_test=50, detections_per_img=50)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "d", n_images=4, seed=3)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    path = tmp_path_factory.mktemp("w") / "w.pt"
    Detector.from_config(get_config("default", **SMALL), seed=0).save(path)
    return path


@pytest.fixture(scope="module")
def truncated(weights, tmp_path_factory):
    path = tmp_path_factory.mktemp("bad") / "truncated.pt"
    data = weights.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


class _Payload:
    """Unpickling this calls os.mkdir(marker): what a tampered checkpoint could do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


@pytest.fixture()
def tampered(weights, tmp_path):
    ck = torch.load(weights, weights_only=True)
    ck["meta"] = {"note": _Payload(tmp_path / "pwned")}
    path = tmp_path / "tampered.pt"
    torch.save(ck, path)
    return path


def existing(path, content=b"precious"):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content)
    return path


# ---- checkpoints --------------------------------------------------------------------------------
def test_truncated_checkpoint_is_refused_clearly(truncated):
    with pytest.raises(CheckpointError, match="truncated") as e:
        load_checkpoint(truncated)
    assert str(truncated) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(CheckpointError):
        Detector.from_pretrained(truncated)


def test_tampered_checkpoint_is_refused_without_running_code(tampered, tmp_path):
    with pytest.raises(CheckpointError, match="refused") as e:
        Detector.from_pretrained(tampered)
    msg = str(e.value)
    assert str(tampered) in msg and "mkdir" in msg and "\n" not in msg
    assert not (tmp_path / "pwned").exists()          # nothing was unpickled into a call


def test_shipped_weights_are_weights_only_loadable():
    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("models/detector/default.pt not present")
    ck = torch.load(DEFAULT_WEIGHTS, map_location="cpu", weights_only=True)
    assert ck["format"] == "grasp-station-detector"
    assert all(isinstance(v, torch.Tensor) for v in ck["state_dict"].values())


# ---- train --------------------------------------------------------------------------------------
def test_train_missing_data_dir(capsys, tmp_path):
    out = tmp_path / "run"
    rc = train.main(["--data", str(tmp_path / "nope"), "--out", str(out)])
    one_line_error(capsys, rc, "grasp-station train:", "nope", "dataset directory not found")
    assert not out.exists()


def test_train_out_under_a_file(capsys, toy, tmp_path):
    blocker = existing(tmp_path / "file")
    rc = train.main(["--data", str(toy), "--out", str(blocker / "run")])
    one_line_error(capsys, rc, "is a file, expected a directory")
    assert blocker.read_bytes() == b"precious"


def test_train_resume_from_a_non_training_checkpoint_writes_nothing(capsys, toy, weights, tmp_path):
    out = tmp_path / "run"
    existing(out / "last.pt", weights.read_bytes())  # an inference checkpoint: no optimiser state
    log = existing(out / "log.csv", b"step,loss\n1,0.5\n")
    rc = train.main(["--data", str(toy), "--out", str(out), "--resume", "--workers", "0"])
    one_line_error(capsys, rc, "last.pt", "not a training checkpoint")
    assert log.read_bytes() == b"step,loss\n1,0.5\n" and not (out / "run.json").exists()


def test_train_resume_from_a_tampered_checkpoint(capsys, toy, tampered, tmp_path):
    out = tmp_path / "run"
    existing(out / "last.pt", tampered.read_bytes())
    rc = train.main(["--data", str(toy), "--out", str(out), "--resume", "--workers", "0"])
    one_line_error(capsys, rc, "last.pt", "refused")
    assert not (tmp_path / "pwned").exists() and not (out / "log.csv").exists()


def test_train_truncated_backbone_checkpoint(capsys, toy, truncated, tmp_path):
    rc = train.main(["--data", str(toy), "--out", str(tmp_path / "run"), "--backbone-checkpoint", str(truncated),
                     "--workers", "0"])
    one_line_error(capsys, rc, str(truncated), "truncated")
    assert not (tmp_path / "run").exists()


def test_baseline_checkpoint_is_read_safely(tampered, tmp_path):
    from perception.baselines import BaselineDetector, SingleGraspNet, save
    with pytest.raises(CheckpointError, match="refused"):
        BaselineDetector(tampered)
    assert not (tmp_path / "pwned").exists()
    save(tmp_path / "b.pt", SingleGraspNet(get_config("default", input_size=128)), {"steps": 0})
    assert BaselineDetector(tmp_path / "b.pt").cfg.input_size == 128


def test_train_init_refusals_write_nothing(capsys, toy, weights, tmp_path):
    out = tmp_path / "run"
    base = ["--data", str(toy), "--out", str(out), "--no-eval"]
    cases = [
        (["--init", str(tmp_path / "none.pt")], "none.pt: --init weights not found"),
        (["--init", str(weights), "--resume"], "--init starts a new run"),
        (["--init", str(weights), "--input-mode", "rgb"], "the --init weights"),
        (["--init", str(weights), "--model", "ggcnn"], "--init: an option of our detector"),
        (["--box-loss-weight", "2", "--model", "grconvnet"], "--box-loss-weight: an option of our detector"),
        (["--mix-data", str(tmp_path / "nothing")], "nothing"),
        (["--set", "backbone_widths=16,32"], "--set: resnet_lite needs 5 stage widths"),
        (["--set", "head_hidden=1.5"], "--set: head_hidden='1.5': expected an integer"),
        (["--set", "anchor_size=8,16,24"], "expected FIELD=VALUE"),
        (["--set", "head_hidden=8", "--resume"], "--set starts a new one"),
        (["--init", str(weights), "--set", "head_hidden=8"], "--set do not apply"),
        (["--set", "head_hidden=8", "--model", "ggcnn"], "--set: an option of our detector"),
    ]
    for extra, needle in cases:
        one_line_error(capsys, train.main(base + extra), needle)
    with pytest.raises(SystemExit) as e:                     # argparse's own range check
        train.main(base + ["--mix-data", str(toy), "--mix-fraction", "1.5"])
    one_line_error(capsys, e.value.code, "--mix-fraction: 1.5 is out of range")
    assert not out.exists()


def test_train_dataset_without_manifest(capsys, tmp_path):
    (tmp_path / "empty").mkdir()
    rc = train.main(["--data", str(tmp_path / "empty"), "--out", str(tmp_path / "run")])
    one_line_error(capsys, rc, "manifest.json not found")
    assert not (tmp_path / "run").exists()


# ---- eval ---------------------------------------------------------------------------------------
def test_eval_missing_data(capsys, weights, tmp_path):
    rc = evaluate.main(["--weights", str(weights), "--data", str(tmp_path / "nope")])
    one_line_error(capsys, rc, "grasp-station eval:", "nope", "not found")


@pytest.mark.parametrize("kind", ["truncated", "tampered", "text"])
def test_eval_broken_checkpoint_keeps_eval_json(capsys, toy, truncated, tampered, tmp_path, kind):
    bad = {"truncated": truncated, "tampered": tampered,
           "text": existing(tmp_path / "notes.pt", b"not a checkpoint")}[kind]
    old = existing(tmp_path / "ev" / "eval.json", b'{"old": true}')
    rc = evaluate.main(["--weights", str(bad), "--data", str(toy), "--out", str(tmp_path / "ev")])
    line = one_line_error(capsys, rc, str(bad))
    assert ("refused" in line) if kind == "tampered" else ("not a readable torch checkpoint" in line)
    assert old.read_bytes() == b'{"old": true}'
    assert sorted(p.name for p in (tmp_path / "ev").iterdir()) == ["eval.json"]


def test_eval_out_draws_spread_images_with_truths(weights, toy, tmp_path, capsys):
    # examples.png: 3 of the 4 toy images (first, middle, last) in one row of 4 tiles under a
    # title band; ground truth in green; the caption says whether the top-1 is correct
    import dataclasses

    import cv2
    import numpy as np
    from perception.datasets import open_dataset
    from perception.detect import JAW_BGR, TRUTH_BGR, example_grid

    assert evaluate.main(["--weights", str(weights), "--data", str(toy), "--split", "image", "--part", "all",
                          "--out", str(tmp_path / "ev"), "--examples", "3"]) == 0
    assert "examples.png" in capsys.readouterr().out
    img = cv2.imread(str(tmp_path / "ev" / "examples.png"))
    s = open_dataset(toy, "ours", "image", "all")[0]
    h, w = s.rgb.shape[:2]
    assert img.shape == (28 + h, 4 * w, 3)
    assert (img[28:, 3 * w:] == 255).all()                        # the padding tile is blank

    count = lambda im, bgr: int((np.abs(im.astype(int) - bgr).sum(axis=2) < 30).sum())
    assert (count(example_grid([(s.rgb, [], s.grasps)], "t", cols=1), TRUTH_BGR)
            > count(example_grid([(s.rgb, [], [])], "t", cols=1), TRUTH_BGR) + 100)   # truths drawn
    g = s.grasps[0]
    turned = dataclasses.replace(g, angle_deg=(g.angle_deg + 90) % 180)            # 90 deg off: wrong
    caption = (slice(28 + h - 25, 28 + h), slice(0, 130))
    hit = example_grid([(s.rgb, [g], s.grasps)], "t", cols=1)[caption]
    miss = example_grid([(s.rgb, [turned], s.grasps)], "t", cols=1)[caption]
    assert count(hit, TRUTH_BGR) > count(miss, TRUTH_BGR) + 20          # "top-1 correct" in green
    assert count(miss, JAW_BGR) > count(hit, JAW_BGR) + 20              # "top-1 wrong" in red


def test_eval_spread_sample_and_decoding_options(weights, toy, tmp_path, capsys):
    # --max-images 2 --spread: images spread over the part (those of train --val-images 2), not the first 2
    from perception.datasets import open_dataset
    from perception.evaluate import spread_indices
    ds = open_dataset(toy, "ours", "image", "all")
    base = ["--weights", str(weights), "--data", str(toy), "--split", "image", "--part", "all", "--max-images", "2"]
    truths = {}
    for extra in ([], ["--spread", "--null-rule", "total", "--null-fallback", "3"]):
        out = tmp_path / ("spread" if extra else "first")
        assert evaluate.main(base + extra + ["--out", str(out), "--examples", "0"]) == 0
        res = json.loads((out / "eval.json").read_text())
        truths[bool(extra)] = res["ground_truths"]
        assert res["spread"] is bool(extra) and res["images"] == 2
    assert truths[False] == sum(len(ds[i].grasps) for i in (0, 1))
    assert truths[True] == sum(len(ds[i].grasps) for i in spread_indices(len(ds), 2))
    assert res["null_rule"] == "total" and res["null_fallback"] == 3
    one_line_error(capsys, evaluate.main(base[:-2] + ["--spread"]), "--spread", "pass --max-images")
    one_line_error(capsys, evaluate.main(["--weights", "ggcnn", "--data", str(toy), "--null-fallback", "1"]),
                   "--null-fallback", "peer network")


def test_eval_missing_weights(capsys, toy, tmp_path):
    rc = evaluate.main(["--weights", str(tmp_path / "none.pt"), "--data", str(toy)])
    one_line_error(capsys, rc, "none.pt", "weights file not found")


# ---- detect -------------------------------------------------------------------------------------
def _detect_args(toy, weights, out, rgb=None):
    rgb = rgb or toy / "images" / "000000_rgb.png"
    return ["--weights", str(weights), "--rgb", str(rgb), "--depth", str(toy / "images" / "000000_depth.png"),
            "--out", str(out)]


def test_detect_missing_image(capsys, toy, weights, tmp_path):
    out = existing(tmp_path / "vis.png")
    rc = detect.main(_detect_args(toy, weights, out, rgb=tmp_path / "missing.png"))
    one_line_error(capsys, rc, "grasp-station detect:", "missing.png", "rgb image not found")
    assert out.read_bytes() == b"precious"


def test_detect_unreadable_image_keeps_out(capsys, toy, weights, tmp_path):
    text = existing(tmp_path / "x.png", b"this is text, not a PNG\n")
    out = existing(tmp_path / "vis.png")
    rc = detect.main(_detect_args(toy, weights, out, rgb=text))
    one_line_error(capsys, rc, "x.png", "cannot read rgb image")
    assert out.read_bytes() == b"precious"


def test_detect_out_under_a_file(capsys, toy, weights, tmp_path):
    blocker = existing(tmp_path / "file")
    rc = detect.main(_detect_args(toy, weights, blocker / "vis.png"))
    one_line_error(capsys, rc, "is a file, expected a directory")
    assert blocker.read_bytes() == b"precious"


def test_detect_truncated_weights_keeps_out(capsys, toy, truncated, tmp_path):
    out = existing(tmp_path / "vis.png")
    rc = detect.main(_detect_args(toy, truncated, out))
    one_line_error(capsys, rc, str(truncated), "truncated")
    assert out.read_bytes() == b"precious"


def test_detect_depth_of_another_size(capsys, toy, weights, tmp_path):
    import numpy as np
    small = tmp_path / "d.npy"
    np.save(small, np.full((100, 100), 0.7, np.float32))
    out = existing(tmp_path / "vis.png")
    args = _detect_args(toy, weights, out)
    args[args.index("--depth") + 1] = str(small)
    rc = detect.main(args)
    one_line_error(capsys, rc, "does not match")
    assert out.read_bytes() == b"precious"


# ---- bench detector -----------------------------------------------------------------------------
def test_bench_missing_data_keeps_json(capsys, weights, tmp_path):
    js = existing(tmp_path / "bench.json", b'{"old": true}')
    rc = bench_detector.main(["--weights", str(weights), "--data", str(tmp_path / "nope"), "--images", "1",
                              "--json", str(js)])
    one_line_error(capsys, rc, "grasp-station bench detector:", "nope", "not found")
    assert js.read_bytes() == b'{"old": true}'


def test_bench_truncated_weights_keeps_json(capsys, truncated, tmp_path):
    js = existing(tmp_path / "bench.json", b'{"old": true}')
    rc = bench_detector.main(["--weights", str(truncated), "--images", "1", "--paper-images", "0",
                              "--threads", "1", "--json", str(js)])
    one_line_error(capsys, rc, str(truncated), "truncated")
    assert js.read_bytes() == b'{"old": true}'


def test_bench_json_under_a_file(capsys, weights, tmp_path):
    blocker = existing(tmp_path / "file")
    rc = bench_detector.main(["--weights", str(weights), "--images", "1", "--json", str(blocker / "b.json")])
    one_line_error(capsys, rc, "is a file, expected a directory")


# ---- numbers out of range are refused by the parser -----------------------------------------------
@pytest.mark.parametrize("module, argv, option", [
    (train, ["--data", "d", "--out", "o", "--batch-size", "0"], "--batch-size"),
    (train, ["--data", "d", "--out", "o", "--threads", "0"], "--threads"),
    (evaluate, ["--data", "d", "--max-images", "0"], "--max-images"),
    (detect, ["--rgb", "a.png", "--top-k", "-1"], "--top-k"),
    (detect, ["--rgb", "a.png", "--threads", "0"], "--threads"),
    (bench_detector, ["--images", "0"], "--images"),
    (bench_detector, ["--threads", "1,0"], "--threads"),
])
def test_out_of_range_numbers_are_refused(capsys, module, argv, option):
    with pytest.raises(SystemExit) as e:
        module.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and "Traceback" not in err
