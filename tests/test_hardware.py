"""Hardware mode without a robot: in one process, a simulated cell (the station's drivers behind
LCM, Drake's ApplyDriverConfigs) on an in-memory bus plays the hardware, and the control side
talks to it through LCM only. A pick, the status watchdog, no status at all, the workspace box
and the dry run."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from drake import lcmt_iiwa_status, lcmt_schunk_wsg_status
from pydrake.lcm import DrakeLcm, DrakeLcmParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmBuses, LcmInterfaceSystem

from station.loop.hardware import HardwarePickLoop, Outcome
from station.loop.sources import make_source
from station.objects import household_object
from station.sim import placement
from station.sim.builder import build_station
from station.sim.config import StationConfig
from station.sim.drivers import DriverMode
from station.sim.interface import IIWA_COMMAND, IIWA_STATUS, WSG_STATUS


def _config(**hardware) -> StationConfig:
    cfg = StationConfig()
    camera = copy.deepcopy(cfg.camera)
    camera.fps = 4.0                      # the cell renders and publishes images all along
    return dataclasses.replace(cfg, cameras={"camera": camera},
                               lcm_buses={"default": DrakeLcmParams(lcm_url="memq://")},
                               hardware=dataclasses.replace(cfg.hardware, **hardware))


def _bus(builder):
    lcm = DrakeLcm("memq://")
    builder.AddSystem(LcmInterfaceSystem(lcm))
    commands = []
    lcm.Subscribe(IIWA_COMMAND, commands.append)
    return lcm, commands


class FakeRobot(LeafSystem):
    """Publishes robot status (the arm at ``q``) every 5 ms until ``t_stop``: a cell that dies."""

    def __init__(self, lcm, q, t_stop: float):
        super().__init__()
        self.lcm, self.q, self.t_stop = lcm, list(q), t_stop
        self.DeclarePeriodicPublishEvent(0.005, 0.0, self._publish)

    def _publish(self, context):
        t = context.get_time()
        if t >= self.t_stop:
            return
        s = lcmt_iiwa_status()
        s.utime, s.num_joints = int(1e6 * t) + 1, 7
        s.joint_position_measured = s.joint_position_commanded = s.joint_position_ipo = self.q
        s.joint_velocity_estimated = s.joint_torque_measured = [0.0] * 7
        s.joint_torque_commanded = s.joint_torque_external = [0.0] * 7
        self.lcm.Publish(IIWA_STATUS, s.encode())
        w = lcmt_schunk_wsg_status()
        w.utime, w.actual_position_mm = s.utime, 107.0
        self.lcm.Publish(WSG_STATUS, w.encode())


def _fake_cell(config, t_stop: float, dry_run: bool = False, q=None):
    b = DiagramBuilder()
    lcm, commands = _bus(b)
    if t_stop > 0:
        b.AddSystem(FakeRobot(lcm, config.robot.iiwa_home_q if q is None else q, t_stop))
    loop = HardwarePickLoop(config, make_source("static", grasps=[]), lcm, dry_run=dry_run, builder=b)
    sim = Simulator(b.Build())
    sim.Initialize()
    return loop, sim, commands


def _simulated_cell(config, dry_run: bool):
    """The station built from ``config`` with its drivers on the bus, one stapler, settled."""
    b = DiagramBuilder()
    lcm, commands = _bus(b)
    buses = LcmBuses()
    buses.Add("default", lcm)
    station = build_station(config, [household_object("stapler")], drivers=DriverMode.LCM, lcm_buses=buses)
    b.AddSystem(station.diagram)
    loop = HardwarePickLoop(config, make_source("detector"), lcm, dry_run=dry_run, builder=b)
    diagram = b.Build()
    scene = placement.start_scene(station, diagram, diagram.CreateDefaultContext(), seed=0)
    return station, loop, scene, commands


@pytest.mark.slow
def test_hardware_mode_picks_through_lcm_only():
    station, loop, scene, commands = _simulated_cell(_config(), dry_run=False)
    result = loop.run(scene.simulator, max_s=30.0)
    assert result.outcome is Outcome.PICKED, result.message
    assert result.commands_sent > 100 and len(commands) >= result.commands_sent - 1
    ctx = station.plant_context(scene.simulator.get_context())
    z = station.plant.EvalBodyPoseInWorld(ctx, station.objects[0].body).translation()[2]
    assert z > 0.10, f"the stapler is at z = {z:.3f} m after the pick"


def test_dry_run_plans_and_sends_nothing():
    station, loop, scene, commands = _simulated_cell(_config(), dry_run=True)
    q0 = station.plant.GetPositions(station.plant_context(scene.context), station.iiwa).copy()
    result = loop.run(scene.simulator, max_s=10.0)
    assert result.outcome is Outcome.PLANNED and result.plan is not None, result.message
    assert result.commands_sent == 0 and commands == []
    q1 = station.plant.GetPositions(station.plant_context(scene.simulator.get_context()), station.iiwa)
    assert np.abs(q1 - q0).max() < 1e-3


def test_the_watchdog_stops_the_controller_when_status_stops():
    """A robot 0.8 rad from home on joint 1 whose status stops at 0.5 s: the commands start where
    it is, move towards home within the speed limit, and hold from the moment status is lost."""
    from drake import lcmt_iiwa_command

    config = _config(status_timeout_s=0.1)
    q_robot = np.asarray(config.robot.iiwa_home_q) + [0.8, 0, 0, 0, 0, 0, 0]
    loop, sim, commands = _fake_cell(config, t_stop=0.5, q=q_robot)
    result = loop.run(sim, max_s=5.0)
    assert result.outcome is Outcome.FAULT and "status stopped" in result.message
    assert 0.6 <= sim.get_context().get_time() <= 0.7
    q = np.array([lcmt_iiwa_command.decode(c).joint_position for c in commands])
    assert np.abs(q[0] - q_robot).max() < 1e-9                          # first: where the arm is
    step = np.abs(np.diff(q, axis=0)).max(axis=0)
    assert np.all(step <= loop.supervisor.step_max + 1e-12)            # never faster than allowed
    assert np.abs(q[-1] - q_robot).max() > 0.3                          # it was on its way home ...
    np.testing.assert_array_equal(q[-5:], np.repeat(q[-1:], 5, axis=0))  # ... and holds


def test_no_status_no_command():
    loop, sim, commands = _fake_cell(_config(first_status_timeout_s=0.3), t_stop=0.0)
    result = loop.run(sim, max_s=5.0)
    assert result.outcome is Outcome.FAULT and "no robot status" in result.message
    assert result.commands_sent == 0 and commands == []


def test_a_command_outside_the_workspace_box_is_refused():
    # the home pose (grasp frame at about (0.25, 0, 0.55)) lies outside this box
    loop, sim, commands = _fake_cell(_config(workspace_min_m=[0.4, -0.2, 0.0]), t_stop=5.0)
    result = loop.run(sim, max_s=2.0)
    assert result.outcome is Outcome.FAULT and "workspace box" in result.message


def test_hardware_command_without_a_robot_is_one_line_and_exit_1(tmp_path, capsys):
    from station.cli import main as cli

    p = tmp_path / "cell.yaml"
    p.write_text("lcm_buses: {default: {lcm_url: 'memq://'}}\nhardware: {first_status_timeout_s: 0.5}\n")
    assert cli(["pick", "--hardware", str(p), "--policy", "center"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no robot status within 0.5 s: nothing was sent" in err[0], err
    p.write_text("hardware: {first_status_timeout_s: 0.5}\n")             # memq://null: no bus at all
    assert cli(["pick", "--hardware", str(p), "--policy", "center"]) == 2
    assert "reaches no robot" in capsys.readouterr().err
    assert cli(["pick", "--dry-run"]) == 2
    assert "only with --hardware" in capsys.readouterr().err
