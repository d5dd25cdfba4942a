"""The planner's arm model for a station: the arm model, base weld, flange and grasp frame the
station's scenario loaded (so the plans follow Drake's iiwa and WSG as well as ours)."""

from __future__ import annotations

import numpy as np

from planning.motion import ArmModel
from station.sim.scenario import configure_parser, model_file, weld_of


def arm_model(station, nominal_q=None) -> ArmModel:
    """An ``ArmModel`` of ``station``'s arm, G placed as the loaded hand places it."""
    config = station.config
    arm, hand = station.arm_name, station.hand_name
    base, mount = weld_of(config.directives, arm), weld_of(config.directives, hand)
    if base is None or base.parent != "world":
        raise ValueError(f"directives: expected an add_weld of world to {arm}::<base frame>")
    nominal = config.robot.iiwa_home_q if nominal_q is None else nominal_q
    X_EG = np.asarray(mount.X_PC) @ station.X_FG
    packages = dict(config.package_paths)
    return ArmModel(X_WBase=base.X_PC, nominal_q=nominal, X_EG=X_EG,
                    arm_url=model_file(config.directives, arm),
                    base_frame=base.child.split("::", 1)[1], ee_frame=mount.parent.split("::", 1)[1],
                    configure_parser=lambda parser: configure_parser(parser, packages))
