"""``HardwarePickLoop``: the control side alone, for a real cell: the same detector system, selector,
planner and pick state machine as the simulated closed loop, connected to the robot and camera
through LCM only (station/sim/interface.py), every command through the ``SafetySupervisor``. The
camera's images come over LCM too, unless ``images`` is another system with the same three image
ports (station/sim/realsense.py: a RealSense read in this process).

Diagram::

    LCM images (or images) ──> GraspDetectorSystem ──> GraspSelectorSystem ──> PickStateMachine
    IIWA_STATUS, SCHUNK_WSG_STATUS ───────────────────────────────────┘   │ q, w desired
    IIWA_COMMAND, SCHUNK_WSG_COMMAND <── command senders <── SafetySupervisor

``run`` goes: wait for robot status, bring the arm home at the supervisor's speed limit, one pick,
done. A fault (no status, status lost, a command outside the workspace box) ends it with the
supervisor's one line. ``dry_run`` publishes nothing: it plans the pick and returns the plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from pydrake.manipulation import IiwaDriver, SchunkWsgDriver
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from planning.motion import MotionParams, MotionPlanner, PickPlan
from station.loop.detector_system import GraspDetectorSystem
from station.loop.pick_fsm import PickMode, PickParams, PickStateMachine
from station.loop.safety import Fault, SafetySupervisor
from station.loop.selector import GraspSelectorSystem
from station.sim.arm import arm_model
from station.sim.config import TABLE_Z
from station.sim.gripper_model import hand_grasp_frame
from station.sim.interface import build_hardware_interface

HOME_TOLERANCE_RAD = 0.02


class Outcome(str, Enum):
    PICKED = "picked"            # the pick ran to its end holding something (fingers not closed)
    MISSED = "missed"            # it ran to its end with the fingers closed on nothing
    NO_GRASP = "no_grasp"        # nothing detected or nothing reachable: the arm stayed home
    PLANNED = "planned"          # dry run: the plan, nothing sent
    FAULT = "fault"              # the supervisor stopped it (its message says why)
    TIMEOUT = "timeout"          # ran past max_s


@dataclass(frozen=True)
class HardwareResult:
    outcome: Outcome
    message: str
    plan: PickPlan | None
    commands_sent: int


class HardwarePickLoop:
    """The control diagram on ``lcm`` (a DrakeLcmInterface); ``builder`` to add it to a larger
    diagram (tests: one process with the simulated cell), else its own. ``images``: a system
    (not yet in a diagram) whose ``<camera>.rgb_image``, ``.depth_image`` and ``.label_image``
    outputs the detector reads instead of the LCM images."""

    def __init__(self, config, source, lcm, *, policy: str = "center", dry_run: bool = False,
                 builder: DiagramBuilder | None = None, images=None):
        self.config, self.dry_run = config, dry_run
        arm, hand = config.driven(IiwaDriver), config.driven(SchunkWsgDriver)
        _, X_FG, gripper = hand_grasp_frame(config)
        self.home_q = np.asarray(config.robot.iiwa_home_q, float)
        self.params = PickParams(place=False, table_z=TABLE_Z)      # one pick, then done
        planner = MotionPlanner(arm_model(config, X_FG, self.home_q), MotionParams(), gripper)
        own = builder is None
        b = DiagramBuilder() if own else builder
        hw = b.AddSystem(build_hardware_interface(config, lcm))
        self.detector = b.AddSystem(GraspDetectorSystem(source, config.intrinsics, config.X_WC,
                                                        table_z=TABLE_Z, gripper=gripper))
        selector = b.AddSystem(GraspSelectorSystem(policy, TABLE_Z))
        self.fsm = b.AddSystem(PickStateMachine(planner, self.home_q, config.robot.wsg_home_opening_m,
                                                self.params))
        period = config.model_drivers[arm].lcm_status_period
        self.supervisor = b.AddSystem(SafetySupervisor(planner.arm, config.hardware, lcm, period,
                                                       gripper.max_opening_m, dry_run))
        camera = config.camera.name
        images = hw if images is None else b.AddSystem(images)
        for kind in ("rgb", "depth", "label"):
            b.Connect(images.GetOutputPort(f"{camera}.{kind}_image"), self.detector.GetInputPort(f"{kind}_image"))
        b.Connect(self.detector.get_detection_output_port(), selector.get_input_port(0))
        b.Connect(selector.GetOutputPort("candidates"), self.fsm.GetInputPort("candidates"))
        b.Connect(self.fsm.GetOutputPort("capture_request"), self.detector.get_capture_request_input_port())
        b.Connect(hw.GetOutputPort(f"{arm}.state_estimated"), self.fsm.GetInputPort("iiwa.state_estimated"))
        b.Connect(hw.GetOutputPort(f"{hand}.state_measured"), self.fsm.GetInputPort("wsg.state_measured"))
        b.Connect(self.fsm.GetOutputPort("iiwa.position"), self.supervisor.GetInputPort("q_desired"))
        b.Connect(self.fsm.GetOutputPort("wsg.position"), self.supervisor.GetInputPort("w_desired"))
        b.Connect(self.supervisor.GetOutputPort("iiwa.position"), hw.GetInputPort(f"{arm}.position"))
        b.Connect(self.supervisor.GetOutputPort("wsg.position"), hw.GetInputPort(f"{hand}.position"))
        force = b.AddSystem(ConstantVectorSource([config.robot.wsg_force_limit_n]))
        b.Connect(force.get_output_port(), hw.GetInputPort(f"{hand}.force_limit"))
        b.Connect(hw.GetOutputPort(f"{arm}.status_message"), self.supervisor.GetInputPort("iiwa_status"))
        b.Connect(hw.GetOutputPort(f"{arm}.command_message"), self.supervisor.GetInputPort("iiwa_command"))
        b.Connect(hw.GetOutputPort(f"{hand}.command_message"), self.supervisor.GetInputPort("wsg_command"))
        self.interface = hw
        self.diagram = b.Build() if own else None

    # ---- running -------------------------------------------------------------------------------
    def _safety(self, root):
        return self.supervisor.state(self.supervisor.GetMyContextFromRoot(root))

    def _measured_q(self, root) -> np.ndarray:
        port = self.interface.GetOutputPort(f"{self.config.driven(IiwaDriver)}.position_measured")
        return port.Eval(self.interface.GetMyContextFromRoot(root))

    def _opening(self, root) -> float:
        port = self.interface.GetOutputPort(f"{self.config.driven(SchunkWsgDriver)}.state_measured")
        return float(port.Eval(self.interface.GetMyContextFromRoot(root))[0])

    def run(self, simulator, max_s: float = 120.0, chunk_s: float = 0.05) -> HardwareResult:
        """Advance ``simulator`` (its context the root of a diagram holding this loop) through
        status, homing, one pick; stop at the first fault."""
        root = simulator.get_mutable_context()
        t_stop = root.get_time() + max_s
        started = False
        while root.get_time() < t_stop:
            simulator.AdvanceTo(min(root.get_time() + chunk_s, t_stop))
            safety = self._safety(root)
            if safety.fault is not Fault.NONE:
                return HardwareResult(Outcome.FAULT, safety.message, self._plan(root), safety.sent)
            if safety.q_cmd is None:
                continue                                   # no status yet: nothing sent
            fsm_context = self.fsm.GetMyMutableContextFromRoot(root)
            if not started:
                at_home = np.abs(self._measured_q(root) - self.home_q).max() < HOME_TOLERANCE_RAD
                if at_home or self.dry_run:
                    self.fsm.start(fsm_context)
                    started = True
                continue
            status = self.fsm.status(fsm_context)
            if self.dry_run and self._plan(root) is not None:
                return HardwareResult(Outcome.PLANNED, "planned; dry run: nothing sent",
                                      self._plan(root), safety.sent)
            if status.mode is PickMode.DONE:
                plan = self._plan(root)
                outcome = Outcome.NO_GRASP if plan is None else (
                    Outcome.PICKED if self._opening(root) > self.params.held_min_opening_m else Outcome.MISSED)
                return HardwareResult(outcome, str(status.done_reason), plan, safety.sent)
        return HardwareResult(Outcome.TIMEOUT, f"no end within {max_s:g} s", self._plan(root),
                              self._safety(root).sent)

    def _plan(self, root) -> PickPlan | None:
        picks = self.fsm.status(self.fsm.GetMyContextFromRoot(root)).picks
        return next((r.plan for r in reversed(picks) if r.plan is not None), None)
