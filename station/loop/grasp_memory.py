"""Failed-grasp memory of one table: grasps that missed or dropped go last when the next capture's
candidates are ordered, as bin-picking cells do, so the loop tries a different grasp, object or
approach instead of repeating the one that just failed.

"The same grasp" is judged in the image (the camera is fixed): centres closer than a fraction of
the failed grasp's opening (at least ``min_distance_px``) and closing axes within ``angle_deg``. A
fixed radius alone did not do: on a 20 cm box the detector's grasps of one spot spread over 35 px
with openings near 100 px, and a 12 px radius let the same miss repeat until the pick budget ran
out.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import math

from perception.grasp import Grasp, angle_difference_deg


class Failure(StrEnum):
    MISSED = "missed"        # nothing held after the lift
    DROPPED = "dropped"      # held after the lift, gone from the fingers over the bin


@dataclass(frozen=True)
class FailedGrasp:
    grasp: Grasp
    failure: Failure


@dataclass(frozen=True)
class RetryRule:
    min_distance_px: float = 12.0
    opening_fraction: float = 0.5       # of the failed grasp's opening
    angle_deg: float = 30.0

    def same_spot(self, g: Grasp, failed: Grasp) -> bool:
        radius = max(self.min_distance_px, self.opening_fraction * failed.opening_px)
        d = math.hypot(g.center_px[0] - failed.center_px[0], g.center_px[1] - failed.center_px[1])
        return d < radius and angle_difference_deg(g.angle_deg, failed.angle_deg) < self.angle_deg


def order_after_failures(ordered, failed: tuple[FailedGrasp, ...], rule: RetryRule) -> list[Grasp]:
    """``ordered`` with the grasps that repeat a failure moved back, fewest repeats first; the
    order is kept otherwise (the policy's choice stays first among equals)."""
    if not failed:
        return list(ordered)
    repeats = [sum(rule.same_spot(g, f.grasp) for f in failed) for g in ordered]
    return [g for _, _, g in sorted(zip(repeats, range(len(repeats)), ordered), key=lambda t: t[:2])]
