"""The scenario's ``model_drivers`` applied to the simulated plant, one of two ways (``DriverMode``).

``PORTS`` (the pick trials, the dataset): Drake's simulated drivers with their ports exported under
the names of the manipulation course's ``MakeHardwareStation``: ``SimIiwaDriver`` from the
``IiwaDriver`` config (``iiwa.position`` in; ``iiwa.state_estimated``, ``iiwa.position_measured``,
... out) and the ``SchunkWsgPositionController`` from the ``SchunkWsgDriver`` config
(``wsg.position``, ``wsg.force_limit`` in; ``wsg.state_measured``, ``wsg.force_measured`` out).

``LCM`` (the simulated cell that plays the hardware): Drake's ``ApplyDriverConfigs`` on the
scenario's ``lcm_buses``: the same drivers behind ``IIWA_COMMAND`` / ``IIWA_STATUS`` and
``SCHUNK_WSG_COMMAND`` / ``SCHUNK_WSG_STATUS``, exactly as ``hardware_sim`` runs them.
"""

from __future__ import annotations

from enum import Enum

from pydrake.manipulation import (
    ApplyDriverConfigs,
    IiwaDriver,
    MakeMultibodyStateToWsgStateSystem,
    SchunkWsgDriver,
    SchunkWsgPositionController,
    SimIiwaDriver,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.primitives import SharedPointerSystem

from station.sim.scenario import configure_parser, weld_of


class DriverMode(str, Enum):
    PORTS = "ports"      # in-process: Drake's sim drivers, ports exported (MakeHardwareStation names)
    LCM = "lcm"          # ApplyDriverConfigs: the drivers listen and report on the LCM buses


def arm_directives(directives, arm: str) -> list:
    """The directives that add and place the arm alone."""
    return [d for d in directives
            if (d.add_model is not None and d.add_model.name == arm)
            or (d.add_weld is not None and d.add_weld.child.startswith(arm + "::"))]


def arm_controller_plant(plant, context, config) -> MultibodyPlant:
    """The 7-DoF model inverse dynamics uses: the arm as loaded, the hand one rigid body (its
    spatial inertia at the default finger positions) welded where the directives weld it."""
    arm, hand = config.driven(IiwaDriver), config.driven(SchunkWsgDriver)
    controller = MultibodyPlant(config.plant_config.time_step)
    parser = Parser(controller, "controller")
    configure_parser(parser, dict(config.package_paths))
    ProcessModelDirectives(ModelDirectives(directives=arm_directives(config.directives, arm)),
                           controller, parser)
    weld = weld_of(config.directives, hand)
    hand_instance = plant.GetModelInstanceByName(hand)
    frame_F = plant.GetFrameByName(weld.child.split("::", 1)[1], hand_instance)
    M_FFo_F = plant.CalcSpatialInertia(context, frame_F, plant.GetBodyIndices(hand_instance))
    arm_instance = controller.GetModelInstanceByName(arm)
    body = controller.AddRigidBody(f"{hand}_lumped", arm_instance, M_FFo_F)
    controller.WeldFrames(controller.GetFrameByName(weld.parent.split("::", 1)[1], arm_instance),
                          body.body_frame(), RigidTransform(weld.X_PC))
    controller.Finalize()
    return controller


def add_port_drivers(builder, plant, context, config) -> MultibodyPlant:
    """Drake's sim drivers for the arm and the hand, ports exported; returns the controller plant."""
    arm, hand = config.driven(IiwaDriver), config.driven(SchunkWsgDriver)
    controller = arm_controller_plant(plant, context, config)
    builder.AddNamedSystem(f"{arm}.controller_plant", SharedPointerSystem(controller))
    driver = SimIiwaDriver.AddToBuilder(builder, plant, plant.GetModelInstanceByName(arm),
                                        config.model_drivers[arm], controller)
    driver.set_name(f"{arm}.driver")
    for i in range(driver.num_input_ports()):
        port = driver.get_input_port(i)
        if not builder.IsConnectedOrExported(port):
            builder.ExportInput(port, f"{arm}.{port.get_name()}")
    for i in range(driver.num_output_ports()):
        port = driver.get_output_port(i)
        builder.ExportOutput(port, f"{arm}.{port.get_name()}")

    wsg = plant.GetModelInstanceByName(hand)
    kp, _, kd = config.model_drivers[hand].pid_gains
    controller_wsg = builder.AddSystem(SchunkWsgPositionController(
        kp_command=float(kp), kd_command=float(kd), default_force_limit=config.robot.wsg_force_limit_n))
    controller_wsg.set_name(f"{hand}.controller")
    builder.Connect(plant.get_state_output_port(wsg), controller_wsg.get_state_input_port())
    builder.Connect(controller_wsg.get_generalized_force_output_port(), plant.get_actuation_input_port(wsg))
    builder.ExportInput(controller_wsg.get_desired_position_input_port(), f"{hand}.position")
    builder.ExportInput(controller_wsg.get_force_limit_input_port(), f"{hand}.force_limit")
    state = builder.AddSystem(MakeMultibodyStateToWsgStateSystem())
    builder.Connect(plant.get_state_output_port(wsg), state.get_input_port())
    builder.ExportOutput(state.get_output_port(), f"{hand}.state_measured")
    builder.ExportOutput(controller_wsg.get_grip_force_output_port(), f"{hand}.force_measured")
    return controller


def add_lcm_drivers(builder, plant, config, models, lcm_buses) -> None:
    """Drake's ApplyDriverConfigs: the drivers behind LCM on the scenario's buses."""
    ApplyDriverConfigs(driver_configs=dict(config.model_drivers), sim_plant=plant,
                       models_from_directives=models, lcm_buses=lcm_buses, builder=builder)
