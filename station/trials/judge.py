"""Judging a pick from ground truth: the outcome, the "detected" rule, the result record.

* success: after the hold, the object's lowest point is >= 10 cm above the table and the object
  overlaps the gap between the finger pads (with the fingers not fully closed);
* ``collision``: the object was pushed (> 2 cm or > 20 deg) before the fingers closed;
* ``missed``: the object never left the table (below 2 cm at the end of the lift);
* ``slipped``: it was lifted but is not held / high enough after the hold;
* ``no_grasp``: the source returned nothing; ``unreachable``: no candidate could be planned;
* ``timeout``: the trial ran past its wall-clock limit; ``error``: an exception (its text is kept).

"Detected" (the paper's vision column): the executed image grasp matches a ground-truth rectangle
of the object under its centre (perception.grasp.is_correct: Jaccard > 0.25, angle < 30 deg):
one of the trial's labels, else a positive of the labeller at full resolution
(station/labels/matching.py says why the second look; ``detected_by`` says which one matched).
"""

from __future__ import annotations

import math
import traceback
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Callable

import numpy as np

from perception.camera import pixel_at
from perception.grasp import Grasp, matches_any
from planning.gripper import WSG50, GripperGeometry
from planning.motion import PickPlan
from station.sim.builder import Station, StationObject
from station.sim.config import TABLE_Z
from station.sim.ground_truth import finger_opening, object_state

LIFT_TARGET_M = 0.10


class DetectedBy(StrEnum):
    """Which ground truth a detected grasp matched."""

    LABELS = "labels"                    # one of the trial's labels
    FULL_RESOLUTION = "full_resolution"  # only a positive of the labeller at full resolution


class PickOutcome(StrEnum):
    SUCCESS = "success"
    NO_GRASP = "no_grasp"
    UNREACHABLE = "unreachable"
    MISSED = "missed"
    SLIPPED = "slipped"
    COLLISION = "collision"
    TIMEOUT = "timeout"
    ERROR = "error"


def trial_seed(seed: int, object_id: int, trial: int) -> int:
    """The placement seed of trial ``trial`` of an object: independent of order and process."""
    return int(np.random.SeedSequence([int(seed), int(object_id), int(trial)]).generate_state(1)[0])


@dataclass
class PickTrialResult:
    object_name: str
    object_id: int
    trial: int
    seed: int
    policy: str
    source: str
    success: bool = False
    reason: PickOutcome = PickOutcome.ERROR
    detected: bool | None = None
    detected_by: DetectedBy | None = None
    message: str = ""
    n_grasps: int = 0
    candidate_index: int | None = None
    attempts: list = field(default_factory=list)
    grasp: dict | None = None
    grasp_pose: dict | None = None
    plan: dict | None = None
    lift_height_m: float | None = None
    final_opening_m: float | None = None
    displacement_before_close_m: float | None = None
    timing: dict = field(default_factory=dict)  # ms: settle, capture, label, detect, plan; s: sim, wall

    def to_dict(self) -> dict:
        d = asdict(self)
        d["reason"] = str(self.reason)
        d["detected_by"] = None if self.detected_by is None else str(self.detected_by)
        return d


def judged_object_id(grasp: Grasp, label: np.ndarray | None, truths: dict[int, list[Grasp]],
                     object_id: int) -> int:
    """The object whose ground truth judges ``grasp``: the one under its centre in the label
    image when it has labels, else ``object_id``."""
    oid = pixel_at(label, grasp.center_px) or 0
    return oid if truths.get(oid) else object_id


def detection(grasp: Grasp, truth: list[Grasp],
              full_resolution: Callable[[], bool] | None = None) -> DetectedBy | None:
    """The paper's vision test: does ``grasp`` match one of ``truth``, else (when given) does
    ``full_resolution()`` find a matching positive? None when neither."""
    if matches_any(grasp, truth):
        return DetectedBy.LABELS
    if full_resolution is not None and full_resolution():
        return DetectedBy.FULL_RESOLUTION
    return None


def between_fingers(p_G: np.ndarray, opening_m: float, gripper: GripperGeometry = WSG50) -> bool:
    """Does the object's bounding box in G overlap the gap between the two pads?"""
    lo, hi = p_G.min(axis=0), p_G.max(axis=0)
    gap_lo = np.array([-opening_m / 2, -gripper.finger_width_m / 2, gripper.palm_face_z_m])
    gap_hi = np.array([opening_m / 2, gripper.finger_width_m / 2, gripper.tip_depth_m])
    return bool(np.all(hi >= gap_lo) and np.all(lo <= gap_hi)) and opening_m > 0.002


def _angle_between(R1: np.ndarray, R2: np.ndarray) -> float:
    c = (np.trace(R1.T @ R2) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def record_failure(res: PickTrialResult, e: Exception) -> None:
    """A trial that raised: ``timeout`` for TimeoutError, else ``error`` with the traceback."""
    if isinstance(e, TimeoutError):
        res.reason, res.message = PickOutcome.TIMEOUT, str(e)
    else:
        res.reason = PickOutcome.ERROR
        res.message = f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=4)}"


def judge_pick(station: Station, context, obj: StationObject, plan: PickPlan,
               advance: Callable[[float], None], res: PickTrialResult) -> None:
    """Play a pick out to its end and judge it (open and closed loop alike).

    ``advance(t_rel)`` runs the simulator to ``t_rel`` seconds after the plan's start. Fills
    ``res``: success, reason (collision / missed / slipped), message, lift height, final opening.
    """
    kt = plan.keyframe_times
    X0 = object_state(station, context, obj).X_WO
    advance(kt["grasp"])
    X1 = object_state(station, context, obj).X_WO
    disp = float(np.linalg.norm(X1[:3, 3] - X0[:3, 3]))
    turn = _angle_between(X0[:3, :3], X1[:3, :3])
    res.displacement_before_close_m = disp
    pushed = disp > 0.02 or turn > 20.0
    advance(kt["lifted"])
    z_lift = object_state(station, context, obj).lowest_z_m
    advance(plan.duration_s)
    end = object_state(station, context, obj)
    z_end = end.lowest_z_m
    width = finger_opening(station, context)
    res.lift_height_m = z_end - TABLE_Z
    res.final_opening_m = width
    held = between_fingers(end.p_G, station.gripper.pad_gap_m(width), station.gripper)
    if z_end - TABLE_Z >= LIFT_TARGET_M and held:
        res.success, res.reason = True, PickOutcome.SUCCESS
    elif pushed:
        res.reason = PickOutcome.COLLISION
        res.message = f"object pushed {100 * disp:.1f} cm / {turn:.0f} deg before closing"
    elif z_lift - TABLE_Z < 0.02:
        res.reason = PickOutcome.MISSED
        res.message = f"object not lifted (fingers at {1000 * width:.1f} mm)"
    else:
        res.reason = PickOutcome.SLIPPED
        res.message = (f"lifted to {100 * (z_lift - TABLE_Z):.1f} cm, after the hold "
                       f"{100 * (z_end - TABLE_Z):.1f} cm, held={held}")
