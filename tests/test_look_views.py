"""Rendered views of the cornell look (``dataset --look cornell``): close-ups of one object, labels
that still lie on their objects, shadows, the card, the same bytes whatever the worker count, and
the command's answers to bad --look / --randomise input."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_errors import one_line_error

from perception.grasp import Grasp
from station.commands import dataset_generate
from station.data import generate, spec
from station.data.generate import SettingsMismatchError
from station.data.look import CORNELL, with_settings

SHORT_SIDE = 480


def _digest(root: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted([*(root / "images").iterdir(), *(root / "splits").iterdir()])}


def _samples(root: Path):
    for p in sorted((root / "images").glob("*.json")):
        iid = p.stem
        yield (json.loads(p.read_text()),
               cv2.imread(str(root / "images" / f"{iid}_rgb.png"), cv2.IMREAD_COLOR),
               cv2.imread(str(root / "images" / f"{iid}_label.png"), cv2.IMREAD_UNCHANGED),
               cv2.imread(str(root / "images" / f"{iid}_depth.png"), cv2.IMREAD_UNCHANGED))


@pytest.fixture(scope="module")
def cornell(tmp_path_factory):
    root = tmp_path_factory.mktemp("cornell")
    cfg = spec.GenConfig(out=str(root), scenes=2, views=3, seed=0, command="test", look=CORNELL)
    generate.generate(cfg, workers=1, progress=False)
    return cfg, root


def test_close_ups_show_one_object_large(cornell):
    _, root = cornell
    for meta, rgb, label, depth in _samples(root):
        sizes = []
        for oid in set(np.unique(label)) - {0}:
            ys, xs = np.nonzero(label == oid)
            sizes.append(max(np.ptp(xs), np.ptp(ys)) + 1)
        # the aimed object's largest extent is 0.2-0.5 of the short side; its image box at least
        # that over sqrt(2) (turned about the optical axis), less a little for the tilt
        assert max(sizes) >= 0.9 * 0.2 * SHORT_SIDE / np.sqrt(2), (meta["id"], sizes)
        fx = meta["intrinsics"]["fx"]
        assert CORNELL.focal_px[0] <= fx <= CORNELL.focal_px[1]
        assert meta["X_WC"][2][3] < CORNELL.distance_m[1] + 0.1          # near the table
        assert meta["positives"], meta["id"]


def _overlaps(root: Path, shift_px: int = 0) -> np.ndarray:
    """Per positive: the share of its rectangle's pixels on its object in the label image
    (the label image rolled by ``shift_px`` for the control)."""
    out = []
    for meta, _, label, _ in _samples(root):
        label = np.roll(label, shift_px, axis=1)
        for d in meta["positives"]:
            g = Grasp.from_dict(d)
            rect = np.zeros(label.shape, np.uint8)
            cv2.fillPoly(rect, [np.round(g.corners()).astype(np.int32)], 1)
            out.append(((label == g.object_id) & (rect > 0)).sum() / max(int(rect.sum()), 1))
    return np.asarray(out)


def test_labels_lie_on_their_objects(cornell):
    _, root = cornell
    share = _overlaps(root)
    assert len(share) > 20 and share.min() > 0.1, np.sort(share)[:5]
    assert (_overlaps(root, 200) > 0.1).mean() < 0.5       # the check sees a misplaced label image


def test_rectangles_take_the_looks_jaw_and_the_finger_width_without_it(cornell, tmp_path):
    _, root = cornell
    rule = CORNELL.jaw_rule(640, SHORT_SIDE)
    drawn = [Grasp.from_dict(d) for meta, *_ in _samples(root) for d in meta["positives"] + meta["negatives"]]
    assert drawn and all(g.jaw_px == pytest.approx(rule(g.opening_px), abs=0.01) for g in drawn)
    plain = with_settings(CORNELL, ["jaw_side_fraction=0", "jaw_per_opening=0"])
    cfg = spec.GenConfig(out=str(tmp_path / "plain"), scenes=1, views=2, seed=0, command="test", look=plain)
    generate.generate(cfg, workers=1, progress=False)
    jaws = [Grasp.from_dict(d).jaw_px for meta, *_ in _samples(tmp_path / "plain") for d in meta["positives"]]
    # the 22 mm finger width seen from 0.25-1.2 m: about 10-50 px, and not the look's rule
    assert jaws and 5 < np.median(jaws) < 60
    again = next(_samples(tmp_path / "plain"))[0]
    first = json.loads((root / "images" / f"{again['id']}.json").read_text())
    assert first["X_WC"] == again["X_WC"] and first["positives"] != again["positives"]   # same view


def test_same_bytes_whatever_the_worker_count(cornell, tmp_path):
    cfg, root = cornell
    again = spec.GenConfig(**{**cfg.to_dict(), "out": str(tmp_path / "two")})
    generate.generate(again, workers=2, progress=False)
    assert _digest(tmp_path / "two") == _digest(root)


def test_card_records_the_look_and_a_resume_must_match(cornell):
    cfg, root = cornell
    card = (root / "CARD.md").read_text()
    assert "Look `cornell`" in card and "shadow_prob 0.5" in card and "fill_fraction [0.2, 0.5]" in card
    assert json.loads((root / "manifest.json").read_text())["generator"]["look"] == CORNELL.to_dict()
    for other in (None, with_settings(CORNELL, ["jpeg_prob=0"])):
        with pytest.raises(SettingsMismatchError, match="look"):
            generate.check_resume(spec.GenConfig(**{**cfg.to_dict(), "look": other}))


def test_shadows_darken_the_table(tmp_path):
    grey = []
    for prob in (0, 1):
        look = with_settings(CORNELL, [f"shadow_prob={prob}", "light_elevation_deg=25,35", "board_prob=0",
                                       "objects_p=0,1"])
        root = tmp_path / f"shadow{prob}"
        generate.generate(spec.GenConfig(out=str(root), scenes=1, views=1, seed=4, look=look),
                          workers=1, progress=False)
        (meta, rgb, label, _), = _samples(root)
        assert meta["appearance"].get("cast_shadows", False) == bool(prob)
        grey.append((cv2.cvtColor(rgb, cv2.COLOR_BGR2GRAY).astype(int), label == 0))
    (flat, table), (shadowed, _) = grey
    darker = (flat - shadowed)[table]
    assert (darker > 15).mean() > 0.01 and (darker < -15).mean() < 0.002


def test_bad_look_options_are_refused(capsys, tmp_path):
    for argv, text in ((["--look", "cornell", "--randomise", "colour=1"], "--randomise 'colour=1': expected NAME=VALUE"),
                       (["--look", "cornell", "--randomise", "blur_prob=3"], "--randomise blur_prob: expected a probability"),
                       (["--randomise", "blur_prob=0"], "expected --look cornell")):
        rc = dataset_generate.main(["--out", str(tmp_path / "o"), "--scenes", "1", "--no-progress", *argv])
        one_line_error(capsys, rc, "grasp-station dataset:", text)
    assert not any(tmp_path.iterdir())
    with pytest.raises(SystemExit) as e:
        dataset_generate.main(["--out", str(tmp_path / "o"), "--look", "kitchen"])
    assert e.value.code == 2 and "argument --look" in capsys.readouterr().err


def test_bench_times_the_look_against_the_station_views(tmp_path, capsys, monkeypatch):
    from station.commands import bench_dataset

    monkeypatch.chdir(tmp_path)
    rc = bench_dataset.main(["--look", "cornell", "--randomise", "jpeg_prob=1", "--scenes", "1", "--views", "2",
                             "--workers", "1", "--json", "b.json"])
    assert rc == 0, capsys.readouterr().err
    b = json.loads((tmp_path / "b.json").read_text())
    base, new = b["runs"]["baseline"], b["runs"]["new"]
    assert base["engine"]["name"] == "v2" and "look" not in base and base["images"] == 2
    assert new["look"]["name"] == "cornell" and new["look"]["jpeg_prob"] == 1 and new["images"] == 2
    assert b["ratio_vs_baseline"] > 0 and "today's station views" in capsys.readouterr().out
