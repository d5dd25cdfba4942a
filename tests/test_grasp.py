import math

import numpy as np
import pytest

from perception.grasp import (
    Grasp,
    angle_difference_deg,
    angle_differences_deg,
    angle_to_class,
    class_to_angle,
    is_correct,
    jaccard,
)


def test_corners_round_trip_and_edge_convention():
    g = Grasp((100.0, 50.0), 30.0, 40.0, 10.0)
    p = g.corners()
    assert np.hypot(*(p[1] - p[0])) == pytest.approx(40.0)  # p1->p2 = opening
    assert np.hypot(*(p[2] - p[1])) == pytest.approx(10.0)  # p2->p3 = jaw
    back = Grasp.from_corners(p)
    assert back.center_px == pytest.approx(g.center_px)
    assert back.angle_deg == pytest.approx(30.0)
    assert (back.opening_px, back.jaw_px) == pytest.approx((40.0, 10.0))


def test_angle_wraps_modulo_180():
    assert Grasp((0, 0), 100.0, 10, 5).angle_deg == pytest.approx(-80.0)
    assert Grasp((0, 0), 90.0, 10, 5).angle_deg == pytest.approx(-90.0)
    assert angle_difference_deg(89.0, -89.0) == pytest.approx(2.0)
    assert angle_difference_deg(10.0, 190.0) == pytest.approx(0.0)


def test_angle_differences_are_the_scalar_difference_element_wise():
    a = np.array([89.0, 10.0, -90.0, 45.0, 0.0])
    b = np.array([-89.0, 190.0, 90.0, -45.0, 120.0])
    got = angle_differences_deg(a, b)
    assert got.shape == (5,)
    assert got.tolist() == [angle_difference_deg(x, y) for x, y in zip(a, b)]
    assert angle_differences_deg(a, 0.0).tolist() == pytest.approx([89.0, 10.0, 90.0, 45.0, 0.0])


def test_angle_classes_paper_convention():
    assert angle_to_class(-90.0) == 1
    assert angle_to_class(0.0) == 10
    assert class_to_angle(1) == -90.0 and class_to_angle(19) == 90.0
    assert class_to_angle(10) == 0.0
    # classes 1 and 19 are the same physical orientation
    assert angle_difference_deg(class_to_angle(1), class_to_angle(19)) == 0.0
    assert angle_to_class(89.9) == 19 and angle_to_class(-89.9) == 1  # same orientation
    assert angle_to_class(86.0) == 19 and angle_to_class(84.0) == 18
    for k in range(1, 20):
        assert angle_to_class(class_to_angle(k)) in ((1, 19) if k in (1, 19) else (k,))
    assert angle_to_class(0.0, num_classes=7) == 4
    with pytest.raises(ValueError):
        class_to_angle(0)


def test_jaccard_known_answers():
    a = Grasp((0, 0), 0.0, 20, 10)
    assert jaccard(a, a) == pytest.approx(1.0)
    b = Grasp((10, 0), 0.0, 20, 10)  # half overlap: inter 100, union 300
    assert jaccard(a, b) == pytest.approx(1 / 3)
    c = Grasp((0, 0), 90.0, 20, 10)  # cross: inter 100, union 300
    assert jaccard(a, c) == pytest.approx(1 / 3, rel=1e-5)
    assert jaccard(a, Grasp((100, 100), 0.0, 20, 10)) == 0.0


def test_paper_correctness_rule():
    truth = Grasp((0, 0), 0.0, 20, 10)
    assert is_correct(Grasp((2, 0), 20.0, 20, 10), truth)
    assert not is_correct(Grasp((0, 0), 31.0, 20, 10), truth)   # angle too far
    assert not is_correct(Grasp((15, 0), 0.0, 20, 10), truth)   # IoU 5/35 < 0.25
    assert is_correct(Grasp((0, 0), 175.0, 20, 10), truth)      # wrap-around: 5 degrees


def test_ivalab_and_jacquard_forms():
    g = Grasp((50, 60), class_to_angle(7), 30, 12)
    cls_, x1, y1, x2, y2 = g.to_ivalab()
    assert cls_ == 7 and (x1, y1, x2, y2) == pytest.approx((35, 54, 65, 66))
    back = Grasp.from_ivalab(*g.to_ivalab())
    assert back.angle_deg == pytest.approx(g.angle_deg) and back.center_px == pytest.approx((50, 60))
    j = Grasp.from_jacquard(*Grasp((5, 6), 25.0, 8, 3).to_jacquard())
    assert j.angle_deg == pytest.approx(25.0)
    assert Grasp((5, 6), 25.0, 8, 3).to_jacquard()[2] == -25.0


def test_bad_values_are_rejected():
    with pytest.raises(ValueError, match="NaN"):
        Grasp.from_corners([[0, 0], [1, 0], [float("nan"), 1], [0, 1]])
    with pytest.raises(ValueError, match="non-finite"):
        Grasp((0, math.inf), 0, 1, 1)
    with pytest.raises(ValueError, match="> 0"):
        Grasp((0, 0), 0, 0, 1)
