"""``SafetySupervisor``: the only system in hardware mode that sends anything to the robot.

Between the pick state machine and the LCM command messages (station/sim/interface.py):

* no command before robot status: nothing is published until an ``IIWA_STATUS`` has arrived, and
  the first command is the measured position (no jump to wherever the planner thinks the arm is);
  no status within ``first_status_timeout_s``: fault ``NO_STATUS``;
* watchdog: status older than ``status_timeout_s`` (it stopped changing) is fault ``STATUS_LOST``;
* every command moves at most ``velocity_fraction`` of the model's joint speed limits per step
  and stays ``joint_margin_rad`` inside its position limits; a command that would take the grasp
  frame out of the ``workspace_min_m`` .. ``workspace_max_m`` box is refused: fault ``WORKSPACE``;
* after a fault the command holds where it was (the last command, never a new target) and the
  runner exits non-zero with one line; with ``dry_run`` nothing is ever published.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status, lcmt_schunk_wsg_command
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.lcm import _Serializer_

from station.sim.interface import IIWA_COMMAND, WSG_COMMAND
from station.sim.values import Immutable


class Fault(str, Enum):
    NONE = "none"
    NO_STATUS = "no_status"          # no robot status within first_status_timeout_s
    STATUS_LOST = "status_lost"      # status stopped arriving for longer than status_timeout_s
    WORKSPACE = "workspace"          # a command would take the grasp frame out of the box


@dataclass(frozen=True, eq=False)
class SafetyState(Immutable):
    q_cmd: tuple | None = None       # the joint command (None until the first status)
    w_cmd: float = 0.0
    utime: int = 0                   # the last status message's time stamp
    t_status: float = -math.inf      # context time at which it last changed
    fault: Fault = Fault.NONE
    message: str = ""
    sent: int = 0                    # command messages published (pairs, arm + gripper)
    planned: int = 0                 # updates that would have published (dry run included)


class SafetySupervisor(LeafSystem):
    """Inputs ``q_desired`` (7), ``w_desired`` (1), the status and command messages; outputs the
    limited ``iiwa.position`` and ``wsg.position`` that the command senders turn into messages."""

    def __init__(self, arm, hardware, lcm, period_s: float, max_opening_m: float,
                 dry_run: bool = False):
        super().__init__()
        self.set_name("safety_supervisor")
        self.arm, self.hw, self.lcm = arm, hardware, lcm
        self.period_s, self.max_opening_m, self.dry_run = float(period_s), float(max_opening_m), dry_run
        margin = hardware.joint_margin_rad
        self.q_lo, self.q_hi = arm.q_lo + margin, arm.q_hi - margin
        self.step_max = hardware.velocity_fraction * arm.v_max * self.period_s
        self._q_des = self.DeclareVectorInputPort("q_desired", 7)
        self._w_des = self.DeclareVectorInputPort("w_desired", 1)
        # the messages are Drake's C++ ones (its senders and receivers): bytes through their serializers
        self._codec = {t: _Serializer_[t]() for t in (lcmt_iiwa_status, lcmt_iiwa_command,
                                                       lcmt_schunk_wsg_command)}
        self._status = self.DeclareAbstractInputPort(
            "iiwa_status", self._codec[lcmt_iiwa_status].CreateDefaultValue())
        self._iiwa_msg = self.DeclareAbstractInputPort(
            "iiwa_command", self._codec[lcmt_iiwa_command].CreateDefaultValue())
        self._wsg_msg = self.DeclareAbstractInputPort(
            "wsg_command", self._codec[lcmt_schunk_wsg_command].CreateDefaultValue())
        self._state = self.DeclareAbstractState(AbstractValue.Make(SafetyState()))
        state = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort("iiwa.position", 7, self._calc_q, prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("wsg.position", 1, self._calc_w, prerequisites_of_calc=state)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period_s, 0.0, self._update)

    # ---- outputs -------------------------------------------------------------------------------
    def state(self, context) -> SafetyState:
        return context.get_abstract_state(self._state).get_value()

    def _calc_q(self, context, out) -> None:
        q = self.state(context).q_cmd
        out.SetFromVector(np.zeros(7) if q is None else np.asarray(q))

    def _calc_w(self, context, out) -> None:
        out.SetFromVector([self.state(context).w_cmd])

    # ---- the update: watchdog, limits, publish -------------------------------------------------
    def _update(self, context, state) -> None:
        st = self.state(context)
        t = context.get_time()
        status = lcmt_iiwa_status.decode(self._bytes(context, self._status, lcmt_iiwa_status))
        if status.utime != st.utime and status.num_joints == 7:
            st = replace(st, utime=status.utime, t_status=t)
        if st.fault is Fault.NONE:
            st = self._check(st, t, status, self._q_des.Eval(context), float(self._w_des.Eval(context)[0]))
        if self.state(context).q_cmd is not None:     # the messages carry the command held so far
            st = replace(st, planned=st.planned + 1)
            if not self.dry_run:
                self.lcm.Publish(IIWA_COMMAND, self._bytes(context, self._iiwa_msg, lcmt_iiwa_command))
                self.lcm.Publish(WSG_COMMAND, self._bytes(context, self._wsg_msg, lcmt_schunk_wsg_command))
                st = replace(st, sent=st.sent + 1)
        state.get_mutable_abstract_state(self._state).set_value(st)

    def _bytes(self, context, port, kind) -> bytes:
        return self._codec[kind].Serialize(port.EvalAbstract(context))

    def _check(self, st: SafetyState, t: float, status, q_des, w_des: float) -> SafetyState:
        hw = self.hw
        if st.utime == 0:
            if t > hw.first_status_timeout_s:
                return replace(st, fault=Fault.NO_STATUS, message=f"no robot status within "
                               f"{hw.first_status_timeout_s:g} s: nothing was sent")
            return st
        if t - st.t_status > hw.status_timeout_s:
            return replace(st, fault=Fault.STATUS_LOST, message=f"robot status stopped for more than "
                           f"{hw.status_timeout_s:g} s at t = {t:.2f} s: holding, stopped")
        if st.q_cmd is None:                        # the first command: where the arm is
            q = np.asarray(status.joint_position_measured, float)
            return replace(st, q_cmd=tuple(q), w_cmd=float(np.clip(w_des, 0.0, self.max_opening_m)))
        q_now = np.asarray(st.q_cmd)
        q = np.clip(q_now + np.clip(np.asarray(q_des) - q_now, -self.step_max, self.step_max),
                    self.q_lo, self.q_hi)
        p = self.arm.fk(q).translation()
        if np.any(p < hw.workspace_min_m) or np.any(p > hw.workspace_max_m):
            xyz = ", ".join(f"{v:.3f}" for v in p)
            return replace(st, fault=Fault.WORKSPACE, message=f"a command would take the gripper "
                           f"to ({xyz}) m, outside the hardware workspace box: holding, stopped")
        return replace(st, q_cmd=tuple(q), w_cmd=float(np.clip(w_des, -0.1, self.max_opening_m)))
