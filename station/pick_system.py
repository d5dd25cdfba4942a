"""Closed-loop picking inside one Drake ``Simulator``: camera -> detector -> selector -> pick FSM.

Diagram (``ClosedLoopPickEnvironment``)::

    station ──camera.rgb/depth/label──> GraspDetectorSystem ──detection──> GraspSelectorSystem
       ^  ^                                   ^ capture_request                   │ candidates
       │  └──── wsg.position ─────────┐       │                                   v
       └─────── iiwa.position ────── PickStateMachine <── iiwa.state, wsg.state ──┘

* ``GraspSelectorSystem``: ``detection`` (abstract) -> ``candidates`` (abstract ``Selection``): the
  detection's grasps ordered by the policy (planning.selection.order_candidates: ``top1`` or
  ``center``), cached on its input, i.e. recomputed once per capture.
* ``PickStateMachine``: a periodic (``period_s``) unrestricted update runs the modes

      idle -> capture -> detect -> pick [approach, close, lift, hold] -> (check) -> transfer ->
      release -> return -> capture ... -> done

  ``capture`` raises the ``capture_request`` counter; ``detect`` waits for the detection with that
  index, then back-projects and plans the first reachable candidate (planning.motion:
  ``plan_first_reachable`` from the current arm command) and plays the ``PickPlan`` out as the
  ``iiwa.position`` / ``wsg.position`` commands. With ``place=True`` (clearing a table) it checks the
  gripper (fingers not closed = something held), moves to above the bin in joint space (IK), opens,
  returns home and captures again; it ends when the source finds nothing (``no_grasp``), nothing is
  reachable (``unreachable``) or when a capture still shows grasps after ``max_picks`` picks. With
  ``place=False`` (a pick trial) it ends after the hold (``picked``). Every pick is logged (``PickRecord``: timings, grasp, plan).

The FSM uses only what a real cell has: images (through the detector), the arm and gripper states.
Ground truth is used by the judges (``run_closed_loop_trial`` here, station/clear.py) and by the
oracle source (through the detector system's ``body_poses`` input).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, DiagramBuilder, EventStatus, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from planning.backprojection import BackprojectionParams, backproject_grasp
from planning.motion import ArmModel, MotionParams, MotionPlanner, plan_first_reachable
from planning.selection import order_candidates
from station.detector_system import EMPTY_DETECTION, Detection, GraspDetectorSystem, _Immutable, add_detector

# ---------------------------------------------------------------------- the bin


@dataclass(frozen=True)
class BinSpec:
    """An open box welded on the table, outside the camera's view (drop-off for ``clear``)."""

    center_xy: tuple[float, float] = (0.42, -0.50)
    inner_size_m: tuple[float, float] = (0.20, 0.20)
    wall_height_m: float = 0.07
    wall_thickness_m: float = 0.008
    rgba: tuple[float, float, float, float] = (0.25, 0.35, 0.55, 1.0)
    drop_height_m: float = 0.30      # grasp frame height above the bin when releasing

    def contains(self, p_W, margin_m: float = 0.02) -> bool:
        """Is a world point inside the bin (footprint + margin, below the rim + 5 cm)?"""
        x, y, z = (float(v) for v in p_W)
        hx, hy = self.inner_size_m[0] / 2 + margin_m, self.inner_size_m[1] / 2 + margin_m
        return (abs(x - self.center_xy[0]) <= hx and abs(y - self.center_xy[1]) <= hy
                and z <= self.wall_height_m + 0.05)


def add_bin(plant, spec: BinSpec):
    """Add the bin (floor + four walls, one welded body) to a plant before Finalize."""
    from pydrake.geometry import AddContactMaterial, Box, ProximityProperties
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import SpatialInertia

    inst = plant.AddModelInstance("bin")
    body = plant.AddRigidBody("bin", inst, SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    cx, cy = spec.center_xy
    plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform([cx, cy, 0.0]))
    ix, iy = spec.inner_size_m
    t, h = spec.wall_thickness_m, spec.wall_height_m
    boxes = {"floor": ((ix + 2 * t, iy + 2 * t, t), (0, 0, t / 2)),
             "wall_xp": ((t, iy + 2 * t, h), ((ix + t) / 2, 0, h / 2)),
             "wall_xn": ((t, iy + 2 * t, h), (-(ix + t) / 2, 0, h / 2)),
             "wall_yp": ((ix, t, h), (0, (iy + t) / 2, h / 2)),
             "wall_yn": ((ix, t, h), (0, -(iy + t) / 2, h / 2))}
    props = ProximityProperties()
    AddContactMaterial(dissipation=5.0, friction=CoulombFriction(0.6, 0.6), properties=props)
    for name, (size, p) in boxes.items():
        X = RigidTransform(np.asarray(p, float))
        plant.RegisterVisualGeometry(body, X, Box(*size), f"bin_{name}_visual", np.asarray(spec.rgba))
        plant.RegisterCollisionGeometry(body, X, Box(*size), f"bin_{name}_collision", props)
    return inst


def build_station_with_bin(config=None, objects=None, meshcat=None, bin_spec: BinSpec | None = None):
    from station.builder import build_station

    extra = None if bin_spec is None else (lambda plant, parser: add_bin(plant, bin_spec))
    return build_station(config, objects, meshcat, extra_models=extra)


# ---------------------------------------------------------------------- selection


@dataclass(frozen=True, eq=False)
class Selection(_Immutable):
    detection: Detection = EMPTY_DETECTION
    ordered: tuple = ()          # grasps in the order to try (first = the policy's choice)
    policy: str = "top1"
    select_ms: float = 0.0


EMPTY_SELECTION = Selection()


class GraspSelectorSystem(LeafSystem):
    """``detection`` -> ``candidates``: the policy's ordering, computed once per detection."""

    def __init__(self, policy: str = "center", table_z: float = 0.0, top_n: int = 25):
        super().__init__()
        self.set_name("grasp_selector")
        self.policy = policy
        self.table_z = table_z
        self.top_n = top_n
        self._det = self.DeclareAbstractInputPort("detection", AbstractValue.Make(EMPTY_DETECTION))
        self.DeclareAbstractOutputPort(
            "candidates", lambda: AbstractValue.Make(EMPTY_SELECTION), self._calc,
            prerequisites_of_calc={self._det.ticket()})

    def select(self, det: Detection) -> Selection:
        t = time.perf_counter()
        if not det.grasps or det.observation is None:
            ordered = ()
        else:
            obs = det.observation
            ordered = tuple(order_candidates(list(det.grasps), self.policy, depth_m=obs.depth_m,
                                             intrinsics=obs.intrinsics, X_WC=obs.X_WC,
                                             table_z=self.table_z, top_n=self.top_n))
        return Selection(det, ordered, self.policy, 1000 * (time.perf_counter() - t))

    def _calc(self, context, value):
        value.set_value(self.select(self._det.Eval(context)))


# ---------------------------------------------------------------------- the pick state machine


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
    # after a pick that held nothing, candidates this close to it (centre px, angle deg) go last
    retry_distance_px: float = 12.0
    retry_angle_deg: float = 20.0


@dataclass(frozen=True, eq=False)
class PickRecord(_Immutable):
    index: int
    capture_index: int
    t_capture: float
    n_grasps: int
    candidate_index: int | None = None
    grasp: object = None                 # perception.grasp.Grasp
    plan: object = None                  # planning.motion.PickPlan
    t_start: float | None = None         # sim time the plan starts
    held: bool | None = None             # gripper check after the lift (clear mode)
    outcome: str = ""                    # planned | no_grasp | unreachable | (judges add more)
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
                "t_start": self.t_start, "held": self.held, "outcome": self.outcome,
                "message": self.message, "attempts": [asdict(a) for a in self.attempts],
                "timing_ms": {"capture": self.capture_ms, "detect": self.detect_ms,
                              "select": self.select_ms, "plan": self.plan_ms,
                              "plan_cpu": self.plan_cpu_ms,
                              "image_to_plan": self.image_to_plan_ms},
                "source_error": self.source_error}


@dataclass(frozen=True, eq=False)
class PickStatus(_Immutable):
    """The FSM's whole state (immutable; each tick that changes something makes a new one)."""

    mode: str = "idle"
    t_mode: float = 0.0
    request: int = 0
    iiwa_traj: object = None             # PiecewisePolynomial (7)
    wsg_traj: object = None              # PiecewisePolynomial (1)
    q_end: tuple = ()                    # the arm command at the end of iiwa_traj
    w_end: float = 0.0
    t_end: float = 0.0                   # the current motion's end time
    picks: tuple = ()                    # PickRecord
    done_reason: str = ""
    failed: tuple = ()                   # image grasps that were tried and held nothing

    @property
    def current(self) -> PickRecord | None:
        return self.picks[-1] if self.picks else None

    def phase(self, t: float) -> str:
        """The mode, with the pick's sub-phase (approach, close, lift, hold) while picking."""
        if self.mode != "pick" or not self.picks or self.picks[-1].plan is None:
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
        self._q_bin = None
        self._cand = self.DeclareAbstractInputPort("candidates", AbstractValue.Make(EMPTY_SELECTION))
        self._iiwa_state = self.DeclareVectorInputPort("iiwa.state", 14)
        self._wsg_state = self.DeclareVectorInputPort("wsg.state", 2)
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
        self._set(context, replace(st, mode="capture", t_mode=context.get_time()))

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
        if mode in ("idle", "done"):
            return st
        if mode == "capture":
            return replace(st, mode="detect", t_mode=t, request=st.request + 1)
        if mode == "detect":
            sel: Selection = self._cand.Eval(context)
            if sel.detection.index < st.request:
                return st                                  # the detector has not served it yet
            return self._plan(st, sel, t)
        if t < st.t_end - 1e-9:
            return st                                      # a motion is playing
        if mode == "pick":
            if not p.place:
                return replace(st, mode="done", t_mode=t, done_reason="picked")
            opening = float(self._wsg_state.Eval(context)[0])
            held = opening > p.held_min_opening_m
            picks = st.picks[:-1] + (replace(st.picks[-1], held=held),)
            st = replace(st, picks=picks)
            if not held and st.picks[-1].grasp is not None:
                st = replace(st, failed=st.failed + (st.picks[-1].grasp,))
            if held and self.bin is not None:
                return self._move(st, t, "transfer", self._bin_q(st.q_end), st.w_end,
                                  p.transfer_speed_fraction)
            # nothing held: open and go home, then look again
            return self._move(st, t, "return", self.home_q, self.home_opening)
        if mode == "transfer":
            return self._hold(st, t, "release", p.release_s, self.home_opening)
        if mode == "release":
            return self._move(st, t, "return", self.home_q, self.home_opening)
        if mode == "return":
            return replace(st, mode="capture", t_mode=t)
        raise RuntimeError(f"pick FSM: unknown mode {mode!r}")

    def _plan(self, st: PickStatus, sel: Selection, t: float) -> PickStatus:
        det = sel.detection
        rec = PickRecord(len(st.picks), det.index, det.time_s, len(det.grasps),
                         capture_ms=det.capture_ms, detect_ms=det.detect_ms, select_ms=sel.select_ms,
                         source_error=det.error)
        if not sel.ordered:
            rec = replace(rec, outcome="no_grasp",
                          message=det.error or "the grasp source returned no grasp")
            return replace(st, mode="done", t_mode=t, picks=st.picks + (rec,), done_reason="no_grasp")
        if sum(1 for r in st.picks if r.plan is not None) >= self.params.max_picks:
            # the budget is spent; the capture above still told whether anything was left
            return replace(st, mode="done", t_mode=t, done_reason="max_picks")
        obs = det.observation
        t0 = time.perf_counter()
        c0 = time.process_time()

        def lazy(g):
            return lambda: backproject_grasp(g, obs.depth_m, obs.intrinsics, obs.X_WC,
                                             self.params.table_z, params=self.bp_params)

        q_start = np.asarray(st.q_end, float)
        ordered = self._demote_failed(sel.ordered, st.failed)
        plan, index, attempts = plan_first_reachable(self.planner, [(g, lazy(g)) for g in ordered],
                                                     q_start, self.params.max_attempts)
        plan_ms = 1000 * (time.perf_counter() - t0)
        rec = replace(rec, plan_ms=plan_ms, plan_cpu_ms=1000 * (time.process_time() - c0),
                      attempts=tuple(attempts))
        if plan is None:
            rec = replace(rec, outcome="unreachable",
                          message=attempts[0].reason if attempts else "no candidate")
            return replace(st, mode="done", t_mode=t, picks=st.picks + (rec,), done_reason="unreachable")
        rec = replace(rec, candidate_index=index, grasp=ordered[index], plan=plan, t_start=t,
                      outcome="planned")
        return replace(st, mode="pick", t_mode=t, picks=st.picks + (rec,),
                       iiwa_traj=plan.iiwa_trajectory(t),
                       wsg_traj=plan.wsg_trajectory(t, st.w_end),
                       q_end=tuple(plan.q[-1]), w_end=float(plan.grip_width_m),
                       t_end=t + plan.duration_s)

    def _demote_failed(self, ordered, failed) -> list:
        """A real cell's retry rule: do not repeat a grasp that just came up empty."""
        if not failed:
            return list(ordered)
        from perception.grasp import angle_difference_deg

        p = self.params

        def near(g):
            return any(np.hypot(g.center_px[0] - f.center_px[0], g.center_px[1] - f.center_px[1])
                       < p.retry_distance_px and angle_difference_deg(g.angle_deg, f.angle_deg)
                       < p.retry_angle_deg for f in failed)

        flags = [near(g) for g in ordered]
        return [g for g, f in zip(ordered, flags) if not f] + [g for g, f in zip(ordered, flags) if f]

    # ---- motions ---------------------------------------------------------------------------------
    def _bin_q(self, q_seed) -> np.ndarray:
        """Arm configuration with the grasp frame above the bin, pointing down."""
        from planning.backprojection import top_down_rotation

        X = np.eye(4)
        X[:3, :3] = top_down_rotation(np.array([1.0, 0.0, 0.0]))
        X[:3, 3] = [*self.bin.center_xy, self.bin.drop_height_m]
        q = self.planner.arm.ik(X, q_seed, position_tol=0.01, rotation_tol=math.radians(10))
        if q is None:
            q = self.planner.arm.ik(X, None, position_tol=0.02, rotation_tol=math.radians(20))
        if q is None:
            raise RuntimeError(f"the bin at {self.bin.center_xy} is out of the arm's reach")
        return q

    def _move(self, st: PickStatus, t: float, mode: str, q1, w1: float,
              speed_fraction: float | None = None) -> PickStatus:
        p = self.params
        q0 = np.asarray(st.q_end, float)
        q1 = np.asarray(q1, float)
        vmax = self.planner.arm.v_max * (p.move_speed_fraction if speed_fraction is None else speed_fraction)
        T = max(float(np.max(1.5 * np.abs(q1 - q0) / vmax)), p.min_move_s)  # cubic peak = 1.5 x mean
        traj = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            [t, t + T], np.column_stack([q0, q1]), np.zeros(7), np.zeros(7))
        w0 = st.w_end
        wtraj = PiecewisePolynomial.FirstOrderHold([t, t + min(0.3, T)], np.array([[w0, w1]]))
        return replace(st, mode=mode, t_mode=t, iiwa_traj=traj, wsg_traj=wtraj, q_end=tuple(q1),
                       w_end=float(w1), t_end=t + T)

    def _hold(self, st: PickStatus, t: float, mode: str, duration: float, w1: float) -> PickStatus:
        wtraj = PiecewisePolynomial.FirstOrderHold([t, t + 0.2], np.array([[st.w_end, w1]]))
        return replace(st, mode=mode, t_mode=t, iiwa_traj=_const(st.q_end), wsg_traj=wtraj,
                       w_end=float(w1), t_end=t + duration)


# ---------------------------------------------------------------------- the environment


class ClosedLoopPickEnvironment:
    """Station (+ bin) + detector system + selector + pick FSM in one diagram.

    ``source``: a GraspSource, a registered source name, or a ``perception.detector.Detector``.
    Reused across trials / clearings: every ``reset(seed)`` starts from a fresh default context.
    """

    def __init__(self, config=None, objects=None, source="oracle", *, policy: str = "center",
                 params: PickParams | None = None, bin_spec: BinSpec | None = None,
                 meshcat=None, motion_params: MotionParams | None = None,
                 backprojection_params: BackprojectionParams | None = None,
                 realtime_rate: float | None = None, source_options: dict | None = None):
        from pydrake.systems.primitives import ConstantVectorSource

        from station.config import StationConfig

        t0 = time.perf_counter()
        self.config = config or StationConfig()
        self.params = params or PickParams(place=bin_spec is not None)
        self.bin = bin_spec
        self.station = build_station_with_bin(self.config, objects, meshcat, bin_spec)
        self.home_q = np.asarray(self.config.iiwa_home_q, float)
        self.meshcat = meshcat
        self.realtime_rate = realtime_rate
        if isinstance(source, str):
            from planning.grasp_source import make_source

            if source == "detector":
                import station.detector_source  # noqa: F401 - registers the source
            self.source_name = source
            source = make_source(source, seed=self.config.seed, **(source_options or {}))
        self.planner = MotionPlanner(ArmModel(nominal_q=self.home_q), motion_params or MotionParams())
        self.backprojection_params = backprojection_params or BackprojectionParams()

        b = DiagramBuilder()
        sd = b.AddSystem(self.station.diagram)
        cx, cy = self.config.workspace_center
        half = self.config.workspace_size_m / 2 + 0.15
        self.detector = add_detector(b, sd, self.station, source, table_z=self.params.table_z,
                                     table_region=(cx - half, cx + half, cy - half, cy + half))
        self.source_name = getattr(self, "source_name", getattr(self.detector.source, "name", "source"))
        self.selector = b.AddSystem(GraspSelectorSystem(policy, self.params.table_z))
        self.fsm = b.AddSystem(PickStateMachine(self.planner, self.home_q, self.config.wsg_home_opening_m,
                                                self.params, bin_spec, self.backprojection_params))
        force = b.AddSystem(ConstantVectorSource([self.config.wsg_force_limit_n]))
        b.Connect(self.detector.get_detection_output_port(), self.selector.get_input_port(0))
        b.Connect(self.selector.GetOutputPort("candidates"), self.fsm.GetInputPort("candidates"))
        b.Connect(self.fsm.GetOutputPort("capture_request"), self.detector.get_capture_request_input_port())
        b.Connect(sd.GetOutputPort("iiwa.state"), self.fsm.GetInputPort("iiwa.state"))
        b.Connect(sd.GetOutputPort("wsg.state"), self.fsm.GetInputPort("wsg.state"))
        b.Connect(self.fsm.GetOutputPort("iiwa.position"), sd.GetInputPort("iiwa.position"))
        b.Connect(self.fsm.GetOutputPort("wsg.position"), sd.GetInputPort("wsg.position"))
        b.Connect(force.get_output_port(), sd.GetInputPort("wsg.force_limit"))
        self.diagram = b.Build()
        self.diagram.set_name("closed_loop_pick")
        self.build_s = time.perf_counter() - t0

    # ---- sources / policy can be swapped between runs (configuration, not state) -----------------
    def set_source(self, source, name: str | None = None) -> None:
        from station.detector_system import as_grasp_source

        self.detector.source = as_grasp_source(source)
        self.source_name = name or getattr(self.detector.source, "name", "source")
        # the oracle needs the scene from the body poses; other sources must not get it
        self.detector.provide_scene = getattr(self.detector.source, "name", "") == "oracle"

    @property
    def policy(self) -> str:
        return self.selector.policy

    @policy.setter
    def policy(self, value: str) -> None:
        self.selector.policy = value

    # ---- contexts --------------------------------------------------------------------------------
    def station_context(self, root):
        return self.station.diagram.GetMyContextFromRoot(root)

    def reset(self, seed: int, settle: bool = True, poses: dict | None = None):
        """Fresh context, arm at home, objects placed by ``seed`` (or ``poses``), settled.
        Returns (simulator, root context, settle report)."""
        from pydrake.systems.analysis import Simulator

        from station import placement

        self.detector.history.clear()
        context = self.diagram.CreateDefaultContext()
        poses = placement.sample_placement(self.station, seed) if poses is None else poses
        placement.set_object_poses(self.station, context, poses)
        simulator = Simulator(self.diagram, context)
        if self.realtime_rate:
            simulator.set_target_realtime_rate(self.realtime_rate)
        simulator.Initialize()
        report = placement.settle(self.station, simulator) if settle else None
        return simulator, context, report

    def status(self, context) -> PickStatus:
        return self.fsm.status(self.fsm.GetMyContextFromRoot(context))

    def start(self, context) -> None:
        self.fsm.start(self.fsm.GetMyMutableContextFromRoot(context))

    def run_until(self, simulator, predicate, max_sim_s: float, chunk_s: float = 0.05,
                  wall_deadline: float | None = None) -> PickStatus:
        """Advance in chunks until ``predicate(status)`` or ``max_sim_s`` more simulated seconds."""
        ctx = simulator.get_mutable_context()
        t_stop = ctx.get_time() + max_sim_s
        st = self.status(ctx)
        while not predicate(st) and ctx.get_time() < t_stop - 1e-9:
            simulator.AdvanceTo(min(ctx.get_time() + chunk_s, t_stop))
            st = self.status(ctx)
            if wall_deadline is not None and time.perf_counter() > wall_deadline:
                raise TimeoutError("ran past the wall-clock limit")
        return st

    # ---- ground truth (judges only) ----------------------------------------------------------------
    def object_state(self, context, obj):
        from station.trials import PickEnvironment

        return PickEnvironment.object_state(self, context, obj)

    def finger_opening(self, context) -> float:
        q = self.station.plant.GetPositions(self.station.plant_context(context), self.station.wsg)
        return float(q[1] - q[0])

    def object_position(self, context, obj) -> np.ndarray:
        pc = self.station.plant_context(context)
        return self.station.plant.EvalBodyPoseInWorld(pc, obj.body).translation().copy()


# ---------------------------------------------------------------------- one closed-loop pick trial


def run_closed_loop_trial(env: ClosedLoopPickEnvironment, obj_index: int = 0, trial: int = 0,
                          seed: int = 0, policy: str | None = None, source=None,
                          source_name: str | None = None, wall_limit_s: float = 120.0,
                          label_params=None, placement_seed: int | None = None):
    """The trial of station.trials.run_trial, but executed by the diagram's own systems.

    Same seeds, judge and ``TrialResult`` as the open-loop harness (one object alone on the table
    in ``env``); the capture, detection, selection, planning and execution all happen inside the
    Simulator. ``timing`` adds ``select_ms`` and ``image_to_plan_ms`` (detect + select + plan).
    ``placement_seed`` replays a recorded trial (its ``seed`` field) instead of deriving the seed.
    """
    from perception.grasp import is_correct
    from planning.gripper import WSG50
    from station.oracle import label_scene
    from station.trials import TABLE_Z, TrialResult, judge_pick, record_failure, trial_seed

    if source is not None:
        env.set_source(source, source_name)
    if policy is not None:
        env.policy = policy
    name = source_name or env.source_name
    obj = env.station.objects[obj_index]
    ts = trial_seed(seed, obj.object_id, trial) if placement_seed is None else int(placement_seed)
    res = TrialResult(obj.name, obj.object_id, trial, ts, env.policy, name)
    tm = res.timing
    w_start = time.perf_counter()
    c_start = time.process_time()
    deadline = w_start + wall_limit_s
    context = None
    sim_t0 = 0.0
    try:
        t = time.perf_counter()
        simulator, context, _report = env.reset(ts)
        tm["settle_ms"] = 1000 * (time.perf_counter() - t)
        # ground truth for the judge ("detected") and, for the oracle only, the source
        from station.placement import object_poses

        poses = object_poses(env.station, context)
        scene = [(o.spec, poses[o.object_id]) for o in env.station.objects]
        t = time.perf_counter()
        labels = label_scene(scene, env.station.intrinsics, env.station.X_WC, WSG50, ts, TABLE_Z,
                             label_params)
        tm["label_ms"] = 1000 * (time.perf_counter() - t)
        truths = {ol.object_id: ol.positives for ol in labels.objects}
        env.detector.extra = ({"scene": scene, "labels": labels, "seed": ts}
                              if name == "oracle" else {})
        env.start(context)
        st = env.run_until(simulator, lambda s: s.mode in ("pick", "done"), 1.0, chunk_s=0.01,
                           wall_deadline=deadline)
        rec = st.current
        if rec is None:
            raise RuntimeError(f"the pick FSM did not capture (mode {st.mode})")
        tm["capture_ms"] = rec.capture_ms
        tm["detect_ms"] = rec.detect_ms
        tm["select_ms"] = rec.select_ms
        tm["plan_ms"] = rec.plan_ms
        tm["plan_cpu_ms"] = rec.plan_cpu_ms
        tm["image_to_plan_ms"] = rec.image_to_plan_ms
        res.n_grasps = rec.n_grasps
        res.attempts = [asdict(a) for a in rec.attempts]
        if st.mode == "done":
            res.reason = rec.outcome if rec.outcome in ("no_grasp", "unreachable") else "error"
            res.message = rec.message
            if rec.outcome == "no_grasp":
                n_truth = sum(len(v) for v in truths.values())
                res.message = f"{rec.message} (ground truth has {n_truth})"
            return res
        plan, g = rec.plan, rec.grasp
        tm["plan_committed_ms"] = plan.plan_ms
        res.candidate_index = rec.candidate_index
        res.grasp = g.to_dict()
        res.plan = plan.to_dict()
        res.grasp_pose = plan.grasp_pose.to_dict() if plan.grasp_pose is not None else None
        cap_label = None
        det = env.detector.history[-1] if env.detector.history else None
        if det is not None and det.observation is not None:
            cap_label = det.observation.label
        u, v = (int(round(c)) for c in g.center_px)
        oid = 0
        if cap_label is not None and 0 <= v < cap_label.shape[0] and 0 <= u < cap_label.shape[1]:
            oid = int(cap_label[v, u])
        truth = truths.get(oid) or truths.get(obj.object_id, [])
        res.detected = any(is_correct(g, tr) for tr in truth)

        # ---- the FSM plays the plan; the judge looks at the keyframes
        sim_t0 = rec.t_start

        def advance(t_rel):
            simulator.AdvanceTo(sim_t0 + t_rel)
            if time.perf_counter() > deadline:
                raise TimeoutError(f"trial ran past {wall_limit_s:.0f} s wall time")

        judge_pick(env, context, obj, plan, advance, res)
        return res
    except Exception as e:  # noqa: BLE001 - one bad trial must not end the run
        record_failure(res, e)
        return res
    finally:
        env.detector.extra = {}
        tm["wall_s"] = time.perf_counter() - w_start
        tm["cpu_s"] = time.process_time() - c_start
        tm["sim_s"] = context.get_time() if context is not None else 0.0
        tm["motion_sim_s"] = (context.get_time() - sim_t0) if (context is not None and sim_t0) else 0.0


# ---------------------------------------------------------------------- hooks for station/trials.py


class ClosedLoopTrialEnvironment(ClosedLoopPickEnvironment):
    """A drop-in for ``station.trials.PickEnvironment`` (same constructor arguments) whose trials
    run in closed loop: use it with ``run_trial_closed_loop`` (``run_trial``'s signature)."""

    def __init__(self, config=None, objects=None, meshcat=None, motion_params=None,
                 backprojection_params=None, source="oracle", policy: str = "top1"):
        super().__init__(config, objects, source, policy=policy, params=PickParams(place=False),
                         meshcat=meshcat, motion_params=motion_params,
                         backprojection_params=backprojection_params,
                         realtime_rate=1.0 if meshcat is not None else None)


def run_trial_closed_loop(env: ClosedLoopPickEnvironment, source, obj_index: int, trial: int,
                          seed: int, policy: str = "top1", source_name: str = "oracle",
                          wall_limit_s: float = 120.0, label_params=None):
    """``station.trials.run_trial``'s signature, executed by the closed-loop diagram."""
    return run_closed_loop_trial(env, obj_index, trial, seed, policy, source, source_name,
                                 wall_limit_s, label_params)


def source_comparison(results: list[dict]) -> list[dict]:
    """One table for several grasp sources run on the same seeds: a row per object, a
    ``<source> <policy> detected % / physical %`` column pair per (source, policy), an average row."""
    keys = list(dict.fromkeys((r["source"], r["policy"]) for r in results))
    names = list(dict.fromkeys(r["object_name"] for r in results))
    rows = []
    for name in names + [None]:
        row = {"object": "average" if name is None else name.split("/")[-1]}
        for src, pol in keys:
            rs = [r for r in results if r["source"] == src and r["policy"] == pol
                  and (name is None or r["object_name"] == name)]
            n = len(rs)
            row[f"{src} {pol} det %"] = 100.0 * sum(bool(r["detected"]) for r in rs) / n if n else None
            row[f"{src} {pol} phys %"] = 100.0 * sum(bool(r["success"]) for r in rs) / n if n else None
        rows.append(row)
    return rows


def timing_by_source(results: list[dict]) -> list[dict]:
    """Median detect / select / plan / image-to-plan ms and trial wall / sim s, per source."""
    import statistics

    def med(xs):
        xs = [x for x in xs if x is not None]
        return float(statistics.median(xs)) if xs else None

    out = []
    for src in dict.fromkeys(r["source"] for r in results):
        tm = [r["timing"] for r in results if r["source"] == src]
        out.append({"source": src, "detect_ms": med(t.get("detect_ms") for t in tm),
                    "select_ms": med(t.get("select_ms") for t in tm),
                    "plan_ms": med(t.get("plan_ms") for t in tm),
                    "image_to_plan_ms": med(t.get("image_to_plan_ms") for t in tm),
                    "trial_wall_s": med(t.get("wall_s") for t in tm),
                    "trial_sim_s": med(t.get("sim_s") for t in tm)})
    return out
