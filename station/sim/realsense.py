"""``RealSenseCamera``: an Intel RealSense read through ``pyrealsense2`` as a Drake system with the
image ports of the LCM camera path (``<camera>.rgb_image``, ``.depth_image``, ``.label_image``),
so that hardware mode can use a RealSense on USB without a separate image publisher.

What it serves: colour as ``ImageRgba8U`` (alpha 255); depth aligned to colour (``rs.align``) as
``ImageDepth32F`` in metres, the raw z16 value times the device's depth scale, a pixel without
depth left 0 (the detector treats depth <= 0 as invalid); labels as ``ImageLabel16I``, every pixel
``RenderLabel.kEmpty`` (a real camera sees no bodies).

When it reads: on evaluation, not on a periodic event. The detector evaluates its image inputs
only when it serves a capture request, so the device is read then and at no other time; a
frameset is cached and reused until ``period_s`` of context time has passed, so the three ports
evaluated at one instant come from the same frameset and the device is read at most once a period.

Checked at construction, before anything can move: ``pyrealsense2`` installed, the scenario
camera's width and height a mode of the device, the device's colour intrinsics within
``FOCAL_TOLERANCE`` / ``CENTER_TOLERANCE_PX`` of the scenario's, a first frameset within
``timeout_s``. A setup problem is a ``RealSenseSetupError`` (bad input: one line, exit status 2);
no device or no frames is a ``RealSenseNoFrames`` (one line, exit status 1).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import RenderLabel
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

# what a scenario camera may differ from the device by: a point 0.25 m off the optical axis moves
# 5 mm with 2 % of focal length, 2.6 mm with 2 px of centre at 0.8 m (fx 615)
FOCAL_TOLERANCE = 0.02         # relative, on fx and fy
CENTER_TOLERANCE_PX = 2.0      # on cx and cy
STREAM_FPS = 30                # the common modes (640x480, 1280x720) all offer it for colour and depth
INSTALL_HINT = "pip install -e '.[realsense]'"


class RealSenseSetupError(Exception):
    """The package, the scenario's camera or the device does not fit: one line, exit status 2."""

    bad_input = True


class RealSenseNoFrames(Exception):
    """No device answered, or no frameset came within the timeout (a fault, exit status 1)."""


def _pyrealsense():
    """``pyrealsense2``, imported only when a RealSense is asked for (an optional extra)."""
    try:
        import pyrealsense2
    except ImportError:
        raise RealSenseSetupError(f"pyrealsense2 is not installed (the RealSense camera needs it): "
                                  f"{INSTALL_HINT}") from None
    return pyrealsense2


def intrinsics_mismatch(key: str, camera, device) -> str | None:
    """The line refusing the scenario camera ``cameras.<key>`` whose intrinsics differ from the
    device's colour intrinsics ``device`` (rs.intrinsics: width, height, fx, fy, ppx, ppy), else
    None. It names the fields that differ and gives all of the device's values to copy."""
    cx, cy = camera.principal_point()
    ours = {"width": camera.width, "height": camera.height, "focal.x": camera.focal_x(),
            "focal.y": camera.focal_y(), "center_x": float(cx), "center_y": float(cy)}
    theirs = {"width": device.width, "height": device.height, "focal.x": device.fx,
              "focal.y": device.fy, "center_x": device.ppx, "center_y": device.ppy}

    def off(field: str) -> bool:
        a, b = ours[field], theirs[field]
        if field in ("width", "height"):
            return a != b
        if field.startswith("focal"):
            return abs(a - b) > FOCAL_TOLERANCE * b
        return abs(a - b) > CENTER_TOLERANCE_PX

    wrong = [f for f in ours if off(f)]
    if not wrong:
        return None
    said = ", ".join(f"cameras.{key}.{f} {ours[f]:g} (device {theirs[f]:g})" for f in wrong)
    return (f"{said}: the scenario camera does not match the RealSense's colour stream; set "
            f"cameras.{key}: {{width: {device.width}, height: {device.height}, focal: {{x: {device.fx:.2f}, "
            f"y: {device.fy:.2f}}}, center_x: {device.ppx:.2f}, center_y: {device.ppy:.2f}}}")


class RealSenseCamera(LeafSystem):
    """The scenario's detector camera (``config.camera``, key ``config.detector_camera``) read from
    a RealSense; ``period_s`` (default: the scenario camera's 1 / fps) between device reads,
    ``timeout_s`` for a frameset. Call ``close()`` to stop the device's streams."""

    def __init__(self, config, *, period_s: float | None = None, timeout_s: float = 5.0):
        super().__init__()
        camera, key = config.camera, config.detector_camera
        self.set_name(f"realsense_{camera.name}")
        self.width, self.height = int(camera.width), int(camera.height)
        self.period_s = float(period_s if period_s is not None else 1.0 / camera.fps)
        self.timeout_ms = max(1, int(round(1000 * timeout_s)))
        rs = _pyrealsense()
        streams = rs.config()
        streams.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, STREAM_FPS)
        streams.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, STREAM_FPS)
        self._pipeline, self._started = rs.pipeline(), False
        try:
            profile = self._pipeline.start(streams)
        except RuntimeError as e:
            if "resolve" in str(e):              # librealsense: "Couldn't resolve requests"
                raise RealSenseSetupError(
                    f"cameras.{key}.width, height: {self.width}x{self.height} at {STREAM_FPS} fps is not "
                    "a colour and depth mode of the connected RealSense (rs-enumerate-devices lists "
                    "its modes)") from None
            raise RealSenseNoFrames(f"the RealSense did not start: {e}") from None
        self._started = True
        try:
            colour = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
            refusal = intrinsics_mismatch(key, camera, colour)
            if refusal:
                raise RealSenseSetupError(refusal)
            self.depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
            self._align = rs.align(rs.stream.color)       # depth resampled into the colour camera
            self._read()                                   # frames flow: checked before anything moves
        except BaseException:
            self.close()
            raise
        # the startup frameset is not served: the first capture comes seconds later, after homing
        self._frames, self._t_read = None, None
        self._label = ImageLabel16I(self.width, self.height)
        self._label.mutable_data[:] = int(RenderLabel.kEmpty)
        # recomputed only when time moves: every port at one instant sees one frameset
        ticket = {self.time_ticket()}
        self.DeclareAbstractOutputPort(f"{camera.name}.rgb_image", lambda: AbstractValue.Make(ImageRgba8U()),
                                       self._calc_rgb, prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort(f"{camera.name}.depth_image", lambda: AbstractValue.Make(ImageDepth32F()),
                                       self._calc_depth, prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort(f"{camera.name}.label_image", lambda: AbstractValue.Make(ImageLabel16I()),
                                       self._calc_label, prerequisites_of_calc=ticket)

    def _read(self) -> tuple[np.ndarray, np.ndarray]:
        """One frameset from the device: (rgb uint8 HxWx3, raw z16 depth HxW aligned to colour)."""
        try:
            frames = self._pipeline.wait_for_frames(self.timeout_ms)
        except RuntimeError:                       # pyrealsense2's way of saying "timed out"
            raise RealSenseNoFrames(f"no frames from the RealSense within {self.timeout_ms / 1000:g} s: "
                                    "nothing was moved (is its USB cable in a USB 3 port?)") from None
        aligned = self._align.process(frames)
        colour, depth = aligned.get_color_frame(), aligned.get_depth_frame()
        if not colour or not depth:
            raise RealSenseNoFrames("the RealSense sent a frameset without colour or depth")
        rgb = np.asanyarray(colour.get_data()).reshape(self.height, self.width, 3)
        z16 = np.asanyarray(depth.get_data()).reshape(self.height, self.width)
        return rgb.copy(), z16.copy()           # the device reuses its buffers

    def _current(self, context) -> tuple[np.ndarray, np.ndarray]:
        t = context.get_time()
        # 1e-9 s: times a period apart differ by a little less in floating point (0.6 - 0.5)
        if self._frames is None or t - self._t_read >= self.period_s - 1e-9:
            self._frames, self._t_read = self._read(), t
        return self._frames

    def _calc_rgb(self, context, output) -> None:
        rgb, _ = self._current(context)
        image = ImageRgba8U(self.width, self.height)
        image.mutable_data[..., :3] = rgb
        image.mutable_data[..., 3] = 255
        output.set_value(image)

    def _calc_depth(self, context, output) -> None:
        _, z16 = self._current(context)
        image = ImageDepth32F(self.width, self.height)
        image.mutable_data[..., 0] = z16.astype(np.float32) * np.float32(self.depth_scale)
        output.set_value(image)

    def _calc_label(self, context, output) -> None:
        output.set_value(self._label)

    def close(self) -> None:
        """Stop the device's streams (once; later calls do nothing)."""
        if getattr(self, "_started", False):
            self._started = False
            self._pipeline.stop()
