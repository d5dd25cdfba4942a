"""The shipped weights' table (perception/weights.py): each file has one entry that says what its
card and checkpoint say, and every loader resolves a name through it."""

from __future__ import annotations

from pathlib import Path

import pytest

from perception import MODELS_DIR
from perception.weights import DEFAULT_WEIGHTS, SHIPPED, WEIGHTS_DIR, resolve_weights, shipped_at


def test_the_models_folder_is_defined_once():
    import planning.motion
    import station.sim.builder

    assert WEIGHTS_DIR == MODELS_DIR / "detector" and (MODELS_DIR / "iiwa14.sdf").is_file()
    assert planning.motion.IIWA_SDF.parent == MODELS_DIR and station.sim.builder.MODELS_DIR is MODELS_DIR


def test_every_shipped_file_has_one_entry_and_a_card():
    on_disk = {p.stem for p in WEIGHTS_DIR.glob("*.pt")}
    assert on_disk <= set(SHIPPED), f"weights without an entry in perception/weights.py: {on_disk - set(SHIPPED)}"
    assert {"default", "cornell_rgb", "ggcnn", "grconvnet", "grconvnet_cornell_rgb"} <= set(SHIPPED)
    for name, w in SHIPPED.items():
        assert w.name == name and w.path == WEIGHTS_DIR / f"{name}.pt"
        assert w.card_path.is_file(), w.card_path
        assert f"models/detector/{name}.pt" in w.card_path.read_text().splitlines()[0]  # the card's title
    assert DEFAULT_WEIGHTS == SHIPPED["default"].path


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_an_entry_says_what_its_checkpoint_holds(name):
    from perception.checkpoints import safe_load

    w = SHIPPED[name]
    if not w.path.is_file():
        pytest.skip(f"{w.path} not present")
    ck = safe_load(w.path)
    cfg = ck["config"]
    assert ck["format"] == ("grasp-station-map-detector" if w.is_peer else "grasp-station-detector")
    assert (cfg["input_mode"], cfg["input_size"]) == (w.input_mode, w.input_size)
    if w.is_peer:
        assert cfg["name"] == w.model


def test_names_and_paths_resolve(tmp_path, monkeypatch):
    for name, w in SHIPPED.items():
        assert resolve_weights(name) == w.path and shipped_at(w.path) is w
    assert resolve_weights(None) == DEFAULT_WEIGHTS
    mine = tmp_path / "mine.pt"
    mine.write_bytes(b"")
    assert resolve_weights(mine) == mine and resolve_weights(str(mine)) == mine
    assert resolve_weights("runs/nope/model.pt") == Path("runs/nope/model.pt")   # a path stays one
    assert resolve_weights("nope") == Path("nope")                               # unknown: as spelled
    assert shipped_at(mine) is None
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ggcnn").write_bytes(b"")                 # an existing file wins over a name
    assert resolve_weights("ggcnn") == Path("ggcnn")


def test_the_loaders_resolve_through_the_table(tmp_path, monkeypatch):
    import perception.weights
    from perception.detector import Detector
    from perception.peers import load_map_detector
    from station.loop.sources import peer_weights

    monkeypatch.setattr(perception.weights, "WEIGHTS_DIR", tmp_path)
    assert peer_weights("ggcnn") == tmp_path / "ggcnn.pt"
    assert peer_weights("ggcnn", "grconvnet_cornell_rgb") == tmp_path / "grconvnet_cornell_rgb.pt"
    with pytest.raises(FileNotFoundError, match=f"{tmp_path / 'cornell_rgb.pt'}"):
        Detector.from_pretrained("cornell_rgb")
    with pytest.raises(FileNotFoundError, match="--model grconvnet "):
        load_map_detector("grconvnet_cornell_rgb")
    with pytest.raises(FileNotFoundError, match="weights file not found: nope.pt$"):
        Detector.from_pretrained("nope.pt")
