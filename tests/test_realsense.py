"""The RealSense camera path against a fake ``pyrealsense2`` (no device here): the images served
(depth in metres = raw z16 x the depth scale, 0 kept, colour channels, alpha 255, no labels,
depth aligned to colour), one device read per period, the refusals (intrinsics that differ from
the scenario's, the package missing, no frames) as one line and their exit status, and the
hardware loop's detector reading the camera through ``HardwarePickLoop(images=...)``."""

from __future__ import annotations

import copy
import dataclasses
import sys
import types

import numpy as np
import pytest
from pydrake.geometry import RenderLabel
from pydrake.lcm import DrakeLcmParams
from pydrake.systems.sensors import CameraConfig

from station.sim.config import StationConfig
from station.sim.realsense import RealSenseCamera, RealSenseNoFrames, RealSenseSetupError

W, H = 16, 12
SCALE = 0.00025                   # a D405-like depth unit, not the usual 1 mm: a unit bug shows


class FakeDevice:
    """What the fake ``pyrealsense2`` serves: framesets numbered from 1 (colour and depth made
    from the number, so a frameset is recognised by its pixels), ``framesets`` of them before
    it goes silent (None: forever), the colour intrinsics and the depth scale."""

    def __init__(self, width=W, height=H, fx=20.0, fy=20.0, ppx=None, ppy=None, framesets=None,
                 start_error=None):
        self.intrinsics = types.SimpleNamespace(width=width, height=height, fx=fx, fy=fy,
                                                ppx=width / 2 - 0.5 if ppx is None else ppx,
                                                ppy=height / 2 - 0.5 if ppy is None else ppy)
        self.framesets, self.start_error = framesets, start_error
        self.reads, self.requested, self.timeouts_ms, self.stopped = 0, [], [], False

    def colour(self, n: int) -> np.ndarray:
        h, w = self.intrinsics.height, self.intrinsics.width
        rgb = np.zeros((h, w, 3), np.uint8)
        rgb[..., 0], rgb[..., 1], rgb[..., 2] = 10 + n, 100 + n, 200 + n
        rgb[0, 0] = (1, 2, 3)
        return rgb

    def depth(self, n: int, aligned: bool) -> np.ndarray:
        h, w = self.intrinsics.height, self.intrinsics.width
        z = (np.arange(h * w, dtype=np.uint16).reshape(h, w) * 7 + 1000 * n).astype(np.uint16)
        z[2, 3] = 0                                          # no depth there
        return z if aligned else z + 1                       # unaligned depth differs everywhere

    def module(self) -> types.ModuleType:
        device = self

        class Frame:
            def __init__(self, data):
                self.data = data

            def get_data(self):
                return self.data

        class Frameset:
            def __init__(self, n, aligned):
                self.n, self.aligned = n, aligned

            def get_color_frame(self):
                return Frame(device.colour(self.n))

            def get_depth_frame(self):
                return Frame(device.depth(self.n, self.aligned))

        class config:
            def enable_stream(self, stream, width, height, fmt, fps):
                device.requested.append((stream, width, height, fmt, fps))

        class Profile:
            def get_stream(self, stream):
                assert stream == "color"
                return types.SimpleNamespace(as_video_stream_profile=lambda: types.SimpleNamespace(
                    get_intrinsics=lambda: device.intrinsics))

            def get_device(self):
                sensor = types.SimpleNamespace(get_depth_scale=lambda: SCALE)
                return types.SimpleNamespace(first_depth_sensor=lambda: sensor)

        class pipeline:
            def start(self, cfg):
                if device.start_error:
                    raise RuntimeError(device.start_error)
                return Profile()

            def wait_for_frames(self, timeout_ms=5000):
                device.timeouts_ms.append(timeout_ms)
                if device.framesets is not None and device.reads >= device.framesets:
                    raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
                device.reads += 1
                return Frameset(device.reads, aligned=False)

            def stop(self):
                device.stopped = True

        class align:
            def __init__(self, to):
                assert to == "color"

            def process(self, frames):
                return Frameset(frames.n, aligned=True)

        rs = types.ModuleType("pyrealsense2")
        rs.stream = types.SimpleNamespace(color="color", depth="depth")
        rs.format = types.SimpleNamespace(rgb8="rgb8", z16="z16")
        rs.config, rs.pipeline, rs.align = config, pipeline, align
        return rs


@pytest.fixture
def device(monkeypatch):
    """A fake RealSense whose intrinsics are the small scenario's (``_config``)."""
    d = FakeDevice()
    monkeypatch.setitem(sys.modules, "pyrealsense2", d.module())
    return d


def _config(width=W, height=H, focal=20.0, fps=10.0) -> StationConfig:
    cfg = StationConfig()
    camera = copy.deepcopy(cfg.camera)
    camera.width, camera.height, camera.fps = width, height, fps
    camera.focal = CameraConfig.FocalLength(x=focal, y=focal)
    return dataclasses.replace(cfg, cameras={"camera": camera},
                               lcm_buses={"default": DrakeLcmParams(lcm_url="memq://")})


def _images(camera, t: float):
    context = camera.CreateDefaultContext()
    context.SetTime(t)
    return [camera.GetOutputPort(f"camera.{k}_image").Eval(context).data for k in ("rgb", "depth", "label")]


def test_the_images_are_the_devices_frames_in_drakes_types_and_metres(device):
    camera = RealSenseCamera(_config())
    assert device.requested == [("color", W, H, "rgb8", 30), ("depth", W, H, "z16", 30)]
    rgba, depth, label = _images(camera, 0.0)
    n = device.reads                                           # the frameset served
    assert rgba.shape == (H, W, 4) and depth.shape == (H, W, 1) and label.shape == (H, W, 1)
    np.testing.assert_array_equal(rgba[..., :3], device.colour(n))
    assert tuple(rgba[0, 0]) == (1, 2, 3, 255) and np.all(rgba[..., 3] == 255)
    raw = device.depth(n, aligned=True).astype(np.float64)
    assert depth.dtype == np.float32
    np.testing.assert_allclose(depth[..., 0], raw * SCALE, rtol=1e-6)   # aligned depth, in metres
    assert depth[2, 3, 0] == 0.0 and np.count_nonzero(depth == 0) == 1  # no depth stays 0 (invalid)
    assert np.all(label == int(RenderLabel.kEmpty))                     # a real camera sees no body
    camera.close()
    assert device.stopped


def test_the_device_is_read_at_most_once_a_period_and_each_instant_sees_one_frameset(device):
    camera = RealSenseCamera(_config(fps=10.0))                # period 0.1 s
    context = camera.CreateDefaultContext()
    rgb, depth = camera.GetOutputPort("camera.rgb_image"), camera.GetOutputPort("camera.depth_image")

    def served(t):
        context.SetTime(t)
        colour = int(rgb.Eval(context).data[1, 1, 0]) - 10
        z = depth.Eval(context).data[0, 0, 0] / SCALE
        assert int(round(z / 1000)) == colour                  # depth and colour: one frameset
        return colour

    startup = device.reads                                    # the start-up check read one
    assert served(0.5) == startup + 1                          # the first capture: a fresh one
    assert served(0.55) == startup + 1 and device.reads == startup + 1   # within the period
    assert served(0.6) == startup + 2                          # a period on: the next one
    assert device.timeouts_ms and set(device.timeouts_ms) == {5000}


def test_intrinsics_that_differ_from_the_scenario_are_refused_naming_the_field(monkeypatch):
    d = FakeDevice(fx=21.0, ppy=H / 2 - 0.5 + 3.0)             # fx 5 % off, cy 3 px off
    monkeypatch.setitem(sys.modules, "pyrealsense2", d.module())
    with pytest.raises(RealSenseSetupError) as e:
        RealSenseCamera(_config())
    line = str(e.value)
    assert "\n" not in line
    assert "cameras.camera.focal.x 20 (device 21)" in line and "cameras.camera.center_y" in line
    assert "focal.y" not in line.split(":")[0] and "center_x" not in line.split(":")[0]
    assert "focal: {x: 21.00, y: 20.00}, center_x: 7.50, center_y: 8.50" in line   # to copy
    assert d.stopped                                           # the streams were stopped again
    d2 = FakeDevice(fx=20.3, ppx=W / 2 - 0.5 + 1.5)            # 1.5 % and 1.5 px: accepted
    monkeypatch.setitem(sys.modules, "pyrealsense2", d2.module())
    RealSenseCamera(_config()).close()


def test_a_mode_the_device_lacks_is_refused_naming_width_and_height(monkeypatch):
    d = FakeDevice(start_error="Couldn't resolve requests")
    monkeypatch.setitem(sys.modules, "pyrealsense2", d.module())
    with pytest.raises(RealSenseSetupError, match=r"cameras\.camera\.width, height: 16x12"):
        RealSenseCamera(_config())
    d.start_error = "No device connected"
    with pytest.raises(RealSenseNoFrames, match="No device connected"):
        RealSenseCamera(_config())


# ---------------------------------------------------------------------- the command
def _scenario(tmp_path) -> str:
    """The default scenario (its camera 640x480, fx = fy = 615, centre (319.5, 239.5)) on a bus."""
    p = tmp_path / "cell.yaml"
    p.write_text("lcm_buses: {default: {lcm_url: 'memq://'}}\nhardware: {first_status_timeout_s: 0.3}\n")
    return str(p)


def _pick(scenario, capsys, *extra) -> tuple[int, list[str]]:
    from station.cli import main as cli

    code = cli(["pick", "--hardware", scenario, "--policy", "center", "--camera", "realsense", *extra])
    return code, capsys.readouterr().err.strip().splitlines()


def test_the_command_without_pyrealsense2_is_one_line_naming_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)     # import pyrealsense2 -> ImportError
    code, err = _pick(_scenario(tmp_path), capsys)
    assert code == 2 and len(err) == 1, err
    assert "pyrealsense2 is not installed" in err[0] and "pip install -e '.[realsense]'" in err[0]


def test_the_command_refuses_a_scenario_camera_that_is_not_the_device(tmp_path, capsys, monkeypatch):
    d = FakeDevice(width=640, height=480, fx=600.0, fy=600.0)
    monkeypatch.setitem(sys.modules, "pyrealsense2", d.module())
    code, err = _pick(_scenario(tmp_path), capsys)
    assert code == 2 and len(err) == 1, err
    assert "cameras.camera.focal.x 615 (device 600)" in err[0] and "cameras.camera.focal.y" in err[0]


def test_the_command_with_a_silent_device_is_one_line_exit_1_nothing_sent(tmp_path, capsys, monkeypatch):
    d = FakeDevice(width=640, height=480, fx=615.0, fy=615.0, framesets=0)
    monkeypatch.setitem(sys.modules, "pyrealsense2", d.module())
    code, err = _pick(_scenario(tmp_path), capsys)
    assert code == 1 and len(err) == 1, err
    assert "no frames from the RealSense within 5 s: nothing was moved" in err[0]
    assert d.stopped


def test_camera_is_refused_without_hardware(capsys):
    from station.cli import main as cli

    assert cli(["pick", "--camera", "realsense"]) == 2
    assert "--camera realsense: only with --hardware" in capsys.readouterr().err
    assert cli(["pick", "--hardware", "x.yaml", "--camera", "usb"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice: 'usb'" in err[0], err


# ---------------------------------------------------------------------- the hardware loop
def test_the_hardware_loops_detector_sees_the_realsense_and_a_silent_one_stops_it(monkeypatch):
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem

    from station.loop.hardware import HardwarePickLoop, Outcome
    from station.loop.sources import make_source
    from test_hardware import FakeRobot

    def cell(device):
        monkeypatch.setitem(sys.modules, "pyrealsense2", device.module())
        config = _config()
        b = DiagramBuilder()
        lcm = DrakeLcm("memq://")
        b.AddSystem(LcmInterfaceSystem(lcm))
        b.AddSystem(FakeRobot(lcm, config.robot.iiwa_home_q, 5.0))
        loop = HardwarePickLoop(config, make_source("static", grasps=[]), lcm, dry_run=True,
                                builder=b, images=RealSenseCamera(config))
        sim = Simulator(b.Build())
        sim.Initialize()
        return loop, sim

    d = FakeDevice()
    loop, sim = cell(d)
    result = loop.run(sim, max_s=2.0)
    assert result.outcome is Outcome.NO_GRASP and result.commands_sent == 0, result.message
    det = loop.detector.last_detection(loop.detector.GetMyContextFromRoot(sim.get_context()))
    assert det.index >= 1 and det.observation is not None
    n = int(det.observation.rgb[1, 1, 0]) - 10                 # the frameset it was given
    np.testing.assert_array_equal(det.observation.rgb, d.colour(n))
    expected = (d.depth(n, aligned=True) * SCALE).astype(np.float32)
    expected[expected == 0] = np.nan                            # the detector's "no depth"
    np.testing.assert_allclose(det.observation.depth_m, expected, rtol=1e-6)

    loop, sim = cell(FakeDevice(framesets=1))                  # the start-up frameset, then silence
    with pytest.raises(RealSenseNoFrames):
        loop.run(sim, max_s=2.0)
