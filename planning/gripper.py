"""Geometry of the WSG-50-class parallel gripper, shared by the model file, labeller and planner.

Gripper frame G (the "grasp frame"): origin midway between the two finger pads at the pads'
centre; +z_G is the approach direction (from the palm towards the object); +x_G is the closing
axis (the fingers move along +-x_G); +y_G = z_G x x_G runs across the pad (the jaw width).
A top-down grasp therefore has z_G = -z_W. ``models/wsg50.sdf`` is built to these numbers
(tests/test_models.py checks that the two agree).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GripperGeometry:
    max_opening_m: float = 0.110        # WSG 50 stroke
    min_opening_m: float = 0.0
    finger_length_m: float = 0.060      # along z_G, from palm face to finger tip
    finger_thickness_m: float = 0.012   # along x_G
    finger_width_m: float = 0.022       # along y_G: the jaw / pad width
    pad_center_from_tip_m: float = 0.018  # grasp frame origin sits this far above the tip
    palm_size_m: tuple[float, float, float] = (0.146, 0.052, 0.072)  # x, y, z of the body box
    max_force_n: float = 80.0
    max_speed_m_s: float = 0.42
    closed_gap_m: float = 0.0           # pad gap with the finger joints at zero (the measured
                                        # opening q_right - q_left is the gap less this)

    def pad_gap_m(self, joint_opening_m: float) -> float:
        """The gap between the pads at a measured joint opening (``wsg.state_measured``)."""
        return joint_opening_m + self.closed_gap_m

    @property
    def tip_depth_m(self) -> float:
        """How far the finger tips reach past the grasp frame origin along +z_G."""
        return self.pad_center_from_tip_m

    @property
    def palm_face_z_m(self) -> float:
        """z_G of the palm face (negative: behind the grasp frame)."""
        return self.pad_center_from_tip_m - self.finger_length_m


WSG50 = GripperGeometry()
