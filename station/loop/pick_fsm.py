"""``PickStateMachine``: capture, detect, plan, pick, check, carry to the bin, release, go home.

A periodic (``period_s``) unrestricted update runs the modes (``PickMode``)::

    idle -> capture -> detect -> pick [approach, close, lift, hold] -> (check) -> transfer ->
    release -> return -> capture ... -> done

``capture`` raises the ``capture_request`` counter; ``detect`` waits for the detection with that
index, then plans the first reachable candidate (planning.pick_planning.plan_pick, from the current
arm command) and plays the ``PickPlan`` out as the ``iiwa.position`` / ``wsg.position`` commands.
With ``place=True`` (clearing a table) it checks the gripper (fingers not closed = something held),
carries it over the bin at the lift's height and lowers it there (joint space, IK), checks the
gripper again, opens, returns home and captures again. A miss or a drop is remembered for the
table (station/loop/grasp_memory.py), so the next capture tries something else first. It ends
(``DoneReason``) when the source finds nothing, nothing is reachable, or a capture still shows
grasps after ``max_picks`` picks. With ``place=False`` (a pick trial) it ends after the hold.
Every pick is logged (``PickRecord``: timings, grasp, plan). All of it is the system's abstract
state (``PickStatus``), in the context.

The FSM uses only what a real cell has: images (through the detector), the arm and gripper states.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from enum import StrEnum

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RotationMatrix
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from planning.backprojection import BackprojectionParams, top_down_rotation
from planning.motion import MotionPlanner
from planning.pick_planning import plan_pick
from station.loop.grasp_memory import FailedGrasp, Failure, RetryRule, order_after_failures
from station.loop.selector import EMPTY_SELECTION, Selection
from station.sim.bin import BinSpec
from station.sim.values import Immutable


class PickMode(StrEnum):
    IDLE = "idle"
    CAPTURE = "capture"
    DETECT = "detect"
    PICK = "pick"
    TRANSFER = "transfer"
    RELEASE = "release"
    RETURN = "return"
    DONE = "done"


class PlanOutcome(StrEnum):
    """What became of one capture: a plan, or why there is none."""

    PLANNED = "planned"
    NO_GRASP = "no_grasp"
    UNREACHABLE = "unreachable"


class DoneReason(StrEnum):
    PICKED = "picked"            # a pick trial's single pick is over
    NO_GRASP = "no_grasp"        # the source found nothing (clearing: the table looks empty)
    UNREACHABLE = "unreachable"
    MAX_PICKS = "max_picks"


@dataclass(frozen=True)
class PickParams:
    place: bool = True                   # True: clear a table (to the bin); False: one pick trial
    max_picks: int = 8
    period_s: float = 0.01               # FSM tick
    table_z: float = 0.0
    held_min_opening_m: float = 0.003    # fingers closed below this = nothing held
    release_s: float = 0.6               # fingers open above the bin
    move_speed_fraction: float = 0.5     # joint-space moves: of the joint speed limits
    transfer_speed_fraction: float = 0.25  # ... while carrying an object to the bin (gentler)
    min_move_s: float = 0.8
    max_attempts: int = 25               # candidates tried by the planner per capture
    # after a miss or a drop, candidates repeating it go last (station/loop/grasp_memory.py)
    retry: RetryRule = RetryRule()


@dataclass(frozen=True, eq=False)
class PickRecord(Immutable):
    index: int
    capture_index: int
    t_capture: float
    n_grasps: int
    candidate_index: int | None = None
    grasp: object = None                 # perception.grasp.Grasp
    plan: object = None                  # planning.motion.PickPlan
    t_start: float | None = None         # sim time the plan starts
    held: bool | None = None             # gripper check after the lift (clear mode)
    held_over_bin: bool | None = None    # gripper check at the end of the carry
    outcome: str = ""                    # a PlanOutcome (judges add their own)
    message: str = ""
    attempts: tuple = ()
    capture_ms: float = 0.0
    detect_ms: float = 0.0
    select_ms: float = 0.0
    plan_ms: float = 0.0
    plan_cpu_ms: float = 0.0
    source_error: str = ""

    @property
    def image_to_plan_ms(self) -> float:
        return self.detect_ms + self.select_ms + self.plan_ms

    def to_dict(self) -> dict:
        return {"index": self.index, "capture_index": self.capture_index, "t_capture": self.t_capture,
                "n_grasps": self.n_grasps, "candidate_index": self.candidate_index,
                "grasp": self.grasp.to_dict() if self.grasp is not None else None,
                "plan": self.plan.to_dict() if self.plan is not None else None,
                "t_start": self.t_start, "held": self.held, "held_over_bin": self.held_over_bin,
                "outcome": self.outcome,
                "message": self.message, "attempts": [asdict(a) for a in self.attempts],
                "timing_ms": {"capture": self.capture_ms, "detect": self.detect_ms,
                              "select": self.select_ms, "plan": self.plan_ms,
                              "plan_cpu": self.plan_cpu_ms,
                              "image_to_plan": self.image_to_plan_ms},
                "source_error": self.source_error}


@dataclass(frozen=True, eq=False)
class PickStatus(Immutable):
    """The FSM's whole state (immutable; each tick that changes something makes a new one)."""

    mode: PickMode = PickMode.IDLE
    t_mode: float = 0.0
    request: int = 0
    iiwa_traj: object = None             # PiecewisePolynomial (7)
    wsg_traj: object = None              # PiecewisePolynomial (1)
    q_end: tuple = ()                    # the arm command at the end of iiwa_traj
    w_end: float = 0.0
    t_end: float = 0.0                   # the current motion's end time
    picks: tuple = ()                    # PickRecord
    done_reason: str = ""                # a DoneReason once done
    failed: tuple = ()                   # FailedGrasp: the table's misses and drops

    @property
    def current(self) -> PickRecord | None:
        return self.picks[-1] if self.picks else None

    def phase(self, t: float) -> str:
        """The mode, with the pick's sub-phase (approach, close, lift, hold) while picking."""
        if self.mode != PickMode.PICK or not self.picks or self.picks[-1].plan is None:
            return self.mode
        r = self.picks[-1]
        kt = r.plan.keyframe_times
        s = t - r.t_start
        for name, key in (("approach", "grasp"), ("close", "closed"), ("lift", "lifted")):
            if s < kt[key]:
                return name
        return "hold"


def _const(v) -> PiecewisePolynomial:
    return PiecewisePolynomial(np.asarray(v, float).reshape(-1, 1))


class PickStateMachine(LeafSystem):
    def __init__(self, planner: MotionPlanner, home_q, home_opening_m: float,
                 params: PickParams = PickParams(), bin_spec: BinSpec | None = None,
                 backprojection_params: BackprojectionParams = BackprojectionParams()):
        super().__init__()
        self.set_name("pick_fsm")
        self.planner = planner
        self.params = params
        self.bin = bin_spec
        self.bp_params = backprojection_params
        self.home_q = np.asarray(home_q, float)
        self.home_opening = float(home_opening_m)
        self._cand = self.DeclareAbstractInputPort("candidates", AbstractValue.Make(EMPTY_SELECTION))
        self._iiwa_state = self.DeclareVectorInputPort("iiwa.state_estimated", 14)
        self._wsg_state = self.DeclareVectorInputPort("wsg.state_measured", 2)
        self.initial_status = PickStatus(iiwa_traj=_const(self.home_q), wsg_traj=_const([self.home_opening]),
                                         q_end=tuple(self.home_q), w_end=self.home_opening)
        self._state = self.DeclareAbstractState(AbstractValue.Make(self.initial_status))
        xa = {self.abstract_state_ticket(self._state), self.time_ticket()}
        self.DeclareVectorOutputPort("iiwa.position", 7, self._calc_q, prerequisites_of_calc=xa)
        self.DeclareVectorOutputPort("wsg.position", 1, self._calc_w, prerequisites_of_calc=xa)
        self.DeclareVectorOutputPort("capture_request", 1, self._calc_request,
                                     prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(self.initial_status),
                                       self._calc_status,
                                       prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclarePeriodicUnrestrictedUpdateEvent(params.period_s, 0.0, self._on_tick)

    # ---- outputs ---------------------------------------------------------------------------------
    def status(self, context) -> PickStatus:
        return context.get_abstract_state(int(self._state)).get_value()

    def _calc_q(self, context, out: BasicVector):
        out.SetFromVector(self.status(context).iiwa_traj.value(context.get_time()).ravel())

    def _calc_w(self, context, out: BasicVector):
        out.SetFromVector(self.status(context).wsg_traj.value(context.get_time()).ravel())

    def _calc_request(self, context, out: BasicVector):
        out.SetFromVector([float(self.status(context).request)])

    def _calc_status(self, context, value):
        value.set_value(self.status(context))

    # ---- control from outside (between AdvanceTo calls) --------------------------------------------
    def start(self, context) -> None:
        """Leave ``idle``: capture at the next tick (call after the scene has settled)."""
        st = self.status(context)
        self._set(context, replace(st, mode=PickMode.CAPTURE, t_mode=context.get_time()))

    def _set(self, context, st: PickStatus) -> None:
        context.get_mutable_abstract_state(int(self._state)).set_value(st)

    # ---- the tick --------------------------------------------------------------------------------
    def _on_tick(self, context, state):
        st = self.status(context)
        t = context.get_time()
        new = self._step(context, st, t)
        if new is st:
            return EventStatus.DidNothing()
        state.get_mutable_abstract_state(int(self._state)).set_value(new)
        return EventStatus.Succeeded()

    def _step(self, context, st: PickStatus, t: float) -> PickStatus:
        p = self.params
        mode = st.mode
        if mode in (PickMode.IDLE, PickMode.DONE):
            return st
        if mode == PickMode.CAPTURE:
            return replace(st, mode=PickMode.DETECT, t_mode=t, request=st.request + 1)
        if mode == PickMode.DETECT:
            sel: Selection = self._cand.Eval(context)
            if sel.detection.index < st.request:
                return st                                  # the detector has not served it yet
            return self._plan(st, sel, t)
        if t < st.t_end - 1e-9:
            return st                                      # a motion is playing
        if mode == PickMode.PICK:
            if not p.place:
                return replace(st, mode=PickMode.DONE, t_mode=t, done_reason=DoneReason.PICKED)
            opening = float(self._wsg_state.Eval(context)[0])
            held = opening > p.held_min_opening_m
            picks = st.picks[:-1] + (replace(st.picks[-1], held=held),)
            st = replace(st, picks=picks)
            if not held:
                st = self._remember(st, Failure.MISSED)
            if held and self.bin is not None:
                q_over, q_bin = self._transfer_q(st.q_end, st.picks[-1].plan)
                return self._move(st, t, PickMode.TRANSFER, q_bin, st.w_end, p.transfer_speed_fraction,
                                  via=(q_over,))
            # nothing held: open and go home, then look again
            return self._move(st, t, PickMode.RETURN, self.home_q, self.home_opening)
        if mode == PickMode.TRANSFER:
            held_over_bin = float(self._wsg_state.Eval(context)[0]) > p.held_min_opening_m
            st = replace(st, picks=st.picks[:-1] + (replace(st.picks[-1], held_over_bin=held_over_bin),))
            if not held_over_bin:
                st = self._remember(st, Failure.DROPPED)
            return self._hold(st, t, PickMode.RELEASE, p.release_s, self.home_opening)
        if mode == PickMode.RELEASE:
            return self._move(st, t, PickMode.RETURN, self.home_q, self.home_opening)
        if mode == PickMode.RETURN:
            return replace(st, mode=PickMode.CAPTURE, t_mode=t)
        raise RuntimeError(f"pick FSM: unknown mode {mode!r}")  # pragma: no cover

    def _plan(self, st: PickStatus, sel: Selection, t: float) -> PickStatus:
        det = sel.detection
        rec = PickRecord(len(st.picks), det.index, det.time_s, len(det.grasps),
                         capture_ms=det.capture_ms, detect_ms=det.detect_ms, select_ms=sel.select_ms,
                         source_error=det.error)
        if not sel.ordered:
            rec = replace(rec, outcome=PlanOutcome.NO_GRASP,
                          message=det.error or "the grasp source returned no grasp")
            return replace(st, mode=PickMode.DONE, t_mode=t, picks=st.picks + (rec,),
                           done_reason=DoneReason.NO_GRASP)
        if sum(1 for r in st.picks if r.plan is not None) >= self.params.max_picks:
            # the budget is spent; the capture above still told whether anything was left
            return replace(st, mode=PickMode.DONE, t_mode=t, done_reason=DoneReason.MAX_PICKS)
        obs = det.observation
        planned = plan_pick(order_after_failures(sel.ordered, st.failed, self.params.retry), obs.depth_m,
                            obs.intrinsics, obs.X_WC, self.planner, st.q_end,
                            table_z=self.params.table_z, backprojection=self.bp_params,
                            max_attempts=self.params.max_attempts)
        rec = replace(rec, plan_ms=planned.plan_ms, plan_cpu_ms=planned.plan_cpu_ms,
                      attempts=tuple(planned.attempts))
        plan = planned.plan
        if plan is None:
            rec = replace(rec, outcome=PlanOutcome.UNREACHABLE, message=planned.failure_message)
            return replace(st, mode=PickMode.DONE, t_mode=t, picks=st.picks + (rec,),
                           done_reason=DoneReason.UNREACHABLE)
        rec = replace(rec, candidate_index=planned.index, grasp=planned.grasp, plan=plan, t_start=t,
                      outcome=PlanOutcome.PLANNED)
        return replace(st, mode=PickMode.PICK, t_mode=t, picks=st.picks + (rec,),
                       iiwa_traj=plan.iiwa_trajectory(t),
                       wsg_traj=plan.wsg_trajectory(t, st.w_end),
                       q_end=tuple(plan.q[-1]), w_end=float(plan.grip_width_m),
                       t_end=t + plan.duration_s)

    def _remember(self, st: PickStatus, failure: Failure) -> PickStatus:
        grasp = st.picks[-1].grasp
        if grasp is None:
            return st
        return replace(st, failed=st.failed + (FailedGrasp(grasp, failure),))

    # ---- motions ---------------------------------------------------------------------------------
    def _transfer_q(self, q_lift, plan) -> tuple[np.ndarray, np.ndarray]:
        """The carry's two stops: over the bin at the lift's height, then down to the release.

        One joint-space move straight to the release height lowered the object on the way: a
        screwdriver that had pivoted in the fingers hung 13 cm below them, caught the bin's near
        wall and fell beside the bin, out of the camera's view (seed 20)."""
        release_z = self._release_z(plan)
        over_z = max(float(plan.X_WG_lift[2, 3]), release_z)
        return self._bin_q(q_lift, plan, over_z), self._bin_q(q_lift, plan, release_z)

    def _release_z(self, plan) -> float:
        """Grasp-frame height above the bin at which the held object's lowest point is where
        ``BinSpec.release_height_m`` puts it: the object hangs its grasp height below the frame."""
        return self.bin.release_height_m(plan.X_WG_grasp[2, 3] - self.params.table_z)

    def _bin_q(self, q_seed, plan, z_m: float) -> np.ndarray:
        """Arm configuration with the grasp frame above the bin at height ``z_m``, pointing down,
        its closing axis the lift's turned with the base (``_carry_axis``; ``plan``: the pick that
        is holding the object)."""
        X = np.eye(4)
        X[:3, :3] = top_down_rotation(self._carry_axis(plan))
        X[:3, 3] = [*self.bin.center_xy, z_m]
        q = self.planner.arm.ik(X, q_seed, position_tol=0.01, rotation_tol=math.radians(10))
        if q is None:
            q = self.planner.arm.ik(X, None, position_tol=0.02, rotation_tol=math.radians(20))
        if q is None:
            raise RuntimeError(f"the bin at {self.bin.center_xy} is out of the arm's reach")
        return q

    def _carry_axis(self, plan) -> np.ndarray:
        """The closing axis above the bin: the lift's, turned about the arm's base by the azimuth
        from the lift to the bin. The wrist then barely turns on the way; a fixed bin orientation
        spun it by up to 207 degrees with the object in the fingers."""
        base = self.planner.arm.p_WBase
        p_lift = plan.X_WG_lift[:3, 3] - base
        turn = (math.atan2(self.bin.center_xy[1] - base[1], self.bin.center_xy[0] - base[0])
                - math.atan2(p_lift[1], p_lift[0]))
        return RotationMatrix.MakeZRotation(turn).matrix() @ plan.X_WG_lift[:3, 0]

    def _move(self, st: PickStatus, t: float, mode: str, q1, w1: float,
              speed_fraction: float | None = None, via: tuple = ()) -> PickStatus:
        """A joint-space move to ``q1``, at rest at each of ``via`` on the way (one cubic per
        segment); the fingers go to ``w1`` in the first 0.3 s."""
        p = self.params
        qs = [np.asarray(q, float) for q in (st.q_end, *via, q1)]
        vmax = self.planner.arm.v_max * (p.move_speed_fraction if speed_fraction is None else speed_fraction)
        times = [t]
        for q0, q in zip(qs, qs[1:]):     # a cubic's peak speed is 1.5 x its mean
            times.append(times[-1] + max(float(np.max(1.5 * np.abs(q - q0) / vmax)), p.min_move_s))
        if len(qs) == 2:     # the single moves as they were (clearing outcomes turn on last bits)
            traj = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
                times, np.column_stack(qs), np.zeros(7), np.zeros(7))
        else:
            traj = PiecewisePolynomial.CubicHermite(times, np.column_stack(qs), np.zeros((7, len(qs))))
        T = times[-1] - t
        wtraj = PiecewisePolynomial.FirstOrderHold([t, t + min(0.3, T)], np.array([[st.w_end, w1]]))
        return replace(st, mode=mode, t_mode=t, iiwa_traj=traj, wsg_traj=wtraj, q_end=tuple(qs[-1]),
                       w_end=float(w1), t_end=t + T)

    def _hold(self, st: PickStatus, t: float, mode: str, duration: float, w1: float) -> PickStatus:
        wtraj = PiecewisePolynomial.FirstOrderHold([t, t + 0.2], np.array([[st.w_end, w1]]))
        return replace(st, mode=mode, t_mode=t, iiwa_traj=_const(st.q_end), wsg_traj=wtraj,
                       w_end=float(w1), t_end=t + duration)
