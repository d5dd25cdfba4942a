"""The labeller's settings, its reason codes and the labels it produces (3-D grasps and rectangles).

Reason values are the strings saved in a dataset's ``negatives[].reason`` and ``grasps_3d[].reason``
(docs/dataset_format.md); ``LabelReason`` is a ``StrEnum`` so a member compares, hashes and
serialises exactly like its string.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from perception.grasp import Grasp


class LabelReason(StrEnum):
    """Why a candidate grasp fails (``OK`` for positives); negatives carry one of these."""

    OK = "ok"
    OFF_OBJECT = "off_object"          # the fingers close on nothing
    TOO_WIDE = "too_wide"              # the object is wider than the stroke (with margin)
    COLLISION = "collision"            # finger / palm descent hits an object
    TABLE = "table"                    # finger tips would go into the table
    NOT_ANTIPODAL = "not_antipodal"    # contact normals outside the friction cone
    TWO_OBJECTS = "two_objects"        # another object lies between the fingers
    WRONG_ANGLE = "wrong_angle"        # a positive turned away from its axis (fails one of the above)
    TOO_THIN = "too_thin"              # the contact width is below the closed gap + ``min_width_m``
    TIP_CONTACT = "tip_contact"        # the object would be touched only by the finger tips
    MARGINAL = "marginal"              # contact so near the tips that the part may slip below them:
                                       # neither a positive nor a negative (never saved as either)


@dataclass
class LabellerParams:
    mu: float = 0.5                      # friction coefficient for the antipodal cone
    approach_margin_m: float = 0.008     # pre-grasp clearance per side beyond the contact
    # ... down to this where the stroke leaves no more (a 102 mm can in the 110 mm WSG 50)
    min_approach_margin_m: float = 0.004
    draw_margin_m: float = 0.005         # extra per side on the drawn rectangle's opening
    tip_clearance_m: float = 0.003       # finger tips stay this far above the table (= backprojection)
    pad_below_top_m: float = 0.005       # pad centre at least this far below the object's top
    min_width_m: float = 0.004
    min_contact_above_tip_m: float = 0.001  # contact patch centre at least this far above the tips
    sure_contact_above_tip_m: float = 0.0015  # ... and this far for a positive (between: marginal)
    sample_spacing_m: float = 0.0022     # surface sample spacing (collision resolution)
    max_samples_per_object: int = 9000
    proposals_per_object: int = 260
    max_normal_tilt_deg: float = 50.0    # proposal normals at most this far from horizontal
    yaw_jitter_deg: float = 6.0
    nms_distance_m: float = 0.012        # grasps closer than this ...
    nms_angle_deg: float = 20.0          # ... and turned less than this are near-duplicates
    max_grasps_per_object: int = 40
    max_negatives_per_object: int = 40
    patch_tolerance_m: float = 0.002     # points within this of the extreme form the contact patch
    min_rect_px: float = 3.0
    judge_at_planner_pose: bool = True   # a negative must also fail at the pose the planner makes of it
    negative_graze_m: float = 0.003      # a negative must fail for fingers and palm this much narrower per side

    def pre_opening_m(self, width_m: float, max_opening_m: float) -> float | None:
        """The fingers' opening before closing on a contact width: ``approach_margin_m`` per side,
        as little as ``min_approach_margin_m`` where the stroke ends first; None if even that
        does not fit."""
        if width_m + 2 * self.min_approach_margin_m > max_opening_m + 1e-9:
            return None
        return min(width_m + 2 * self.approach_margin_m, max_opening_m)

    @classmethod
    def for_positives(cls) -> "LabellerParams":
        """For a caller that reads only the positives (pick trials, the oracle): the planner-pose
        check of the negatives is skipped (160 ms of a trial's 370 ms of labelling). The check
        draws no random numbers, so the positives are the same."""
        return cls(judge_at_planner_pose=False)


@dataclass
class Grasp3D:
    """A 3-D grasp: pose of the grasp frame G in the world, contact width, pre-grasp opening."""

    X_WG: np.ndarray
    opening_m: float                 # finger separation at contact (the object's width there)
    pregrasp_opening_m: float        # opening while descending (opening + 2 * approach margin)
    object_id: int
    quality: float
    reason: LabelReason = LabelReason.OK   # OK for positives, else why it fails

    def to_dict(self) -> dict:
        return {"X_WG": np.asarray(self.X_WG).tolist(), "opening_m": float(self.opening_m),
                "pregrasp_opening_m": float(self.pregrasp_opening_m),
                "object_id": int(self.object_id), "quality": float(self.quality),
                "reason": str(self.reason)}

    @classmethod
    def from_dict(cls, d: dict) -> Grasp3D:
        return cls(np.asarray(d["X_WG"], dtype=float), float(d["opening_m"]),
                   float(d["pregrasp_opening_m"]), int(d["object_id"]), float(d["quality"]),
                   LabelReason(d.get("reason", LabelReason.OK)))


@dataclass
class ObjectLabels:
    object_id: int
    name: str
    grasps: list[Grasp3D] = field(default_factory=list)          # positives, 3-D
    positives: list[Grasp] = field(default_factory=list)         # same order as grasps
    negative_grasps: list[Grasp3D] = field(default_factory=list)
    negatives: list[Grasp] = field(default_factory=list)         # same order as negative_grasps
    proposals: int = 0
    rejections: dict[LabelReason, int] = field(default_factory=dict)


@dataclass
class SceneLabels:
    objects: list[ObjectLabels]

    @property
    def positives(self) -> list[Grasp]:
        return [g for o in self.objects for g in o.positives]

    @property
    def negatives(self) -> list[Grasp]:
        return [g for o in self.objects for g in o.negatives]

    @property
    def grasps(self) -> list[Grasp3D]:
        return [g for o in self.objects for g in o.grasps]

    @property
    def negative_grasps(self) -> list[Grasp3D]:
        return [g for o in self.objects for g in o.negative_grasps]
