"""Plan one pick from ranked image grasps: order, back-project, check IK, plan (open and closed loop).

The one place where image grasps become a motion: the open-loop trial executor and the closed-loop
pick state machine both call ``plan_pick``. Candidates are back-projected lazily (only as far down
the list as the planner has to go, each once) and the first one the arm can reach is planned. When
none can be reached from straight above (an object near the arm's base or at the far edge), the
candidates are tried again with the approach tilted towards the base, then away from it
(planning/approach_tilt.py), so that a reachable top-down grasp anywhere in the list still comes
first.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np

from perception.camera import CameraIntrinsics
from perception.grasp import Grasp
from planning.approach_tilt import tilt_towards_base
from planning.backprojection import BackprojectionParams, backproject_grasp
from planning.motion import Attempt, MotionPlanner, PickPlan, plan_first_reachable
from planning.selection import order_candidates


@dataclass
class PlannedPick:
    """The outcome of ``plan_pick``: the plan (None if no candidate was reachable) and its grasp."""

    ordered: list[Grasp]                      # candidates in the order they were tried
    plan: PickPlan | None = None
    index: int | None = None                  # index into ``ordered`` of the planned grasp
    attempts: list[Attempt] = field(default_factory=list)   # the candidates rejected before it
    plan_ms: float = 0.0                      # wall time of ordering + back-projection + planning
    plan_cpu_ms: float = 0.0

    @property
    def grasp(self) -> Grasp | None:
        return None if self.index is None else self.ordered[self.index]

    @property
    def failure_message(self) -> str:
        return self.attempts[0].reason if self.attempts else "no candidate"


def plan_pick(candidates: list[Grasp], depth_m: np.ndarray, intrinsics: CameraIntrinsics, X_WC,
              planner: MotionPlanner, q_start, *, table_z: float = 0.0, policy: str | None = None,
              backprojection: BackprojectionParams | None = None,
              max_attempts: int = 25) -> PlannedPick:
    """Plan the first reachable grasp of ``candidates``.

    ``policy`` ("top1" or "center") orders the candidates first; ``None`` keeps the given order
    (the closed loop orders them in its selector system). The timing covers the whole step.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    params = backprojection or BackprojectionParams()
    ordered = list(candidates) if policy is None else order_candidates(
        candidates, policy, depth_m=depth_m, intrinsics=intrinsics, X_WC=X_WC, table_z=table_z)

    @functools.cache              # the tilted passes reuse the top-down pass's back-projections
    def pose(i: int):
        return backproject_grasp(ordered[i], depth_m, intrinsics, X_WC, table_z, planner.gripper,
                                 params=params)

    def tilted(i: int, tilt_rad: float):
        return lambda: tilt_towards_base(pose(i), planner.arm.p_WBase, tilt_rad, planner.gripper,
                                         params.tip_clearance_m)

    q0 = np.asarray(q_start, float)
    plan, index, attempts = plan_first_reachable(
        planner, [(g, functools.partial(pose, i)) for i, g in enumerate(ordered)], q0, max_attempts)
    for tilt_rad in planner.params.reach_tilts_rad if plan is None else ():
        plan, index, more = plan_first_reachable(
            planner, [(g, tilted(i, tilt_rad)) for i, g in enumerate(ordered)], q0, max_attempts)
        attempts += more
        if plan is not None:
            break
    return PlannedPick(ordered, plan, index, attempts, 1000 * (time.perf_counter() - t0),
                       1000 * (time.process_time() - c0))
