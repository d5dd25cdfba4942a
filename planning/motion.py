"""Pick motion: keyframes as a ``PiecewisePose``, differential IK along it, a joint trajectory out.

Keyframes of the grasp frame G (planning/gripper.py):

    start (the arm's current pose) -> pre-grasp (straight above the grasp, finger tips
    ``pregrasp_clearance_m`` above the object's top) -> grasp (a vertical descent) -> close
    (hold still while the fingers close) -> lift (straight up ``lift_m``) -> hold.

Collision avoidance is by construction: the free move happens at pre-grasp height or above (the
start pose is the arm's home, above the workspace), the approach and lift are vertical lines
through the grasp point, and back-projection keeps the finger tips above the table.

Before committing to a grasp the planner checks it (``check_reachable``): Drake's
``InverseKinematics`` (joint limits as bounds, position within 1 mm, orientation within 1 deg) at
the grasp and the lift keyframes, from the nominal posture. Only then does it run the differential
IK along the whole path, one of two solvers (``MotionParams.diff_ik``):

* ``DiffIK.DLS`` (the default): damped least squares on the 6x7 Jacobian of G, a null-space pull
  towards the nominal posture, joint velocity limits by uniform scaling (``velocity_fraction`` of
  the datasheet limits) after the fact, joint position limits by clipping with a margin.
* ``DiffIK.DRAKE``: Drake's ``DoDifferentialInverseKinematics``, a QP per knot with the joint
  position limits (same margin), the joint velocity limits (``velocity_fraction`` of the datasheet)
  and optionally joint acceleration limits as constraints, the commanded spatial velocity scaled
  down along its own direction where they bind, and the same centring on the nominal posture in
  the Jacobian's null space (``nullspace_gain``).

Both servo onto the same targets (a knot's target pose minus where the arm is, over ``dt_s``), so
a residual does not accumulate. A keyframe missed by more than the tolerance means "unreachable"
too. ``python -m planning.motion_bench`` compares the two on the same random grasps: Drake's QP
tracks the straight lines more closely where both succeed (sub-millimetre either way), but where
the elbow reaches its limit on the free move (grasps near the base) its direction-preserving step
stalls and the plan fails, while the least squares step slides along the limit off the line
(upwards and sideways, up to ~5 cm) and is back on it before the pre-grasp keyframe. The result is a ``PickPlan``: joint knots every ``dt_s`` (a
cubic spline for the arm's position command) and the gripper's width command.

The time scaling of every segment is a smoothstep (zero velocity at each keyframe), with durations
from Cartesian speed limits. ``plan_first_reachable`` walks an ordered candidate list and returns
the first plan that passes, with every rejection recorded.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Callable

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DifferentialInverseKinematicsStatus,
    DoDifferentialInverseKinematics,
    InverseKinematics,
)
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, JacobianWrtVariable
from pydrake.solvers import Solve
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose

from perception import MODELS_DIR
from planning.backprojection import GraspPose, as_pose_matrix
from planning.gripper import WSG50, GripperGeometry

IIWA_SDF = MODELS_DIR / "iiwa14.sdf"
WSG_SDF = MODELS_DIR / "wsg50.sdf"
# The arm's home pose (the one definition): gripper pointing down at about (0.25, 0, 0.55), elbow
# behind the base; the whole arm stays at x_W < 0.3, outside the camera's view of the workspace.
IIWA_HOME_Q = (0.0, -0.433, 0.0, -1.881, 0.0, 1.566, 0.0)


class Unreachable(RuntimeError):
    """A grasp the arm cannot execute (IK failed, joint limits, keyframe missed)."""


class DiffIK(str, Enum):
    """The differential IK that turns the keyframe path into joint knots (``MotionParams.diff_ik``).

    A ``str`` enum: ``MotionParams(diff_ik="drake")`` works as well as ``DiffIK.DRAKE``.
    """

    DLS = "dls"        # this module's damped least squares, velocity limits by time stretching
    DRAKE = "drake"    # Drake's DoDifferentialInverseKinematics (QP, limits as constraints)


@dataclass(frozen=True)
class MotionParams:
    pregrasp_clearance_m: float = 0.08   # finger tips above the object's top at pre-grasp
    min_pregrasp_z_m: float = 0.0        # ... and never lower than this (world z)
    lift_m: float = 0.25                 # the judge wants >= 0.10 m under a tilted object
    free_speed_m_s: float = 0.40
    approach_speed_m_s: float = 0.15
    lift_speed_m_s: float = 0.15
    rot_speed_rad_s: float = 1.5
    min_segment_s: float = 0.4
    open_s: float = 0.0                  # extra wait at pre-grasp for the fingers to open
    close_s: float = 0.7                 # at the grasp, fingers closing
    hold_s: float = 1.0                  # the judged hold after the lift
    settle_s: float = 0.2                # after the hold, before judging
    dt_s: float = 0.04                   # differential IK step (joint knots)
    diff_ik: DiffIK = DiffIK.DLS         # the solver along the path (DiffIK.DRAKE: Drake's QP)
    damping: float = 1e-3                # damped least squares (DLS only)
    nullspace_gain: float = 0.5          # pull towards the nominal posture (both solvers)
    joint_accel_limit_rad_s2: float | None = None  # DRAKE only: |qdd| bound (the model has none)
    velocity_fraction: float = 0.8       # of the datasheet joint speed limits
    joint_margin_rad: float = 0.03
    position_tol_m: float = 0.002        # keyframe tracking tolerance
    rotation_tol_rad: float = math.radians(2.0)
    ik_position_tol_m: float = 0.001
    ik_rotation_tol_rad: float = math.radians(1.0)
    check_lift: bool = True
    # when no candidate is reachable from straight above, tilt the approach this much towards the
    # base (> 0: an object near it) or away from it (< 0: at the far edge), in turn
    # (planning/approach_tilt.py; () = off)
    reach_tilts_rad: tuple[float, ...] = tuple(math.radians(d) for d in (20.0, 30.0, -20.0, -30.0))
    grip_width_m: float = -0.04          # width command when closed, below zero: the WSG controller
                                         # grips with 200 N/m x (width - command) up to the force limit,
                                         # so a 0 command gave ~2 N on the bowl wall (fingers stalled at
                                         # 12 mm) and it slipped; -0.20 (40 N) squeezed the glasses out


class ArmModel:
    """Kinematics-only arm plant with the grasp frame G fixed to the flange.

    By default our arm (models/iiwa14.sdf) with our gripper's grasp frame (models/wsg50.sdf's
    ``grasp_frame``, the gripper body at ``X_EB`` in the flange frame ``iiwa_link_ee``). A station
    built from another scenario gives its own: ``arm_url`` (a ``package://`` or ``file://`` URL,
    resolved by a parser that ``configure_parser`` sets up), the arm's ``base_frame`` and
    ``ee_frame``, and ``X_EG`` (G in the ee frame, as loaded). ``X_WBase``: the arm base in the world.
    """

    def __init__(self, X_WBase=None, X_EB=None, nominal_q=IIWA_HOME_Q,
                 iiwa_sdf: Path = IIWA_SDF, wsg_sdf: Path = WSG_SDF, ee_frame: str = "iiwa_link_ee", *,
                 X_EG=None, arm_url: str | None = None, base_frame: str = "iiwa_link_0",
                 configure_parser: Callable[[Parser], None] | None = None):
        X_WBase = RigidTransform() if X_WBase is None else RigidTransform(as_pose_matrix(X_WBase))
        self.p_WBase = X_WBase.translation().copy()
        if X_EG is None:
            # The grasp frame in the gripper body, read from the gripper model.
            X_EB = RigidTransform() if X_EB is None else RigidTransform(as_pose_matrix(X_EB))
            tmp = MultibodyPlant(0.0)
            wsg = Parser(tmp).AddModels(str(wsg_sdf))[0]
            self.X_EG = X_EB @ tmp.GetFrameByName("grasp_frame", wsg).GetFixedPoseInBodyFrame()
        else:
            self.X_EG = RigidTransform(as_pose_matrix(X_EG))

        plant = MultibodyPlant(0.0)
        parser = Parser(plant)
        if configure_parser is not None:
            configure_parser(parser)
        models = parser.AddModelsFromUrl(arm_url) if arm_url else parser.AddModels(str(iiwa_sdf))
        self.iiwa = models[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base_frame, self.iiwa), X_WBase)
        ee = plant.GetFrameByName(ee_frame, self.iiwa)
        self.frame_G = plant.AddFrame(FixedOffsetFrame("grasp_frame", ee, self.X_EG))
        plant.Finalize()
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.nq = plant.num_positions()
        if self.nq != 7:
            raise ValueError(f"expected a 7-joint arm, got {self.nq} positions")
        self.q_lo = plant.GetPositionLowerLimits()
        self.q_hi = plant.GetPositionUpperLimits()
        self.v_max = plant.GetVelocityUpperLimits()
        self.nominal_q = np.asarray(nominal_q, dtype=float)
        self._world = plant.world_frame()

    # ---- kinematics -----------------------------------------------------------------------------
    def fk(self, q) -> RigidTransform:
        self.plant.SetPositions(self.context, q)
        return self.frame_G.CalcPoseInWorld(self.context)

    def jacobian(self, q) -> np.ndarray:
        """6x7 spatial velocity Jacobian of G in the world (angular rows first)."""
        self.plant.SetPositions(self.context, q)
        return self.plant.CalcJacobianSpatialVelocity(
            self.context, JacobianWrtVariable.kV, self.frame_G, np.zeros(3), self._world, self._world)

    def fk_and_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """X_WG (4x4) and its 6x7 Jacobian at q (one SetPositions)."""
        self.plant.SetPositions(self.context, q)
        X = self.frame_G.CalcPoseInWorld(self.context).GetAsMatrix4()
        J = self.plant.CalcJacobianSpatialVelocity(
            self.context, JacobianWrtVariable.kV, self.frame_G, np.zeros(3), self._world, self._world)
        return X, J

    def ik(self, X_WG, q_seed=None, position_tol: float = 1e-3,
           rotation_tol: float = math.radians(1.0)) -> np.ndarray | None:
        """Drake InverseKinematics for G at X_WG within joint limits; None when it fails."""
        X = RigidTransform(as_pose_matrix(X_WG))
        ik = InverseKinematics(self.plant, with_joint_limits=True)
        q = ik.q()
        p = X.translation()
        ik.AddPositionConstraint(self.frame_G, np.zeros(3), self._world,
                                 p - position_tol, p + position_tol)
        ik.AddOrientationConstraint(self.frame_G, RotationMatrix(), self._world, X.rotation(),
                                    rotation_tol)
        prog = ik.get_mutable_prog()
        seed = self.nominal_q if q_seed is None else np.asarray(q_seed, dtype=float)
        prog.AddQuadraticErrorCost(np.eye(self.nq) * 0.1, self.nominal_q, q)
        prog.SetInitialGuess(q, seed)
        result = Solve(prog)
        if not result.is_success():
            return None
        return result.GetSolution(q)


def pose_error(X_target: RigidTransform, X: RigidTransform) -> np.ndarray:
    """6-vector (angular, linear) that moves X onto X_target, expressed in the world."""
    R_err = X_target.rotation() @ X.rotation().inverse()
    aa = R_err.ToAngleAxis()
    return np.concatenate([aa.axis() * aa.angle(), X_target.translation() - X.translation()])


def pose_error_matrix(X_target: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``pose_error`` on 4x4 matrices (numpy only: the differential IK's inner loop)."""
    R = X_target[:3, :3] @ X[:3, :3].T
    c = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    angle = math.acos(c)
    if angle < 1e-6:
        w = v
    elif angle < math.pi - 1e-3:
        w = v * (angle / math.sin(angle))
    else:  # near a half turn: let Drake do the careful log map
        aa = RotationMatrix(R).ToAngleAxis()
        w = aa.axis() * aa.angle()
    return np.concatenate([w, X_target[:3, 3] - X[:3, 3]])


def _smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


class ReferencePath:
    """The Cartesian target of the differential IK: the keyframes as a linear ``PiecewisePose``,
    each segment timed by a smoothstep (zero velocity at every keyframe).

    Keyframes at the same time as the previous one (a zero-length wait) are dropped.
    """

    def __init__(self, times, poses):
        kt, kp = [times[0]], [poses[0]]
        for t, X in zip(times[1:], poses[1:]):
            if t > kt[-1] + 1e-9:
                kt.append(t)
                kp.append(X)
        self.poses = kp
        self.path = PiecewisePose.MakeLinear(kt, [RigidTransform(X) for X in kp])
        self.seg_times = np.asarray(kt)
        # close / hold segments: the target does not move
        self.constant = [np.allclose(kp[i], kp[i + 1]) for i in range(len(kp) - 1)]

    @property
    def duration(self) -> float:
        return float(self.seg_times[-1])

    def segment(self, t: float) -> int:
        return min(int(np.searchsorted(self.seg_times, t, side="right")) - 1, len(self.seg_times) - 2)

    def pose(self, t: float, i: int | None = None) -> np.ndarray:
        """X_WG target (4x4) at time t (in segment i, found when not given)."""
        i = self.segment(t) if i is None else i
        t0, t1 = self.seg_times[i], self.seg_times[i + 1]
        s = _smoothstep((t - t0) / (t1 - t0))
        return self.path.GetPose(t0 + s * (t1 - t0)).GetAsMatrix4()


@dataclass
class PickPlan:
    """A committed pick: joint knots, gripper command, keyframe times and what they are for."""

    times: np.ndarray                  # (N,)
    q: np.ndarray                      # (N, 7)
    keyframe_times: dict               # name -> time (start, pregrasp, grasp, closed, lifted, end)
    opening_m: float
    grip_width_m: float
    X_WG_grasp: np.ndarray
    X_WG_lift: np.ndarray
    plan_ms: float = 0.0
    flipped: bool = False
    max_velocity_fraction: float = 0.0  # highest joint speed / its limit along the plan
    grasp_pose: GraspPose | None = None

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    @property
    def t_close(self) -> float:
        return self.keyframe_times["grasp"]

    def iiwa_trajectory(self, t0: float = 0.0) -> PiecewisePolynomial:
        """Arm position command (cubic, zero velocity at both ends), starting at ``t0``."""
        return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            self.times + t0, self.q.T, np.zeros(7), np.zeros(7))

    def wsg_trajectory(self, t0: float = 0.0, current_width: float | None = None) -> PiecewisePolynomial:
        """Gripper width command: open to ``opening_m`` straight away, close at the grasp."""
        t_c = self.keyframe_times["grasp"] + t0
        start = self.opening_m if current_width is None else current_width
        t_open = t0 + 0.3
        knots_t = [t0, t_open, t_c, t_c + 0.05, self.times[-1] + t0 + 1.0]
        knots_w = [start, self.opening_m, self.opening_m, self.grip_width_m, self.grip_width_m]
        if t_open >= t_c:
            knots_t = [t0, t_c, t_c + 0.05, self.times[-1] + t0 + 1.0]
            knots_w = [self.opening_m, self.opening_m, self.grip_width_m, self.grip_width_m]
        return PiecewisePolynomial.FirstOrderHold(knots_t, np.asarray(knots_w)[None, :])

    def to_dict(self) -> dict:
        return {"keyframe_times": self.keyframe_times, "opening_m": self.opening_m,
                "X_WG_grasp": np.asarray(self.X_WG_grasp).tolist(), "plan_ms": self.plan_ms,
                "flipped": self.flipped, "duration_s": self.duration_s,
                "max_velocity_fraction": self.max_velocity_fraction}


def _yaw(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def choose_flip(grasp_pose: GraspPose, X_WG_start) -> GraspPose:
    """Of x_G and -x_G, the one needing the smaller turn about the vertical from the start pose."""
    R0 = as_pose_matrix(X_WG_start)[:3, :3]
    yaw0 = math.atan2(R0[1, 0], R0[0, 0])
    yaw = _yaw(grasp_pose.X_WG[:3, :3])
    d = (yaw - yaw0 + math.pi) % (2 * math.pi) - math.pi
    return grasp_pose.flipped() if abs(d) > math.pi / 2 else grasp_pose


def keyframes(grasp_pose: GraspPose, X_WG_start, params: MotionParams, gripper: GripperGeometry = WSG50):
    """(names, times, poses) of the pick: start, pregrasp, grasp, closed, lifted, end."""
    p = params
    X0 = as_pose_matrix(X_WG_start)
    Xg = np.asarray(grasp_pose.X_WG, dtype=float)
    top = max(grasp_pose.surface_z_m, Xg[2, 3])
    z_pre = max(top + gripper.tip_depth_m + p.pregrasp_clearance_m, p.min_pregrasp_z_m, Xg[2, 3])
    Xpre = Xg.copy()
    Xpre[2, 3] = z_pre
    Xlift = Xg.copy()
    Xlift[2, 3] += p.lift_m

    def dur(Xa, Xb, speed):
        d = np.linalg.norm(Xb[:3, 3] - Xa[:3, 3])
        R = Xb[:3, :3] @ Xa[:3, :3].T
        ang = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))
        # smoothstep peaks at 1.5x the mean speed: scale so the peak respects the limit
        return max(1.5 * d / speed, 1.5 * ang / p.rot_speed_rad_s, p.min_segment_s)

    names = ["start", "pregrasp", "opened", "grasp", "closed", "lifted", "end"]
    poses = [X0, Xpre, Xpre, Xg, Xg, Xlift, Xlift]
    durations = [dur(X0, Xpre, p.free_speed_m_s), p.open_s, dur(Xpre, Xg, p.approach_speed_m_s),
                 p.close_s, dur(Xg, Xlift, p.lift_speed_m_s), p.hold_s + p.settle_s]
    # Zero-length segments (no open wait) are dropped for the PiecewisePose.
    times = [0.0]
    for d in durations:
        times.append(times[-1] + d)
    return names, times, poses


class MotionPlanner:
    """Plans picks for one arm; reuse one planner (it owns the kinematic plant)."""

    def __init__(self, arm: ArmModel | None = None, params: MotionParams = MotionParams(),
                 gripper: GripperGeometry = WSG50):
        self.arm = arm or ArmModel()
        self.params = params
        self.gripper = gripper

    # ---- checks --------------------------------------------------------------------------------
    def check_reachable(self, grasp_pose: GraspPose, X_WG_lift: np.ndarray | None = None) -> np.ndarray:
        """IK at the grasp (and lift) keyframes within joint limits; raises Unreachable."""
        p = self.params
        q_grasp = self.arm.ik(grasp_pose.X_WG, None, p.ik_position_tol_m, p.ik_rotation_tol_rad)
        if q_grasp is None:
            raise Unreachable("no IK solution within joint limits at the grasp pose")
        if p.check_lift and X_WG_lift is not None:
            if self.arm.ik(X_WG_lift, q_grasp, p.ik_position_tol_m, p.ik_rotation_tol_rad) is None:
                raise Unreachable("no IK solution within joint limits at the lift pose")
        return q_grasp

    # ---- differential IK along the keyframe path -----------------------------------------------
    def track(self, q_start, names, times, poses) -> tuple[np.ndarray, np.ndarray, float]:
        """Joint knots along the keyframe path (smoothstep timing per segment).

        Returns (knot times, knots (N, 7), highest joint speed / its limit). The solver is
        ``params.diff_ik``; either way a knot velocity over ``velocity_fraction`` of the limit
        stretches the time axis uniformly (the Drake QP keeps under it by construction).
        """
        p, arm = self.params, self.arm
        ref = ReferencePath(times, poses)
        seg_times = ref.seg_times
        lo = arm.q_lo + p.joint_margin_rad
        hi = arm.q_hi - p.joint_margin_rad
        q = np.asarray(q_start, dtype=float).copy()
        if np.any(q < arm.q_lo - 1e-6) or np.any(q > arm.q_hi + 1e-6):
            raise Unreachable("the start configuration is outside the joint limits")
        n_steps = max(int(math.ceil(seg_times[-1] / p.dt_s)), 1)
        dt = seg_times[-1] / n_steps
        solver = DiffIK(p.diff_ik)
        if solver is DiffIK.DLS:
            step = self._dls_stepper(dt, lo, hi)
        elif solver is DiffIK.DRAKE:
            step = self._drake_stepper(dt, lo, hi)
        else:  # pragma: no cover - DiffIK() already rejects unknown names
            raise ValueError(f"unknown differential IK {p.diff_ik!r}")
        out_t, out_q = [0.0], [q.copy()]
        max_vfrac = 0.0
        v = np.zeros(arm.nq)
        for k in range(1, n_steps + 1):
            t = k * dt
            i = ref.segment(t)
            t1 = seg_times[i + 1]
            if ref.constant[i]:  # close / hold: the previous segment already converged onto Xa
                out_t.append(t)
                out_q.append(q.copy())
                v = np.zeros(arm.nq)
                continue
            X_d = ref.pose(t, i)
            at_key = abs(t - t1) < 1e-9 or (k < n_steps and (k + 1) * dt > t1 + 1e-9)
            q_new = step(q, v, X_d, at_key, t)
            v = (q_new - q) / dt
            q = q_new
            vfrac = float(np.max(np.abs(q - out_q[-1]) / (dt * arm.v_max)))
            max_vfrac = max(max_vfrac, vfrac)
            out_t.append(t)
            out_q.append(q.copy())
        times_out = np.asarray(out_t)
        q_out = np.asarray(out_q)
        # Velocity limits: stretch time uniformly if any joint would exceed its fraction.
        if max_vfrac > p.velocity_fraction:
            times_out = times_out * (max_vfrac / p.velocity_fraction)
            max_vfrac = p.velocity_fraction
        return times_out, q_out, max_vfrac

    def _dls_stepper(self, dt: float, lo: np.ndarray, hi: np.ndarray):
        """One knot of damped least squares: q at the knot from the previous q and the target."""
        p, arm = self.params, self.arm
        lam_eye6 = p.damping * np.eye(6)

        def step(q, v, X_d, at_key, t):
            # One damped Newton step per knot (the error to the *next* target includes the
            # residual of the last one, so nothing accumulates); three at a keyframe so that
            # keyframes are hit to well under a millimetre.
            for _ in range(3 if at_key else 1):
                X, J = arm.fk_and_jacobian(q)
                e = pose_error_matrix(X_d, X)
                # [x | Y] = (J J^T + lam I)^-1 [e | J]: the DLS step and the null-space projector
                xy = np.linalg.solve(J @ J.T + lam_eye6, np.column_stack([e, J]))
                dq = J.T @ xy[:, 0]
                d_nom = p.nullspace_gain * dt * (arm.nominal_q - q)
                dq += d_nom - J.T @ (xy[:, 1:] @ d_nom)
                q = np.clip(q + dq, lo, hi)
            return q

        return step

    def drake_parameters(self, dt: float, lo: np.ndarray | None = None,
                         hi: np.ndarray | None = None) -> DifferentialInverseKinematicsParameters:
        """Drake's differential IK parameters for this arm and ``params`` at time step ``dt``."""
        p, arm = self.params, self.arm
        lo = arm.q_lo + p.joint_margin_rad if lo is None else lo
        hi = arm.q_hi - p.joint_margin_rad if hi is None else hi
        prm = DifferentialInverseKinematicsParameters(arm.nq, arm.nq)
        prm.set_time_step(dt)
        prm.set_nominal_joint_position(arm.nominal_q)
        prm.set_joint_centering_gain(p.nullspace_gain * np.eye(arm.nq))
        prm.set_joint_position_limits((lo, hi))
        v_lim = p.velocity_fraction * arm.v_max
        prm.set_joint_velocity_limits((-v_lim, v_lim))
        if p.joint_accel_limit_rad_s2 is not None:
            a = np.full(arm.nq, float(p.joint_accel_limit_rad_s2))
            prm.set_joint_acceleration_limits((-a, a))
        return prm

    def _drake_stepper(self, dt: float, lo: np.ndarray, hi: np.ndarray):
        """One knot of Drake's differential IK: the spatial velocity that closes the pose error
        in one step, through ``DoDifferentialInverseKinematics`` (limits as QP constraints)."""
        prm = self.drake_parameters(dt, lo, hi)
        arm = self.arm

        def step(q, v, X_d, at_key, t):
            X, J = arm.fk_and_jacobian(q)
            V = pose_error_matrix(X_d, X) / dt
            res = DoDifferentialInverseKinematics(q, v, V, J, prm)
            if res.status == DifferentialInverseKinematicsStatus.kNoSolutionFound:
                raise Unreachable(f"Drake differential IK found no solution at t = {t:.2f} s")
            if res.joint_velocities is None:  # stuck: hold still, the keyframe check decides
                return q.copy()
            # onto the QP's own bounds: its solver tolerance may leave a joint a hair outside,
            # and from there not even v = 0 is feasible
            return np.clip(q + dt * np.asarray(res.joint_velocities).ravel(), lo, hi)

        return step

    def plan(self, grasp_pose: GraspPose, q_start, check: bool = True) -> PickPlan:
        """Plan one pick or raise Unreachable."""
        t_start = time.perf_counter()
        p, arm = self.params, self.arm
        X0 = arm.fk(q_start).GetAsMatrix4()
        gp = choose_flip(grasp_pose, X0)
        flipped = gp is not grasp_pose
        names, times, poses = keyframes(gp, X0, p, self.gripper)
        if check:
            try:
                self.check_reachable(gp, poses[names.index("lifted")])
            except Unreachable:
                # the other closing direction turns the wrist the other way
                gp2 = gp.flipped()
                names, times, poses = keyframes(gp2, X0, p, self.gripper)
                self.check_reachable(gp2, poses[names.index("lifted")])
                gp, flipped = gp2, not flipped
        t_out, q_out, vfrac = self.track(q_start, names, times, poses)
        # Keyframe accuracy check on the tracked path.
        stretch = t_out[-1] / times[-1]
        for name in ("pregrasp", "grasp", "lifted"):
            t_k = times[names.index(name)] * stretch
            j = int(np.argmin(np.abs(t_out - t_k)))
            X = arm.fk(q_out[j])
            e = pose_error(RigidTransform(poses[names.index(name)]), X)
            if np.linalg.norm(e[3:]) > p.position_tol_m or np.linalg.norm(e[:3]) > p.rotation_tol_rad:
                raise Unreachable(f"differential IK misses the {name} keyframe by "
                                  f"{1000 * np.linalg.norm(e[3:]):.1f} mm / "
                                  f"{math.degrees(np.linalg.norm(e[:3])):.1f} deg (joint limits?)")
        kt = {n: float(t * stretch) for n, t in zip(names, times)}
        return PickPlan(t_out, q_out, kt, float(gp.opening_m), p.grip_width_m, gp.X_WG.copy(),
                        poses[names.index("lifted")].copy(),
                        plan_ms=1000.0 * (time.perf_counter() - t_start), flipped=flipped,
                        max_velocity_fraction=vfrac, grasp_pose=gp)


@dataclass
class Attempt:
    index: int
    reason: str
    plan_ms: float


def plan_first_reachable(planner: MotionPlanner, candidates, q_start, max_attempts: int = 25):
    """Plan the first reachable of ``candidates`` = iterable of (key, GraspPose or callable).

    Returns (plan or None, index of the planned candidate or None, attempts). A callable candidate
    is evaluated lazily (e.g. back-projection) and may raise to reject itself.
    """
    attempts: list[Attempt] = []
    for i, (key, gp) in enumerate(candidates):
        if i >= max_attempts:
            break
        t0 = time.perf_counter()
        try:
            if callable(gp):
                gp = gp()
            plan = planner.plan(gp, q_start)
            plan.plan_ms = 1000.0 * (time.perf_counter() - t0)
            return plan, i, attempts
        except Exception as e:  # Unreachable, BackprojectionError, solver trouble
            attempts.append(Attempt(i, f"{type(e).__name__}: {e}", 1000.0 * (time.perf_counter() - t0)))
    return None, None, attempts
