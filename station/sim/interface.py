"""The station's hardware side: the robot and camera reached through LCM only, as the manipulation
course's ``MakeHardwareStation(hardware=True)`` does, with the same port names as the simulated
station where they mean the same thing.

Status in: ``IIWA_STATUS`` -> ``IiwaStatusReceiver`` (``iiwa.position_measured``,
``iiwa.velocity_estimated``, ``iiwa.state_estimated`` = both), ``SCHUNK_WSG_STATUS`` ->
``SchunkWsgStatusReceiver`` (``wsg.state_measured``, ``wsg.force_measured``), and each camera's
``DRAKE_RGBD_CAMERA_IMAGES_<name>`` -> ``LcmImageArrayToImages`` (``<name>.rgb_image``,
``.depth_image``, ``.label_image``). Commands out: ``IiwaCommandSender`` and
``SchunkWsgCommandSender`` make the messages (``iiwa.command_message``, ``wsg.command_message``
out, from ``iiwa.position``, ``wsg.position``, ``wsg.force_limit`` in); nothing here publishes
them: the hardware loop's safety supervisor decides what is sent. The raw status messages are exported too
(``iiwa.status_message``, ``wsg.status_message``) for its watchdog.
"""

from __future__ import annotations

from drake import lcmt_iiwa_status, lcmt_image_array, lcmt_schunk_wsg_status
from pydrake.manipulation import (
    IiwaCommandSender,
    IiwaDriver,
    IiwaControlMode,
    IiwaStatusReceiver,
    SchunkWsgCommandSender,
    SchunkWsgDriver,
    SchunkWsgStatusReceiver,
)
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmSubscriberSystem
from pydrake.systems.primitives import Multiplexer
from pydrake.systems.sensors import LcmImageArrayToImages

IIWA_STATUS, IIWA_COMMAND = "IIWA_STATUS", "IIWA_COMMAND"
WSG_STATUS, WSG_COMMAND = "SCHUNK_WSG_STATUS", "SCHUNK_WSG_COMMAND"


def camera_channel(name: str) -> str:
    """The channel ApplyCameraConfig publishes a camera's images on."""
    return f"DRAKE_RGBD_CAMERA_IMAGES_{name}"


def build_hardware_interface(config, lcm):
    """A diagram of the LCM interface systems on ``lcm`` (a DrakeLcmInterface) for the scenario's
    arm, hand and cameras."""
    arm, hand = config.driven(IiwaDriver), config.driven(SchunkWsgDriver)
    b = DiagramBuilder()
    status = b.AddSystem(LcmSubscriberSystem.Make(IIWA_STATUS, lcmt_iiwa_status, lcm, use_cpp_serializer=True))
    receiver = b.AddSystem(IiwaStatusReceiver())
    b.Connect(status.get_output_port(), receiver.get_input_port())
    state = b.AddSystem(Multiplexer([7, 7]))
    b.Connect(receiver.GetOutputPort("position_measured"), state.get_input_port(0))
    b.Connect(receiver.GetOutputPort("velocity_estimated"), state.get_input_port(1))
    b.ExportOutput(state.get_output_port(), f"{arm}.state_estimated")
    for name in ("position_measured", "velocity_estimated", "position_commanded", "torque_measured",
                 "torque_external"):
        b.ExportOutput(receiver.GetOutputPort(name), f"{arm}.{name}")
    b.ExportOutput(status.get_output_port(), f"{arm}.status_message")

    sender = b.AddSystem(IiwaCommandSender(control_mode=IiwaControlMode.kPositionOnly))
    b.ExportInput(sender.GetInputPort("position"), f"{arm}.position")
    b.Connect(receiver.GetOutputPort("time_measured"), sender.GetInputPort("time"))
    b.ExportOutput(sender.get_output_port(), f"{arm}.command_message")

    wsg_status = b.AddSystem(LcmSubscriberSystem.Make(WSG_STATUS, lcmt_schunk_wsg_status, lcm,
                                                          use_cpp_serializer=True))
    wsg_receiver = b.AddSystem(SchunkWsgStatusReceiver())
    b.Connect(wsg_status.get_output_port(), wsg_receiver.get_input_port(0))
    b.ExportOutput(wsg_receiver.GetOutputPort("state"), f"{hand}.state_measured")
    b.ExportOutput(wsg_receiver.GetOutputPort("force"), f"{hand}.force_measured")
    b.ExportOutput(wsg_status.get_output_port(), f"{hand}.status_message")
    wsg_sender = b.AddSystem(SchunkWsgCommandSender())
    b.ExportInput(wsg_sender.GetInputPort("position"), f"{hand}.position")
    b.ExportInput(wsg_sender.GetInputPort("force_limit"), f"{hand}.force_limit")
    b.ExportOutput(wsg_sender.get_output_port(), f"{hand}.command_message")

    for name, camera in config.cameras.items():
        images = b.AddSystem(LcmSubscriberSystem.Make(camera_channel(camera.name), lcmt_image_array, lcm,
                                                           use_cpp_serializer=True))
        to_images = b.AddSystem(LcmImageArrayToImages())
        b.Connect(images.get_output_port(), to_images.image_array_t_input_port())
        b.ExportOutput(to_images.color_image_output_port(), f"{camera.name}.rgb_image")
        b.ExportOutput(to_images.depth_image_output_port(), f"{camera.name}.depth_image")
        b.ExportOutput(to_images.label_image_output_port(), f"{camera.name}.label_image")
    diagram = b.Build()
    diagram.set_name("hardware_interface")
    return diagram
