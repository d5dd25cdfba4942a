"""Ground-truth state read from the plant: for judges and the oracle only, never for a controller."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from station.sim.builder import Station, StationObject


@dataclass(frozen=True)
class ObjectState:
    """One object now: its pose, its lowest point and its hull points in the grasp frame G."""

    X_WO: np.ndarray
    lowest_z_m: float
    p_G: np.ndarray


def object_state(station: Station, context, obj: StationObject) -> ObjectState:
    """``obj``'s state in the station's context (``context``: the root or the station's own)."""
    plant = station.plant
    pc = station.plant_context(context)
    X_WO = plant.EvalBodyPoseInWorld(pc, obj.body).GetAsMatrix4()
    p_W = obj.points_B @ X_WO[:3, :3].T + X_WO[:3, 3]
    X_WG = station.grasp_frame().CalcPoseInWorld(pc).GetAsMatrix4()
    p_G = (p_W - X_WG[:3, 3]) @ X_WG[:3, :3]
    return ObjectState(X_WO, float(p_W[:, 2].min()), p_G)


def finger_opening(station: Station, context) -> float:
    """Distance between the two fingers (m) from the gripper's joint positions."""
    q = station.plant.GetPositions(station.plant_context(context), station.wsg)
    return float(q[1] - q[0])
