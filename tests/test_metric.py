"""The paper's metric on hand-computed cases (perception/evaluate.py)."""

import numpy as np
import pytest

from perception.evaluate import Evaluation, match_matrix
from perception.grasp import Grasp


def G(x, y, a=0.0, o=20.0, j=10.0, s=1.0, oid=None):
    return Grasp((x, y), a, o, j, score=s, object_id=oid)


def test_match_matrix_angle_gate_and_jaccard():
    t = [G(0, 0)]
    J = match_matrix([G(10, 0), G(0, 0, a=29.0), G(0, 0, a=31.0), G(500, 500)], t)
    assert J[0, 0] == pytest.approx(1 / 3)          # half overlap: 100 / 300
    assert J[1, 0] > 0.25                           # 29 deg: angle ok
    assert J[2, 0] == 0.0                           # 31 deg: rejected whatever the overlap
    assert J[3, 0] == 0.0                           # far away


def test_top1_uses_highest_score_only_and_jaccard_sweep():
    ev = Evaluation()
    # image 1: best-scored prediction is exact -> correct at every J
    ev.add([G(0, 0, s=0.9), G(100, 100, s=0.5)], [G(0, 0)])
    # image 2: best-scored prediction is shifted by 10 px along the opening: J = 1/3
    ev.add([G(10, 0, s=0.8), G(0, 0, s=0.7)], [G(0, 0)])
    # image 3: no prediction at all -> wrong
    ev.add([], [G(0, 0)])
    r = ev.summary()
    assert r["top1_j0.25"] == pytest.approx(2 / 3)
    assert r["top1_j0.30"] == pytest.approx(2 / 3)
    assert r["top1_j0.35"] == pytest.approx(1 / 3)   # 1/3 < 0.35
    assert r["top1_j0.40"] == pytest.approx(1 / 3)


def test_top1_angle_modulo_180():
    ev = Evaluation()
    ev.add([G(0, 0, a=-89.0)], [G(0, 0, a=89.0)])      # 2 degrees apart modulo 180
    assert ev.summary()["top1_j0.40"] == 1.0


def test_box_fit_compares_the_top1_with_the_nearest_angle_compatible_truth():
    ev = Evaluation()
    # the top-1 is half as wide across the jaw as the truth beside it; the nearer truth at 90 deg
    # and the lower-scored prediction do not count
    ev.add([G(0, 0, o=20, j=5, s=0.9), G(0, 0, o=80, j=40, s=0.1)], [G(1, 0, a=90.0, o=10, j=10), G(6, 0, o=20, j=10)])
    ev.add([G(0, 0, o=30, j=10)], [G(0, 0, o=20, j=10)])
    ev.add([G(0, 0, a=60.0)], [G(0, 0)])             # no truth within 30 deg: not counted
    fit = ev.summary()["box_fit"]
    assert fit["images"] == 2
    assert fit["opening_ratio_median"] == pytest.approx(1.25)
    assert fit["jaw_ratio_median"] == pytest.approx(0.75)
    assert Evaluation().summary()["box_fit"] == {"images": 0, "opening_ratio_median": None, "jaw_ratio_median": None}


def test_miss_rate_vs_fppi_hand_computed():
    ev = Evaluation()
    # image A: 2 GT; a TP at 0.9, an FP at 0.8, a TP for the 2nd GT at 0.3
    ev.add([G(0, 0, s=0.9), G(300, 300, s=0.8), G(100, 0, s=0.3)], [G(0, 0), G(100, 0)])
    # image B: 1 GT never found; an FP at 0.6; image C: empty scene with an FP at 0.2
    ev.add([G(400, 400, s=0.6)], [G(0, 0)])
    ev.add([G(50, 50, s=0.2)], [])
    c = {round(p["threshold"], 2): p for p in ev.curve([0.95, 0.85, 0.7, 0.5, 0.25, 0.1])}
    assert c[0.95]["miss_rate"] == 1.0 and c[0.95]["fppi"] == 0.0
    assert c[0.85]["miss_rate"] == pytest.approx(2 / 3) and c[0.85]["fppi"] == 0.0
    assert c[0.7]["fppi"] == pytest.approx(1 / 3)
    assert c[0.5]["fppi"] == pytest.approx(2 / 3)
    assert c[0.5]["miss_rate"] == pytest.approx(2 / 3)
    assert c[0.25]["miss_rate"] == pytest.approx(1 / 3) and c[0.25]["fppi"] == pytest.approx(2 / 3)
    assert c[0.1]["miss_rate"] == pytest.approx(1 / 3) and c[0.1]["fppi"] == pytest.approx(1.0)
    r = ev.summary()
    assert r["miss_rate_at_1fppi"] == pytest.approx(1 / 3)
    assert r["images"] == 3 and r["images_with_grasps"] == 2 and r["ground_truths"] == 3


def test_per_object_breakdown_uses_label_image():
    label = np.zeros((200, 200), np.uint16)
    label[:, :100] = 7
    label[:, 100:] = 9
    ev = Evaluation()
    truths = [G(50, 50, oid=7), G(150, 50, oid=9)]
    # the top-scoring detection is on object 9 (correct there); object 7 gets a wrong one
    ev.add([G(150, 50, s=0.9), G(50, 60, a=60.0, s=0.5)], truths, label, (7, 9))
    per = {r["object_id"]: r for r in ev.summary()["per_object"]}
    assert per[9]["top1_j0.25"] == 1.0
    assert per[7]["top1_j0.25"] == 0.0


def test_per_class_pools_objects_by_name():
    from perception.evaluate import object_class, per_class

    assert object_class("category/mug/0140") == "category/mug"
    assert object_class("random/000139") == "random" and object_class("household/spoon") == "household/spoon"
    rows = [{"name": "category/mug/0001", "images": 2, "ground_truths": 4, "top1_images": 2,
             "top1_j0.25": 1.0, "miss_rate_at_1fppi_thr": 0.25},
            {"name": "category/mug/0002", "images": 1, "ground_truths": 6, "top1_images": 2,
             "top1_j0.25": 0.5, "miss_rate_at_1fppi_thr": 0.5},
            {"name": "random/000003", "images": 1, "ground_truths": 0, "top1_images": 0,
             "top1_j0.25": None, "miss_rate_at_1fppi_thr": None}]
    mug, rnd = per_class(rows)
    assert mug["class"] == "category/mug" and mug["objects"] == 2 and mug["images"] == 3
    assert mug["top1_j0.25"] == pytest.approx(0.75)                  # (2 x 1.0 + 2 x 0.5) / 4
    assert mug["miss_rate_at_1fppi_thr"] == pytest.approx(0.4)       # (4 x 0.25 + 6 x 0.5) / 10
    assert rnd["top1_j0.25"] is None and rnd["miss_rate_at_1fppi_thr"] is None
