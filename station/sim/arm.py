"""The planner's arm model for a scenario: the arm model, base weld, flange and grasp frame the
scenario loads (so the plans follow Drake's iiwa and WSG as well as ours)."""

from __future__ import annotations

import numpy as np
from pydrake.manipulation import IiwaDriver, SchunkWsgDriver

from planning.motion import ArmModel
from station.sim.scenario import configure_parser, model_file, weld_of


def arm_model(config, X_FG, nominal_q=None) -> ArmModel:
    """An ``ArmModel`` of ``config``'s arm, its grasp frame at ``X_FG`` in the hand's weld frame F
    (station/sim/gripper_model.py; a built station has it as ``Station.X_FG``)."""
    arm, hand = config.driven(IiwaDriver), config.driven(SchunkWsgDriver)
    base, mount = weld_of(config.directives, arm), weld_of(config.directives, hand)
    if base is None or base.parent != "world":
        raise ValueError(f"directives: expected an add_weld of world to {arm}::<base frame>")
    nominal = config.robot.iiwa_home_q if nominal_q is None else nominal_q
    packages = dict(config.package_paths)
    return ArmModel(X_WBase=base.X_PC, nominal_q=nominal, X_EG=np.asarray(mount.X_PC) @ X_FG,
                    arm_url=model_file(config.directives, arm),
                    base_frame=base.child.split("::", 1)[1], ee_frame=mount.parent.split("::", 1)[1],
                    configure_parser=lambda parser: configure_parser(parser, packages))
