"""A tilted approach for a grasp too near the arm's base, or too far from it, to be reached from
straight above.

Top-down poses end about 0.39 m from an iiwa's base at table height (our arm and gripper): an
object pushed nearer than that (a scanned drill at 0.31 m, a tennis ball) had no reachable grasp,
and clearing stopped with it on the table. Tilting the approach axis ``z_G`` towards the base, by
turning the pose about the horizontal axis across the base's radial direction, moves the wrist
outwards by about ``sin(tilt)`` x the grasp frame's distance to the flange, and 20-25 degrees
reach 0.28-0.30 m. A negative tilt leans it away from the base and brings the wrist inwards, for
an object at the far edge (a tennis ball that rolled to 0.83 m).

The closing axis must be roughly across the radial direction (``MAX_RADIAL_CLOSING``): then both
fingers stay at one height; a radial closing axis would put one finger tip lower by half the
opening x ``sin(tilt)``. The pose is raised until every finger-tip corner is at least
``tip_clearance_m`` above the table. Pure numpy: no Drake.
"""

from __future__ import annotations

import math

import numpy as np

from planning.backprojection import BackprojectionError, GraspPose
from planning.gripper import GripperGeometry

MAX_RADIAL_CLOSING = 0.5          # |x_G . radial| at most this (the axis within 30 degrees of tangential)


def _rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: the rotation by ``angle`` about the unit vector ``axis``."""
    k = np.asarray(axis, float)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def tilt_towards_base(grasp_pose: GraspPose, p_WBase, tilt_rad: float, gripper: GripperGeometry,
                      tip_clearance_m: float) -> GraspPose:
    """``grasp_pose`` (top-down) with its approach axis tilted ``tilt_rad`` towards the arm's
    base (away from it when negative), raised so that the finger tips clear the table; raises
    BackprojectionError when its closing axis is too near the radial direction to tilt."""
    X = np.asarray(grasp_pose.X_WG, float)
    p = X[:3, 3]
    radial = np.array([p[0] - p_WBase[0], p[1] - p_WBase[1], 0.0])
    n = float(np.linalg.norm(radial))
    if n < 1e-6:
        raise BackprojectionError("the grasp is above the arm's base: no direction to tilt")
    radial /= n
    if abs(float(X[:3, 0] @ radial)) > MAX_RADIAL_CLOSING:
        raise BackprojectionError("the closing axis points at the arm's base: a tilt would lower one finger")
    # about z_W x radial, a positive turn takes z_G = -z_W to -cos(t) z_W - sin(t) radial
    R = _rotation_about(np.cross([0.0, 0.0, 1.0], radial), tilt_rad) @ X[:3, :3]
    h = 0.5 * grasp_pose.opening_m
    xs = (h, h + gripper.finger_thickness_m, -h, -h - gripper.finger_thickness_m)
    ys = (0.5 * gripper.finger_width_m, -0.5 * gripper.finger_width_m)
    tips_G = np.array([[x, y, gripper.tip_depth_m] for x in xs for y in ys])
    lowest_z = float(np.min(tips_G @ R[2, :])) + p[2]
    X_tilted = np.eye(4)
    X_tilted[:3, :3] = R
    X_tilted[:3, 3] = p
    X_tilted[2, 3] += max(grasp_pose.table_z_m + tip_clearance_m - lowest_z, 0.0)
    return GraspPose(X_tilted, grasp_pose.opening_m, grasp_pose.surface_z_m, grasp_pose.table_z_m,
                     grasp_pose.object_height_m, grasp_pose.grasp, grasp_pose.on_object,
                     grasp_pose.extent_m)
