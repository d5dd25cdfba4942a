"""Labels judged at the planner's pose (station/labels/execution.py) and ``dataset relabel``."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from cli_errors import one_line_error

from perception.grasp import Grasp
from planning.backprojection import BackprojectionParams, backproject_grasp
from planning.gripper import WSG50
from station.commands import dataset_relabel
from station.data import card, generate, relabel, spec
from station.labels.antipodal import AntipodalScene
from station.labels.execution import ExecutionCheck, TopDownView
from station.labels.label_types import LabellerParams, LabelReason
from station.labels.labelling import label_objects_3d


def _at(mesh: trimesh.Trimesh, oid: int, xy=(0.0, 0.0)):
    spec_ = SimpleNamespace(name=f"obj{oid}", object_id=oid, visual_mesh=mesh, mass_kg=0.2)
    X = np.eye(4)
    X[:3, 3] = [xy[0], xy[1], -mesh.bounds[0][2]]
    return spec_, X


def _bottle():
    """A standing bottle: a 66 mm body 120 mm tall under a 26 mm neck up to 170 mm."""
    body = trimesh.creation.cylinder(radius=0.033, height=0.12, sections=48)
    body.apply_translation([0, 0, 0.06])
    neck = trimesh.creation.cylinder(radius=0.013, height=0.05, sections=32)
    neck.apply_translation([0, 0, 0.145])
    return trimesh.util.concatenate([body, neck])


def test_top_down_view_sees_the_box_top_and_the_table():
    box = trimesh.creation.box((0.10, 0.06, 0.04))
    _, X = _at(box, 1, (0.05, -0.02))
    m = box.copy()
    m.apply_transform(X)
    v = TopDownView([m], table_z=0.0)
    h = v.X_WC[2, 3] - v.depth_m                 # height above the table of every pixel
    u, w = v.intrinsics.project((np.array([[0.05, -0.02, 0.04]]) - v.X_WC[:3, 3]) @ v.X_WC[:3, :3])[0]
    assert h[int(round(w)), int(round(u))] == pytest.approx(0.04, abs=1e-6)     # the box top
    assert h[2, 2] == pytest.approx(0.0, abs=1e-9)                             # the table
    area_px = np.count_nonzero(h > 0.02) * (0.00125 * (v.X_WC[2, 3] - 0.04) / v.X_WC[2, 3]) ** 2
    assert area_px == pytest.approx(0.10 * 0.06, rel=0.05)                     # no cracks, no bleed


def test_the_check_judges_the_pose_the_planner_makes_of_the_rectangle():
    spec_, X = _at(_bottle(), 1)
    params = LabellerParams()
    scene = AntipodalScene([(spec_, X)], WSG50, 0.0, params, np.random.default_rng(0))
    check = ExecutionCheck(scene, WSG50, params)
    # a grasp low across the body, a palm-width from the neck: the labeller's own pose collides
    # (the fingers sweep down the body's side), the planner grasps the same rectangle near the top
    X_low = np.eye(4)
    X_low[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X_low[:3, 3] = [0.0, 0.0, 0.03]
    own, _ = scene.evaluate(0, X_low, 0.066 + 2 * params.approach_margin_m - 0.004)
    assert own == LabelReason.COLLISION
    v = check.view
    g = Grasp(tuple(v.intrinsics.project(((X_low[:3, 3] - v.X_WC[:3, 3]) @ v.X_WC[:3, :3])[None])[0]),
              0.0, 0.076 / 0.00125, 0.022 / 0.00125)
    pose = backproject_grasp(g, v.depth_m, v.intrinsics, v.X_WC, 0.0, WSG50, BackprojectionParams())
    assert pose.X_WG[2, 3] == pytest.approx(0.17 - 0.025, abs=0.003)   # 25 mm under the neck's top
    assert check.reason(0, X_low, 0.076) == scene.evaluate(0, pose.X_WG, pose.opening_m)[0]


def test_negatives_fail_at_the_planner_pose_and_positives_are_kept():
    objs = [_at(_bottle(), 1, (0.0, 0.0)), _at(trimesh.creation.box((0.12, 0.05, 0.04)), 2, (0.16, 0.0))]
    params = LabellerParams()
    judged = label_objects_3d(objs, WSG50, np.random.default_rng(0), 0.0, params)
    raw = label_objects_3d(objs, WSG50, np.random.default_rng(0), 0.0,
                           LabellerParams(judge_at_planner_pose=False))
    scene = AntipodalScene(objs, WSG50, 0.0, params, np.random.default_rng(0))
    check = ExecutionCheck(scene, WSG50, params)
    d = 2 * params.draw_margin_m
    passing = 0
    for k, (ol, ol_raw) in enumerate(zip(judged.objects, raw.objects)):
        assert ol.grasps, ol.name
        assert [g.X_WG.tolist() for g in ol.grasps] == [g.X_WG.tolist() for g in ol_raw.grasps]
        for g3 in ol.negative_grasps:
            assert check.reason(k, g3.X_WG, max(g3.opening_m, params.min_width_m) + d) != LabelReason.OK
        passing += sum(check.reason(k, g3.X_WG, max(g3.opening_m, params.min_width_m) + d)
                       == LabelReason.OK for g3 in ol_raw.negative_grasps)
    assert passing > 0        # without the check some "negatives" are grasps the arm would make


def test_a_finger_that_only_grazes_the_object_does_not_make_a_negative():
    box = trimesh.creation.box((0.03, 0.05, 0.04))
    params = LabellerParams()
    scene = AntipodalScene([_at(box, 1)], WSG50, 0.0, params, np.random.default_rng(0))
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = [0.0, 0.0, 0.03]
    # the fingers' inner faces 1 mm inside the box's 30 mm: a collision, by a graze
    assert scene.evaluate(0, X, 0.028)[0] == LabelReason.COLLISION
    assert scene.evaluate(0, X, 0.028, graze_m=0.003)[0] != LabelReason.COLLISION
    assert scene.evaluate(0, X, 0.020, graze_m=0.003)[0] == LabelReason.COLLISION   # 5 mm: not a graze
    # a generated glasses instance: most collision negatives that only graze also pass opened to
    # the full extent (the banana's did; that rule now drops them); here the graze rule drops one more
    glasses = spec.object_spec(41001, 0)
    objs = [(glasses, _at(glasses.visual_mesh, 1)[1])]
    own_pose = LabellerParams(judge_at_planner_pose=False)       # the graze rule alone
    strict = label_objects_3d(objs, WSG50, np.random.default_rng(0), 0.0, own_pose)
    lax = label_objects_3d(objs, WSG50, np.random.default_rng(0), 0.0,
                           LabellerParams(judge_at_planner_pose=False, negative_graze_m=0.0))
    scene = AntipodalScene(objs, WSG50, 0.0, params, np.random.default_rng(0))
    dropped = 0
    for k, (a, b) in enumerate(zip(strict.objects, lax.objects)):
        assert [g.X_WG.tolist() for g in a.grasps] == [g.X_WG.tolist() for g in b.grasps]
        kept = {json.dumps(g.to_dict()) for g in a.negative_grasps}
        assert kept <= {json.dumps(g.to_dict()) for g in b.negative_grasps}
        dropped += len(b.negative_grasps) - len(a.negative_grasps)
        for g3 in a.negative_grasps:
            if g3.reason != LabelReason.TOO_WIDE:
                assert scene.evaluate(k, g3.X_WG, g3.pregrasp_opening_m, 0.003)[0] != LabelReason.OK
    assert dropped > 0


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    root = tmp_path_factory.mktemp("relabel") / "ds"
    cfg = spec.GenConfig(out=str(root), scenes=2, views=2, seed=0, command="test")
    generate.generate(cfg, workers=1, progress=False)
    return root


def _digest(root: Path) -> dict[str, str]:
    files_ = sorted((root / "images").glob("*.json")) + sorted((root / "splits").iterdir())
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files_}


def _spoil_labels(root: Path) -> None:
    for p in (root / "images").glob("*.json"):
        d = json.loads(p.read_text())
        d.update(positives=d["positives"][:1], negatives=[], grasps_3d=[], negatives_3d=[])
        p.write_text(json.dumps(d))


def test_relabel_writes_what_the_generator_writes(made, tmp_path, capsys):
    root = tmp_path / "copy"
    shutil.copytree(made, root)
    _spoil_labels(root)
    assert dataset_relabel.main([str(root), "--workers", "1"]) == 0
    assert "2 scenes relabelled" in capsys.readouterr().out
    assert _digest(root) == _digest(made)
    m, m0 = (json.loads((r / "manifest.json").read_text()) for r in (root, made))
    assert m["counts"] == m0["counts"]
    runs = json.loads((root / card.RUNS).read_text())
    assert runs[-1]["kind"] == "relabel" and "Relabelled" in (root / card.CARD).read_text()
    assert not (root / relabel.PROGRESS).exists()


def test_an_interrupted_relabel_resumes_where_it_stopped(made, tmp_path, monkeypatch):
    root = tmp_path / "copy"
    shutil.copytree(made, root)
    _spoil_labels(root)
    calls = []
    real = relabel.relabel_scene

    def stop_after_first(cfg, s):
        if calls:
            raise KeyboardInterrupt
        calls.append(s)
        return real(cfg, s)

    monkeypatch.setattr(relabel, "relabel_scene", stop_after_first)
    with pytest.raises(KeyboardInterrupt):
        relabel.relabel(root, workers=1, progress=False)
    assert not (root / "manifest.json").exists()          # half relabelled: not a dataset
    assert json.loads((root / relabel.PROGRESS).read_text())["done"] == calls
    seen = []
    monkeypatch.setattr(relabel, "relabel_scene", lambda cfg, s: seen.append(s) or real(cfg, s))
    relabel.relabel(root, workers=1, progress=False)
    assert seen == [s for s in range(2) if s not in calls]  # only the scene not done
    assert _digest(root) == _digest(made)


def test_relabel_of_a_folder_without_a_manifest_is_refused(capsys, tmp_path):
    (tmp_path / "half").mkdir()
    one_line_error(capsys, dataset_relabel.main([str(tmp_path / "half")]), "manifest.json", "not found")
    one_line_error(capsys, dataset_relabel.main([str(tmp_path / "none")]), "dataset folder not found")
