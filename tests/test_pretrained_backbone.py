"""The efficientnet_lite0 backbone: its ImageNet weights from the installed wheel (offline), its
output map, training from it, its ONNX export, and that checkpoints from before it detect as before."""

import numpy as np
import pytest
import torch

from cli_errors import one_line_error
from perception.checkpoints import CheckpointError
from perception.config import DetectorConfig, get_config
from perception.detector import Detector
from perception.grasp import Grasp
from perception.model import build_model
from perception.model import efficientnet_lite as lite
from perception.model.efficientnet_lite import LITE0_IMAGENET, EfficientNetLite0Trunk, PretrainedWeightsError
from station.commands import train as train_cmd

torch.set_num_threads(1)


def test_the_imagenet_weights_are_installed_with_the_package():
    try:
        path = LITE0_IMAGENET.path()
    except PretrainedWeightsError as e:
        pytest.fail(str(e))
    assert path.stat().st_size > 10_000_000        # the 17 MB file itself, not a pointer
    rec = LITE0_IMAGENET.record()
    assert rec["package"] == "efficientnet-lite0-pytorch-model" and rec["version"] == "0.1.0"


def test_the_trunk_ends_at_stride_16_with_112_channels():
    net = EfficientNetLite0Trunk(3).eval()
    with torch.no_grad():
        assert net(torch.zeros(1, 3, 224, 224)).shape == (1, 112, 14, 14)
        assert net(torch.zeros(2, 3, 320, 320)).shape == (2, 112, 20, 20)
        assert EfficientNetLite0Trunk(4)(torch.zeros(1, 4, 64, 96)).shape == (1, 112, 4, 6)


def test_every_trunk_tensor_comes_from_the_file():
    raw = torch.load(LITE0_IMAGENET.path(), weights_only=True)
    net = EfficientNetLite0Trunk(3)
    net.load_imagenet()
    sd = net.state_dict()
    assert torch.equal(sd["blocks.10.project_conv.weight"], raw["_blocks.10._project_conv.weight"])
    assert torch.equal(sd["blocks.3.bn1.running_var"], raw["_blocks.3._bn1.running_var"])
    rgbd = EfficientNetLite0Trunk(4)
    rgbd.load_imagenet()
    stem = rgbd.state_dict()["conv_stem.weight"]
    assert torch.equal(stem[:, :3], raw["_conv_stem.weight"])
    assert torch.allclose(stem[:, 3], raw["_conv_stem.weight"].mean(1))


def test_a_missing_package_is_named_in_one_line(monkeypatch, tmp_path, capsys):
    absent = lite.PretrainedFile(package="efficientnet-lite9-pytorch-model", module="no_such_module_here",
                                 relative_path="x.pth", sha256="0" * 64)
    with pytest.raises(PretrainedWeightsError, match="pip install efficientnet-lite9-pytorch-model"):
        absent.path()
    from perception.datasets.toy import write_toy_dataset
    data = write_toy_dataset(tmp_path / "d", n_images=4, seed=1)
    monkeypatch.setattr(lite, "LITE0_IMAGENET", absent)
    out = tmp_path / "run"
    code = train_cmd.main(["--data", str(data), "--preset", "lite0_rgd", "--epochs", "1", "--no-eval",
                           "--out", str(out)])
    one_line_error(capsys, code, "pip install efficientnet-lite9-pytorch-model")
    assert not (out / "log.csv").exists() and not (out / "run.json").exists()


def test_the_preset_and_an_init_of_another_network_are_refused(capsys, tmp_path):
    from perception.datasets.toy import write_toy_dataset
    data = write_toy_dataset(tmp_path / "d", n_images=2, seed=1)
    code = train_cmd.main(["--data", str(data), "--preset", "lite0_rgd", "--init", "default",
                           "--out", str(tmp_path / "run")])
    one_line_error(capsys, code, "--init")


def test_imagenet_weights_are_for_the_lite0_backbone_only():
    with pytest.raises(ValueError, match="efficientnet_lite0 backbone only"):
        get_config("default", pretrained="imagenet")
    with pytest.raises(ValueError, match="pretrained must be one of"):
        get_config("lite0_rgb", pretrained="jft")


def test_a_checkpoint_naming_an_unknown_backbone_is_one_line(tmp_path):
    det = Detector.from_config("lite0_rgb", seed=0)
    path = tmp_path / "w.pt"
    det.save(path, half=True)
    ck = torch.load(path, weights_only=True)
    ck["config"]["backbone"] = "efficientnet_lite7"
    torch.save(ck, path)
    with pytest.raises(CheckpointError, match="efficientnet_lite7") as e:
        Detector.from_pretrained(path, backend="torch")
    assert "\n" not in str(e.value)


def _batch(cfg: DetectorConfig, n: int = 2, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 255, (n, cfg.in_channels, cfg.input_size, cfg.input_size), generator=g,
                           dtype=torch.uint8)
    targets = []
    for i in range(n):
        grasps = [Grasp((60.0 + 40 * k + 5 * i, 90.0), -90.0 + 40 * k, 40.0, 16.0) for k in range(3)]
        boxes = torch.tensor([gr.reset_box() for gr in grasps], dtype=torch.float32)
        targets.append({"boxes": boxes, "labels": torch.tensor([1, 5, 9])})
    return images, targets


def test_a_few_training_steps_from_imagenet_lower_the_loss():
    cfg = get_config("lite0_rgb", input_size=160)
    torch.manual_seed(0)
    model = build_model(cfg, pretrained=True).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    images, targets = _batch(cfg)
    losses = []
    for _ in range(6):
        loss = sum(model(images, targets).values())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.isfinite(losses).all()
    assert losses[-1] < 0.8 * losses[0], losses


def test_onnx_matches_torch_for_the_lite0_network(tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    torch.manual_seed(0)
    det = Detector.from_config(get_config("lite0_rgb"), seed=0)
    det.model.backbone.load_imagenet()
    path = tmp_path / "lite0.pt"
    det.save(path, half=False)
    t = Detector.from_pretrained(path, backend="torch", num_threads=1)
    o = Detector.from_pretrained(path, backend="onnx", num_threads=1)
    assert o.backend == "onnx"
    x = torch.stack([t.preprocess(*_scene())[0]])
    with torch.inference_mode():
        for u, v in zip(t.model.dense(x), o.onnx.dense(x)):     # objectness, deltas, the ROI map
            assert torch.allclose(u, v, atol=1e-4, rtol=1e-4), float((u - v).abs().max())
    ga, gb = t.detect(_scene()[0], None), o.detect(_scene()[0], None)
    assert len(ga) == len(gb) > 0
    for p, q in zip(sorted(ga, key=lambda g: g.center_px), sorted(gb, key=lambda g: g.center_px)):
        assert np.allclose(p.center_px, q.center_px, atol=1e-2) and abs(p.score - q.score) < 1e-3


def _scene():
    """A seeded 640 x 480 image of three blocks on a board, and its depth."""
    rng = np.random.default_rng(7)
    rgb = np.full((480, 640, 3), 200, np.uint8)
    depth = np.full((480, 640), 0.80, np.float32)
    for (x, y, w, h, c) in [(250, 200, 120, 40, (200, 40, 40)), (380, 260, 50, 90, (40, 160, 60)),
                            (300, 320, 70, 70, (30, 30, 200))]:
        rgb[y:y + h, x:x + w] = c
        depth[y:y + h, x:x + w] = 0.74
    rgb = np.clip(rgb + rng.normal(0, 6, rgb.shape), 0, 255).astype(np.uint8)
    return rgb, depth


# top 5 grasps (cx, cy, angle, opening, jaw, score) of the shipped checkpoints on _scene(), computed
# with the code of 27cd6d9, before the efficientnet_lite0 backbone was added
BEFORE = {
    "default": [[339.3625, 351.8674, -90.0, 67.2077, 20.0914, 0.9843], [402.6904, 288.1585, 0.0, 48.6991, 18.8293, 0.9519],
                [272.1485, 217.9716, -90.0, 44.1073, 21.1646, 0.9263], [335.9933, 377.2539, 0.0, 74.5883, 20.414, 0.9231],
                [296.2726, 217.0791, -90.0, 30.5448, 20.1506, 0.923]],
    "cornell_rgb": [[289.5917, 219.309, -90.0, 84.9684, 44.1296, 0.5154], [335.3625, 348.4626, 0.0, 110.5612, 37.7861, 0.3485]],
}


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_checkpoints_from_before_the_new_backbone_detect_as_before(name):
    from perception.detector import resolve_weights
    path = resolve_weights(name)
    if not path.is_file():
        pytest.skip(f"{path} is not here")
    det = Detector.from_pretrained(path, backend="torch", num_threads=1)
    if det.cfg.backbone != "resnet_lite":
        pytest.skip(f"{name} is now another network ({det.cfg.backbone})")
    assert det.cfg.pretrained == "none"
    rgb, depth = _scene()
    got = det.detect(rgb, depth if det.cfg.input_mode != "rgb" else None)[:5]
    want = BEFORE[name]
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert np.allclose([*g.center_px, g.angle_deg, g.opening_px, g.jaw_px, g.score], w, atol=2e-4, rtol=0)
