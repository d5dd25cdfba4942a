"""``ClosedLoopPickEnvironment``: station (+ bin) + detector + selector + pick FSM in one diagram.

Diagram::

    station ──camera.rgb/depth/label──> GraspDetectorSystem ──detection──> GraspSelectorSystem
       ^  ^                                   ^ capture_request                   │ candidates
       │  └──── wsg.position ─────────┐       │                                   v
       └─────── iiwa.position ────── PickStateMachine <── iiwa.state_estimated, wsg.state_measured

One ``Simulator`` runs a whole pick (or a whole table clearing). The grasp source and the selection
policy are parameters of their systems' contexts: ``reset(seed, source=..., policy=...)`` makes a
fresh context with them, so one diagram serves every source and policy of a run.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from planning.backprojection import BackprojectionParams
from planning.motion import MotionParams, MotionPlanner
from station.labels.oracle import GroundTruth
from station.loop.detector_system import add_detector
from station.loop.pick_fsm import PickParams, PickStateMachine, PickStatus
from station.loop.selector import GraspSelectorSystem
from station.loop.sources import make_source
from station.sim import placement
from station.sim.arm import arm_model
from station.sim.bin import BinSpec, build_station_with_bin
from station.sim.config import StationConfig


def resolve_source(source: Any, seed: int = 0, options: dict | None = None):
    """A GraspSource (or Detector) as is; a name (station/loop/sources.py) built with ``seed``."""
    if isinstance(source, str):
        return make_source(source, seed=seed, **(options or {}))
    return source


class ClosedLoopPickEnvironment:
    """The closed-loop diagram, reused across trials / clearings (fresh context per ``reset``).

    ``source``: a GraspSource, a source name (station/loop/sources.py), or a
    ``perception.detector.Detector``: the default of every fresh context.
    """

    def __init__(self, config: StationConfig | None = None, objects=None, source="oracle", *,
                 policy: str = "center", params: PickParams | None = None,
                 bin_spec: BinSpec | None = None, meshcat=None,
                 motion_params: MotionParams | None = None,
                 backprojection_params: BackprojectionParams | None = None,
                 realtime_rate: float | None = None, source_options: dict | None = None):
        t0 = time.perf_counter()
        self.config = config or StationConfig()
        self.params = params or PickParams(place=bin_spec is not None)
        self.bin = bin_spec
        self.station = build_station_with_bin(self.config, objects, meshcat, bin_spec)
        self.home_q = np.asarray(self.config.robot.iiwa_home_q, float)
        self.meshcat = meshcat
        self.realtime_rate = realtime_rate
        source = resolve_source(source, self.config.scene.seed, source_options)
        self.planner = MotionPlanner(arm_model(self.config, self.station.X_FG, self.home_q),
                                     motion_params or MotionParams(), self.station.gripper)
        self.backprojection_params = backprojection_params or BackprojectionParams()

        b = DiagramBuilder()
        sd = b.AddSystem(self.station.diagram)
        cx, cy = self.config.scene.workspace_center
        half = self.config.scene.workspace_size_m / 2 + 0.15
        self.detector = add_detector(b, sd, self.station, source, table_z=self.params.table_z,
                                     table_region=(cx - half, cx + half, cy - half, cy + half))
        self.selector = b.AddSystem(GraspSelectorSystem(policy, self.params.table_z))
        self.fsm = b.AddSystem(PickStateMachine(self.planner, self.home_q,
                                                self.config.robot.wsg_home_opening_m, self.params,
                                                bin_spec, self.backprojection_params))
        force = b.AddSystem(ConstantVectorSource([self.config.robot.wsg_force_limit_n]))
        b.Connect(self.detector.get_detection_output_port(), self.selector.get_input_port(0))
        b.Connect(self.selector.GetOutputPort("candidates"), self.fsm.GetInputPort("candidates"))
        b.Connect(self.fsm.GetOutputPort("capture_request"),
                  self.detector.get_capture_request_input_port())
        port = self.station.port
        b.Connect(sd.GetOutputPort(port("iiwa.state_estimated")), self.fsm.GetInputPort("iiwa.state_estimated"))
        b.Connect(sd.GetOutputPort(port("wsg.state_measured")), self.fsm.GetInputPort("wsg.state_measured"))
        b.Connect(self.fsm.GetOutputPort("iiwa.position"), sd.GetInputPort(port("iiwa.position")))
        b.Connect(self.fsm.GetOutputPort("wsg.position"), sd.GetInputPort(port("wsg.position")))
        b.Connect(force.get_output_port(), sd.GetInputPort(port("wsg.force_limit")))
        self.diagram = b.Build()
        self.diagram.set_name("closed_loop_pick")
        # One frame drawn now, of a default context. In this diagram the render engine's first
        # frame differs from all later ones on a few edge pixels (6 px of the household scissors
        # in pick seed 0, trial 1), enough to flip a near-tie grasp to another angle class. So
        # a trial's result depended on whether it was the first its process ran: with two
        # workers 2 of 600 detector grasps changed between runs of one command. After this frame
        # every capture of a state is the same.
        placement.capture(self.station, self.station.diagram.GetMyContextFromRoot(
            self.diagram.CreateDefaultContext()))
        self.build_s = time.perf_counter() - t0

    # ---- contexts --------------------------------------------------------------------------------
    def reset(self, seed: int, settle: bool = True, poses: dict | None = None, *, source=None,
              policy: str | None = None, ground_truth: GroundTruth | None = None):
        """Fresh context, arm at home, objects placed by ``seed`` (or ``poses``), settled; the
        source / policy / ground truth of this run set in it. Returns (simulator, root context,
        settle report)."""
        context = self.diagram.CreateDefaultContext()
        if source is not None:
            self.set_source(context, source)
        if policy is not None:
            self.set_policy(context, policy)
        if ground_truth is not None:
            self.set_ground_truth(context, ground_truth)
        scene = placement.start_scene(self.station, self.diagram, context, seed, self.realtime_rate,
                                      poses=poses, settle_scene=settle)
        return scene.simulator, context, scene.report

    def _sub(self, system, root):
        return system.GetMyMutableContextFromRoot(root)

    def source(self, root):
        return self.detector.source(self._sub(self.detector, root))

    def source_name(self, root) -> str:
        src = self.source(root)
        return getattr(src, "name", type(src).__name__)

    def set_source(self, root, source) -> None:
        self.detector.set_source(self._sub(self.detector, root),
                                 resolve_source(source, self.config.scene.seed))

    def policy(self, root) -> str:
        return self.selector.policy(self._sub(self.selector, root))

    def set_policy(self, root, policy: str) -> None:
        self.selector.set_policy(self._sub(self.selector, root), policy)

    def set_ground_truth(self, root, truth: GroundTruth) -> None:
        """What the oracle is given in this context (else the objects on the table, live)."""
        self.detector.get_ground_truth_input_port().FixValue(self._sub(self.detector, root), truth)

    def detections(self, root) -> tuple:
        return self.detector.history(self._sub(self.detector, root))

    def status(self, root) -> PickStatus:
        return self.fsm.status(self._sub(self.fsm, root))

    def start(self, root) -> None:
        self.fsm.start(self._sub(self.fsm, root))

    def run_until(self, simulator, predicate: Callable[[PickStatus], bool], max_sim_s: float,
                  chunk_s: float = 0.05, wall_deadline: float | None = None) -> PickStatus:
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
