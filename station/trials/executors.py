"""The two ways a pick trial runs: open loop (trajectory sources) and closed loop (one Simulator).

Both give the trial driver (station/trials/driver.py) the same two calls: ``reset(seed, source,
policy)`` (a fresh context, the object placed by the seed and settled) and ``start_pick(...)``
(look, get grasps from the source, plan, start the motion), which returns a ``StartedPick``. The
driver does the rest the same way for both: ground truth, the "detected" rule, the judge, the
timeout and the clean-up.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from perception.grasp import Grasp
from planning.backprojection import BackprojectionParams
from planning.grasp_source import GraspSource, Observation, needs_ground_truth
from planning.motion import MotionParams, MotionPlanner, PickPlan
from planning.pick_planning import plan_pick
from station.labels.oracle import GroundTruth
from station.loop.environment import ClosedLoopPickEnvironment
from station.loop.pick_fsm import PickMode, PickParams, PlanOutcome
from station.sim import placement
from station.sim.arm import arm_model
from station.sim.builder import Station, build_station
from station.sim.config import TABLE_Z, StationConfig


@dataclass
class StartedPick:
    """What an executor did up to the start of the motion (or why it stopped before)."""

    outcome: PlanOutcome
    n_grasps: int = 0
    message: str = ""
    grasp: Grasp | None = None
    plan: PickPlan | None = None
    candidate_index: int | None = None
    attempts: list = field(default_factory=list)      # dicts of planning.motion.Attempt
    label: np.ndarray | None = None                   # the capture's label image (judging only)
    t_start: float = 0.0                              # sim time the motion starts
    timing: dict = field(default_factory=dict)        # ms: capture, detect, select, plan, ...


class TrialExecutor(Protocol):
    station: Station
    build_s: float

    def reset(self, seed: int, source: GraspSource, policy: str) -> tuple[Simulator, object]:
        ...

    def start_pick(self, simulator: Simulator, context, source: GraspSource, policy: str,
                   truth: GroundTruth, wall_deadline: float) -> StartedPick:
        ...


class OpenLoopExecutor:
    """One station with trajectory sources on the arm and gripper inputs; the trial's code looks,
    plans and loads the trajectories (fresh default context per trial)."""

    def __init__(self, config: StationConfig | None = None, objects=None, meshcat=None,
                 motion_params: MotionParams | None = None,
                 backprojection_params: BackprojectionParams | None = None):
        t0 = time.perf_counter()
        self.config = config or StationConfig()
        self.station = build_station(self.config, objects, meshcat)
        self.home_q = np.asarray(self.config.robot.iiwa_home_q, dtype=float)
        b = DiagramBuilder()
        sd = b.AddSystem(self.station.diagram)
        self._hold_q = PiecewisePolynomial(self.home_q[:, None])
        self._hold_w = PiecewisePolynomial(np.array([[self.config.robot.wsg_home_opening_m]]))
        self.iiwa_source = b.AddSystem(TrajectorySource(self._hold_q))
        self.iiwa_source.set_name("iiwa_plan")
        self.wsg_source = b.AddSystem(TrajectorySource(self._hold_w))
        self.wsg_source.set_name("wsg_plan")
        force = b.AddSystem(ConstantVectorSource([self.config.robot.wsg_force_limit_n]))
        port = self.station.port
        b.Connect(self.iiwa_source.get_output_port(), sd.GetInputPort(port("iiwa.position")))
        b.Connect(self.wsg_source.get_output_port(), sd.GetInputPort(port("wsg.position")))
        b.Connect(force.get_output_port(), sd.GetInputPort(port("wsg.force_limit")))
        self.diagram = b.Build()
        self.planner = MotionPlanner(arm_model(self.config, self.station.X_FG, self.home_q),
                                     motion_params or MotionParams(), self.station.gripper)
        self.backprojection_params = backprojection_params or BackprojectionParams()
        self.meshcat = meshcat
        self.build_s = time.perf_counter() - t0

    def reset(self, seed: int, source: GraspSource | None = None, policy: str | None = None):
        """Fresh context, hold at home, place by ``seed``, settle. Returns (simulator, context)."""
        self.iiwa_source.UpdateTrajectory(self._hold_q)
        self.wsg_source.UpdateTrajectory(self._hold_w)
        scene = placement.start_scene(self.station, self.diagram, self.diagram.CreateDefaultContext(),
                                      seed, realtime_rate=1.0 if self.meshcat is not None else None)
        return scene.simulator, scene.context

    def start_pick(self, simulator, context, source: GraspSource, policy: str,
                   truth: GroundTruth, wall_deadline: float) -> StartedPick:
        tm: dict = {}
        t = time.perf_counter()
        cap = placement.capture(self.station, self.station.diagram.GetMyContextFromRoot(context))
        tm["capture_ms"] = 1000 * (time.perf_counter() - t)
        obs = Observation(cap.rgb, cap.depth_m, cap.intrinsics, cap.X_WC, cap.label,
                          table_z=TABLE_Z, time_s=cap.time_s,
                          ground_truth=truth if needs_ground_truth(source) else None)
        t = time.perf_counter()
        grasps = list(source.grasps(obs))
        tm["detect_ms"] = 1000 * (time.perf_counter() - t)
        if not grasps:
            return StartedPick(PlanOutcome.NO_GRASP, 0, "the source returned no grasp",
                               label=cap.label, timing=tm)
        planned = plan_pick(grasps, cap.depth_m, cap.intrinsics, cap.X_WC, self.planner,
                            self.home_q, table_z=TABLE_Z, policy=policy,
                            backprojection=self.backprojection_params)
        tm["plan_ms"], tm["plan_cpu_ms"] = planned.plan_ms, planned.plan_cpu_ms
        attempts = [asdict(a) for a in planned.attempts]
        if planned.plan is None:
            return StartedPick(PlanOutcome.UNREACHABLE, len(grasps), planned.failure_message,
                               attempts=attempts, label=cap.label, timing=tm)
        t0 = context.get_time()
        self.iiwa_source.UpdateTrajectory(planned.plan.iiwa_trajectory(t0))
        self.wsg_source.UpdateTrajectory(
            planned.plan.wsg_trajectory(t0, self.config.robot.wsg_home_opening_m))
        return StartedPick(PlanOutcome.PLANNED, len(grasps), "", planned.grasp, planned.plan,
                           planned.index, attempts, cap.label, t0, tm)


class ClosedLoopExecutor:
    """The closed-loop diagram with ``place=False``: capture, detection, selection, planning and
    execution all happen inside the Simulator."""

    def __init__(self, config: StationConfig | None = None, objects=None, meshcat=None,
                 motion_params: MotionParams | None = None,
                 backprojection_params: BackprojectionParams | None = None,
                 source="oracle", policy: str = "top1"):
        self.env = ClosedLoopPickEnvironment(
            config, objects, source, policy=policy, params=PickParams(place=False),
            meshcat=meshcat, motion_params=motion_params,
            backprojection_params=backprojection_params,
            realtime_rate=1.0 if meshcat is not None else None)
        self.station = self.env.station
        self.build_s = self.env.build_s

    def reset(self, seed: int, source: GraspSource | None = None, policy: str | None = None):
        simulator, context, _ = self.env.reset(seed, source=source, policy=policy)
        return simulator, context

    def start_pick(self, simulator, context, source: GraspSource, policy: str,
                   truth: GroundTruth, wall_deadline: float) -> StartedPick:
        env = self.env
        if needs_ground_truth(source):
            env.set_ground_truth(context, truth)
        env.start(context)
        st = env.run_until(simulator, lambda s: s.mode in (PickMode.PICK, PickMode.DONE), 1.0,
                           chunk_s=0.01, wall_deadline=wall_deadline)
        rec = st.current
        if rec is None:
            raise RuntimeError(f"the pick FSM did not capture (mode {st.mode})")
        tm = {"capture_ms": rec.capture_ms, "detect_ms": rec.detect_ms,
              "select_ms": rec.select_ms, "plan_ms": rec.plan_ms, "plan_cpu_ms": rec.plan_cpu_ms,
              "image_to_plan_ms": rec.image_to_plan_ms}
        attempts = [asdict(a) for a in rec.attempts]
        last = env.detections(context)
        label = last[-1].observation.label if last and last[-1].observation is not None else None
        if st.mode == PickMode.DONE:
            outcome = (PlanOutcome(rec.outcome) if rec.outcome in
                       (PlanOutcome.NO_GRASP, PlanOutcome.UNREACHABLE) else None)
            if outcome is None:
                raise RuntimeError(f"the pick FSM stopped: {rec.outcome} {rec.message}")
            return StartedPick(outcome, rec.n_grasps, rec.message, attempts=attempts,
                               label=label, timing=tm)
        return StartedPick(PlanOutcome.PLANNED, rec.n_grasps, "", rec.grasp, rec.plan,
                           rec.candidate_index, attempts, label, rec.t_start, tm)
