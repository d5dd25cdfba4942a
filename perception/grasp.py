"""The one image-grasp type of the project, its conversions, and the paper's correctness test.

Conventions (docs/conventions.md, 'Image grasp rectangles'; angle classes: docs/method.md,
'Angle classes'):

* Image coordinates: x to the right, y down, in pixels.
* ``angle_deg`` is the direction of the gripper's *closing axis* in the image, measured from +x
  towards +y (so with y down a positive angle turns clockwise on screen), wrapped to [-90, 90).
  A parallel gripper is symmetric, so angles are equivalent modulo 180 degrees.
* ``opening_px`` is the rectangle's extent along the closing axis (the Cornell edge p1->p2),
  ``jaw_px`` its extent across it (the finger width, the Cornell edge p2->p3).
* Angle classes: ``R`` bins over 180 degrees (default 19, as in the paper), class ``k`` in 1..R has
  angle ``-90 + (k - 1) * 180 / (R - 1)``; classes 1 and R are the same physical orientation.
  Class 0 is the null hypothesis "no grasp".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Sequence

import cv2
import numpy as np

DEFAULT_NUM_ANGLE_CLASSES = 19
NO_GRASP_CLASS = 0
ANGLE_TOLERANCE_DEG = 30.0
JACCARD_THRESHOLD = 0.25


def wrap_angle_deg(angle_deg: float) -> float:
    """Wrap an angle to [-90, 90): the closing axis is symmetric under 180-degree turns."""
    return float((angle_deg + 90.0) % 180.0 - 90.0)


def angle_difference_deg(a_deg: float, b_deg: float) -> float:
    """Smallest difference between two closing-axis angles, modulo 180 degrees, in [0, 90].
    Plain floats: it runs per grasp pair in the metric and the labeller (numpy here is 8x slower)."""
    d = abs(wrap_angle_deg(a_deg - b_deg))
    return float(min(d, 180.0 - d))


def angle_differences_deg(a_deg: np.ndarray | float, b_deg: np.ndarray | float) -> np.ndarray:
    """``angle_difference_deg`` element-wise (numpy broadcasting), for many grasps at once."""
    d = np.abs((np.asarray(a_deg, dtype=float) - np.asarray(b_deg, dtype=float) + 90.0) % 180.0 - 90.0)
    return np.minimum(d, 180.0 - d)


def angle_step_deg(num_classes: int = DEFAULT_NUM_ANGLE_CLASSES) -> float:
    if num_classes < 2:
        raise ValueError(f"num_classes must be >= 2, got {num_classes}")
    return 180.0 / (num_classes - 1)


def angle_to_class(angle_deg: float, num_classes: int = DEFAULT_NUM_ANGLE_CLASSES) -> int:
    """Angle class 1..R of a closing-axis angle (the nearest bin centre; -90 maps to 1)."""
    step = angle_step_deg(num_classes)
    return int(round((wrap_angle_deg(angle_deg) + 90.0) / step)) + 1


def class_to_angle(angle_class: int, num_classes: int = DEFAULT_NUM_ANGLE_CLASSES) -> float:
    """Centre angle of class 1..R, in [-90, 90]. Class 0 (no grasp) has no angle."""
    if not 1 <= angle_class <= num_classes:
        raise ValueError(f"angle class must be in 1..{num_classes}, got {angle_class}")
    return -90.0 + (angle_class - 1) * angle_step_deg(num_classes)


@dataclass(frozen=True)
class Grasp:
    """An oriented grasp rectangle in an image, optionally scored by a detector."""

    center_px: tuple[float, float]
    angle_deg: float
    opening_px: float
    jaw_px: float
    score: float = 1.0
    object_id: int | None = None

    def __post_init__(self) -> None:
        values = (*self.center_px, self.angle_deg, self.opening_px, self.jaw_px, self.score)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"Grasp has a non-finite field: {self}")
        if self.opening_px <= 0 or self.jaw_px <= 0:
            raise ValueError(f"Grasp opening_px and jaw_px must be > 0: {self}")
        object.__setattr__(self, "center_px", (float(self.center_px[0]), float(self.center_px[1])))
        object.__setattr__(self, "angle_deg", wrap_angle_deg(self.angle_deg))

    # ---- derived quantities -------------------------------------------------------------------
    def angle_class(self, num_classes: int = DEFAULT_NUM_ANGLE_CLASSES) -> int:
        return angle_to_class(self.angle_deg, num_classes)

    @property
    def closing_axis(self) -> np.ndarray:
        """Unit vector of the closing axis in image coordinates."""
        a = math.radians(self.angle_deg)
        return np.array([math.cos(a), math.sin(a)])

    def corners(self) -> np.ndarray:
        """4x2 corners p1..p4 in Cornell order: p1->p2 along the closing axis (the opening).

        In Python floats (the same operations as on arrays, so the same values): 4x faster for
        one rectangle, and the labeller draws hundreds per view."""
        a = math.radians(self.angle_deg)
        ux, uy = math.cos(a), math.sin(a)
        cx, cy = (float(t) for t in self.center_px)
        ho, hj = 0.5 * self.opening_px, 0.5 * self.jaw_px
        hux, huy, hvx, hvy = ho * ux, ho * uy, hj * -uy, hj * ux
        return np.array([[cx - hux - hvx, cy - huy - hvy], [cx + hux - hvx, cy + huy - hvy],
                         [cx + hux + hvx, cy + huy + hvy], [cx - hux + hvx, cy - huy + hvy]])

    def with_score(self, score: float) -> "Grasp":
        return replace(self, score=float(score))

    # ---- Cornell: 4 corner points ----------------------------------------------------------------
    @classmethod
    def from_corners(cls, corners: Sequence[Sequence[float]], **kwargs) -> "Grasp":
        """From 4 corners in Cornell order (p1->p2 = closing axis). Rejects non-finite rows."""
        p = np.asarray(corners, dtype=float)
        if p.shape != (4, 2):
            raise ValueError(f"expected 4x2 corners, got shape {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"rectangle has NaN/inf corners: {p.tolist()}")
        edge = p[1] - p[0]
        opening = float(np.hypot(*edge))
        jaw = float(np.hypot(*(p[2] - p[1])))
        angle = math.degrees(math.atan2(edge[1], edge[0]))
        return cls(tuple(p.mean(axis=0)), angle, opening, jaw, **kwargs)

    # ---- ivalab / Faster R-CNN: class + axis-aligned "reset" box -------------------------------
    def reset_box(self) -> tuple[float, float, float, float]:
        """Axis-aligned box x1, y1, x2, y2 of the rectangle turned to angle 0 (opening along x)."""
        cx, cy = self.center_px
        return (cx - self.opening_px / 2, cy - self.jaw_px / 2,
                cx + self.opening_px / 2, cy + self.jaw_px / 2)

    def to_ivalab(self, num_classes: int = DEFAULT_NUM_ANGLE_CLASSES) -> tuple[int, float, float, float, float]:
        return (self.angle_class(num_classes), *self.reset_box())

    @classmethod
    def from_ivalab(cls, angle_class: int, x1: float, y1: float, x2: float, y2: float,
                    num_classes: int = DEFAULT_NUM_ANGLE_CLASSES, **kwargs) -> "Grasp":
        return cls(((x1 + x2) / 2, (y1 + y2) / 2), class_to_angle(int(angle_class), num_classes),
                   x2 - x1, y2 - y1, **kwargs)

    # ---- Jacquard: x;y;theta;w;h with theta of the opposite sign -------------------------------
    def to_jacquard(self) -> tuple[float, float, float, float, float]:
        return (*self.center_px, -self.angle_deg, self.opening_px, self.jaw_px)

    @classmethod
    def from_jacquard(cls, x: float, y: float, theta_deg: float, opening: float, jaw: float,
                      **kwargs) -> "Grasp":
        return cls((x, y), -theta_deg, opening, jaw, **kwargs)

    # ---- serialisation --------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = {"center_px": list(self.center_px), "angle_deg": self.angle_deg,
             "opening_px": self.opening_px, "jaw_px": self.jaw_px, "score": self.score}
        if self.object_id is not None:
            d["object_id"] = self.object_id
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Grasp":
        try:
            return cls(tuple(d["center_px"]), d["angle_deg"], d["opening_px"], d["jaw_px"],
                       d.get("score", 1.0), d.get("object_id"))
        except KeyError as e:
            raise ValueError(f"grasp record is missing field {e.args[0]!r}: {d}") from None


def jaccard(a: Grasp, b: Grasp) -> float:
    """Exact intersection over union of two rotated rectangles (polygon clipping)."""
    pa = a.corners().astype(np.float32)
    pb = b.corners().astype(np.float32)
    inter, _ = cv2.intersectConvexConvex(pa, pb)
    inter = max(float(inter), 0.0)
    union = a.opening_px * a.jaw_px + b.opening_px * b.jaw_px - inter
    return inter / union if union > 0 else 0.0


def is_correct(pred: Grasp, truth: Grasp, jaccard_threshold: float = JACCARD_THRESHOLD,
               angle_tolerance_deg: float = ANGLE_TOLERANCE_DEG) -> bool:
    """The paper's rectangle metric: angle difference < 30 deg and Jaccard > threshold."""
    return (angle_difference_deg(pred.angle_deg, truth.angle_deg) < angle_tolerance_deg
            and jaccard(pred, truth) > jaccard_threshold)


def matches_any(pred: Grasp, truths: Iterable[Grasp], jaccard_threshold: float = JACCARD_THRESHOLD,
                angle_tolerance_deg: float = ANGLE_TOLERANCE_DEG) -> bool:
    return any(is_correct(pred, t, jaccard_threshold, angle_tolerance_deg) for t in truths)


def rank(grasps: Iterable[Grasp]) -> list[Grasp]:
    """Grasps sorted by descending score (the detector's output order)."""
    return sorted(grasps, key=lambda g: -g.score)
