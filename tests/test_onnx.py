"""The onnx backend: export, torch vs ONNX Runtime outputs, the export cache, export-onnx on bad input.

Tolerance (the two backends share all data-dependent code; only the dense and head graphs differ,
by float rounding, about 1e-5 on the logits): the same number of ranked grasps in the same order,
centre and size within 1e-3 camera px, angle within 1e-6 deg (the same angle class), score within
1e-4. Observed with the shipped weights: about 2e-5 px and 2e-6 in score. A near tie in a score
can swap two ranks: an untrained network (the fallback when the shipped weights are absent) scores
nearly every grasp alike, so for it the grasps are compared as sets.
"""

import json

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")
pytest.importorskip("onnx")

from cli_errors import one_line_error  # noqa: E402

from perception.checkpoints import CheckpointError  # noqa: E402
from perception.config import get_config  # noqa: E402
from perception.datasets import open_dataset  # noqa: E402
from perception.datasets.toy import write_toy_dataset  # noqa: E402
from perception.detector import DEFAULT_WEIGHTS, Detector, default_onnx_path  # noqa: E402
from perception.onnx_backend import head_path  # noqa: E402
from station.commands import bench_detector, export_onnx  # noqa: E402

torch.set_num_threads(1)
PX, DEG, SCORE = 1e-3, 1e-6, 1e-4


TRAINED = DEFAULT_WEIGHTS.is_file()


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    """The shipped weights, else an untrained default-preset detector (seed 0)."""
    if TRAINED:
        return DEFAULT_WEIGHTS
    path = tmp_path_factory.mktemp("w") / "untrained.pt"
    Detector.from_config("default", seed=0).save(path, half=False)
    return path


@pytest.fixture(scope="module")
def export(weights, tmp_path_factory):
    return tmp_path_factory.mktemp("onnx") / "det.onnx"


@pytest.fixture(scope="module")
def backends(weights, export):
    torch_det = Detector.from_pretrained(weights, num_threads=1)
    onnx_det = Detector.from_pretrained(weights, num_threads=1, backend="onnx", onnx_path=export)
    return torch_det, onnx_det


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = write_toy_dataset(tmp_path_factory.mktemp("toy") / "d", n_images=3, seed=5)
    ds = open_dataset(root, "ours", None, "all")
    return [(ds[i].rgb, ds[i].depth_m) for i in range(3)]


def close(p, q) -> bool:
    return (np.allclose(p.center_px, q.center_px, rtol=0, atol=PX)
            and abs(p.opening_px - q.opening_px) <= PX and abs(p.jaw_px - q.jaw_px) <= PX
            and abs(p.angle_deg - q.angle_deg) <= DEG and abs(p.score - q.score) <= SCORE)


def assert_same_grasps(a, b, ranked: bool = True):
    """Same grasps within the tolerances, in the same order (``ranked``), or as sets: an untrained
    network scores nearly every grasp alike (about 1 / 20), so rounding reorders its ties."""
    assert len(a) == len(b)
    if ranked:
        for i, (p, q) in enumerate(zip(a, b)):
            assert close(p, q), (i, p, q)
        return
    left = list(b)
    for p in a:
        j = next((j for j, q in enumerate(left) if close(p, q)), None)
        assert j is not None, p
        left.pop(j)


def test_export_writes_both_stages_and_the_outputs_match(backends, export, scenes):
    torch_det, onnx_det = backends
    assert export.is_file() and head_path(export).is_file()
    assert onnx_det.backend == "onnx" and "exported" in onnx_det.onnx_source
    total = 0
    for rgb, depth in scenes:
        a, b = torch_det.detect(rgb, depth), onnx_det.detect(rgb, depth)
        assert_same_grasps(a, b, ranked=TRAINED)
        total += len(a)
    assert total > 0
    # batches go through the dynamic batch axis
    for a, b in zip(torch_det.detect([s[0] for s in scenes], [s[1] for s in scenes]),
                    onnx_det.detect([s[0] for s in scenes], [s[1] for s in scenes])):
        assert_same_grasps(a, b, ranked=TRAINED)


def test_stages_are_the_torch_forward_exactly(backends, scenes):
    torch_det, _ = backends
    x = torch.stack([torch_det.preprocess(r, d)[0] for r, d in scenes])
    with torch.inference_mode():
        ref, got = torch_det.model(x), torch_det.network(x)
    # the same computation in stages: equal up to float summation order (thread counts set by
    # other tests change how convolutions reduce)
    for a, b in zip(ref, got):
        assert torch.equal(a["labels"], b["labels"])
        assert torch.allclose(a["boxes"], b["boxes"], atol=1e-3, rtol=0)
        assert torch.allclose(a["scores"], b["scores"], atol=1e-5, rtol=0)


def test_profile_times_every_stage(backends, scenes):
    for det in backends:
        grasps, ms = det.profile(*scenes[0])
        assert set(ms) == {"preprocess", "backbone", "proposals", "heads", "decoding", "total"}
        assert ms["total"] == pytest.approx(sum(v for k, v in ms.items() if k != "total"))
        assert_same_grasps(grasps, det.detect(*scenes[0]))


def test_no_proposals_gives_no_grasps(backends):
    _, onnx_det = backends
    r = onnx_det.cfg.head_reduce_channels
    logits, deltas = onnx_det.onnx.head(torch.zeros(0, r, 7, 7))
    assert logits.shape == (0, onnx_det.cfg.num_classes) and deltas.shape == (0, 4 * onnx_det.cfg.num_classes)


def test_the_export_is_loaded_again_and_other_weights_are_refused(weights, export, backends):
    again = Detector.from_pretrained(weights, backend="onnx", onnx_path=export)
    assert again.onnx_source == str(export)  # loaded, not exported again
    assert Detector.from_pretrained(weights, onnx_path=export).backend == "onnx"  # auto
    assert Detector.from_pretrained(weights, onnx_path=export, backend="torch").onnx is None
    other = Detector.from_config(get_config("default", input_size=160), seed=1)
    with pytest.raises(CheckpointError, match="other weights"):
        Detector(other.model, other.cfg, backend="onnx", onnx_path=export)
    with pytest.raises(ValueError, match="backend"):
        Detector(other.model, other.cfg, backend="tensorrt")


def test_the_cache_beside_the_weights_is_replaced_when_stale(tmp_path):
    small = Detector.from_config(get_config("default", input_size=160, rpn_post_nms_top_n_test=50), seed=0)
    w = tmp_path / "w.pt"
    small.save(w, half=False)
    assert Detector.from_pretrained(w).backend == "torch"  # auto: no export there, none made
    cache = default_onnx_path(w)
    assert not cache.exists()
    cache.write_bytes(b"stale")
    head_path(cache).write_bytes(b"stale")
    det = Detector.from_pretrained(w, backend="onnx")
    assert det.onnx_source == f"{cache} (exported)" and cache.stat().st_size > 1000
    assert Detector.from_pretrained(w).backend == "onnx"  # auto: the export of these weights is there
    other = Detector.from_config(get_config("default", input_size=160, rpn_post_nms_top_n_test=50), seed=1)
    other.save(w, half=False)  # retrained: the cache is stale, auto falls back to torch
    assert Detector.from_pretrained(w).backend == "torch"


# ---- export-onnx on bad input: one line, exit 2, nothing written --------------------------------


def test_export_missing_weights(capsys, tmp_path):
    out = tmp_path / "x.onnx"
    out.write_bytes(b"precious")
    rc = export_onnx.main(["--weights", str(tmp_path / "nope.pt"), "--out", str(out)])
    one_line_error(capsys, rc, "grasp-station export-onnx:", "nope.pt", "not found")
    assert out.read_bytes() == b"precious"


def test_export_into_a_file_as_directory(capsys, weights, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_bytes(b"precious")
    rc = export_onnx.main(["--weights", str(weights), "--out", str(blocker / "x.onnx")])
    one_line_error(capsys, rc, "is a file, expected a directory")
    assert blocker.read_bytes() == b"precious"


def test_export_needs_an_onnx_name(capsys, weights, tmp_path):
    rc = export_onnx.main(["--weights", str(weights), "--out", str(tmp_path / "x.txt")])
    one_line_error(capsys, rc, "x.txt", ".onnx")
    assert not list(tmp_path.iterdir())


def test_export_refuses_a_truncated_checkpoint(capsys, weights, tmp_path):
    bad = tmp_path / "t.pt"
    bad.write_bytes(weights.read_bytes()[:1000])
    rc = export_onnx.main(["--weights", str(bad), "--out", str(tmp_path / "x.onnx")])
    one_line_error(capsys, rc, str(bad))
    assert not (tmp_path / "x.onnx").exists()


def test_bench_times_both_backends_side_by_side(capsys, weights, export, backends, tmp_path):
    js = tmp_path / "b.json"
    rc = bench_detector.main(["--weights", str(weights), "--images", "2", "--paper-images", "0",
                              "--threads", "1", "--onnx", str(export), "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 0 and "as fast as torch" in out
    res = json.loads(js.read_text())
    assert [r["backend"] for r in res["rows"]] == ["torch", "onnx"]
    assert all(r[f"{s}_ms"] > 0 for r in res["rows"]
               for s in ("preprocess", "backbone", "proposals", "heads", "decoding"))
    assert res["onnx_speedup"]["1"] > 0


def test_bench_times_a_baseline_in_the_same_run(capsys, weights, tmp_path):
    other = tmp_path / "other.pt"
    Detector.from_config(get_config("default", input_size=160), seed=1).save(other)
    js = tmp_path / "b.json"
    rc = bench_detector.main(["--weights", str(other), "--baseline", str(weights), "--images", "2",
                              "--paper-images", "0", "--threads", "1", "--backends", "torch", "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 0 and "the baseline's median" in out
    res = json.loads(js.read_text())
    rows = {r["network"]: r for r in res["rows"]}
    assert sorted(rows) == ["baseline", "weights"] and rows["weights"]["weights"] == str(other)
    assert res["over_baseline"]["torch"]["1"] == pytest.approx(rows["weights"]["median_ms"] / rows["baseline"]["median_ms"])
    assert res["default_best_ms"] == rows["weights"]["median_ms"]


def test_bench_missing_baseline_file(capsys, weights, tmp_path):
    rc = bench_detector.main(["--weights", str(weights), "--baseline", str(tmp_path / "gone.pt"), "--images", "1",
                              "--json", str(tmp_path / "b.json")])
    one_line_error(capsys, rc, "--baseline", "gone.pt")
    assert not (tmp_path / "b.json").exists()


def test_bench_missing_onnx_file(capsys, weights, tmp_path):
    rc = bench_detector.main(["--weights", str(weights), "--images", "1", "--onnx", str(tmp_path / "n.onnx"),
                              "--json", str(tmp_path / "b.json")])
    one_line_error(capsys, rc, "n.onnx", "not found")
    assert not (tmp_path / "b.json").exists()
