"""The grasp detector as a Drake ``LeafSystem``: camera images in, ranked grasps out, on request.

``GraspDetectorSystem(source, intrinsics, X_WC)`` wraps any grasp source of
``planning.grasp_source`` (the learned detector through ``station.detector_source``, the oracle, the
geometric baseline, a ``StaticGraspSource``) or a bare ``perception.detector.Detector`` (wrapped in
a ``DetectorGraspSource``).

Ports
=====

=====================  ====  ===========================================================================
``rgb_image``          in    abstract ``ImageRgba8U`` (connect ``camera.rgb_image``)
``depth_image``        in    abstract ``ImageDepth32F``, metres (connect ``camera.depth_image``)
``capture_request``    in    vector(1): a counter; each increase asks for one capture + detection
``label_image``        in    optional abstract ``ImageLabel16I`` (ground truth: oracle / judging only)
``body_poses``         in    optional abstract list of RigidTransform (ground truth: oracle only)
``grasps``             out   abstract ``list[Grasp]``: the latest detection, ranked best first
``detection``          out   abstract ``Detection``: grasps + observation + timings + capture index
=====================  ====  ===========================================================================

The system does *not* run every simulation step. A periodic unrestricted update (``check_period_s``,
default 10 ms) compares ``capture_request`` with the index of the last capture it served; only when
the request is newer does it evaluate the image inputs (the renderer runs only then), call the
source, and store a new ``Detection`` in its abstract state. Outside a simulation (notebooks, tests)
``detect_now(context)`` does the same at once. The latency of every capture is recorded:
``capture_ms`` (rendering/reading the images), ``detect_ms`` (the grasp source), both in wall time.

Ground truth: when ``scene_objects`` is given (``[(spec, body_index, object_id), ...]``) and the
``body_poses`` input is connected, ``observation.extra["scene"]`` lists the objects still on the
table (the oracle source needs it; a real sensor has no such thing, so only pass it for the oracle).
``extra`` (a dict attribute) is merged into every observation's ``extra`` (e.g. ``table_z``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# perception.detector imports torch + torchvision, which import torch._dynamo -> triton (LLVM).
# Loading triton after Drake's VTK renderer has rendered segfaults the process (measured: render,
# then `import torch._dynamo`). Import it here, before any station is built, so that a detector can
# be loaded at any time later in the process (e.g. a source comparison: oracle, then detector).
import perception.detector  # noqa: F401,E402
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from perception.grasp import Grasp
from planning.grasp_source import GraspSource, Observation


class _Immutable:
    """Drake copies abstract state values with ``copy.deepcopy``; these values are never mutated
    (a new one replaces the old), so the copy can be the object itself (no image copies per step)."""

    def __deepcopy__(self, memo):
        return self

    def __copy__(self):
        return self


@dataclass(frozen=True, eq=False)
class Detection(_Immutable):
    """One capture and its ranked grasps."""

    index: int = 0                         # capture index (0 = no capture yet)
    grasps: tuple = ()                     # ranked Grasp, best first
    observation: Observation | None = None
    time_s: float = float("nan")           # simulation time of the capture
    capture_ms: float = 0.0                # wall time to render / read the images
    detect_ms: float = 0.0                 # wall time of the grasp source
    source: str = ""
    error: str = ""                        # the source raised: its message (grasps is then empty)

    @property
    def latency_ms(self) -> float:
        return self.capture_ms + self.detect_ms

    def summary(self) -> dict:
        return {"index": self.index, "n_grasps": len(self.grasps), "time_s": self.time_s,
                "capture_ms": self.capture_ms, "detect_ms": self.detect_ms, "source": self.source,
                "error": self.error}


EMPTY_DETECTION = Detection()


def as_grasp_source(source: Any) -> GraspSource:
    """A GraspSource as is; a ``perception.detector.Detector`` wrapped in a DetectorGraspSource."""
    if hasattr(source, "grasps") and callable(source.grasps):
        return source
    if hasattr(source, "detect") and callable(source.detect):
        from station.detector_source import DetectorGraspSource

        return DetectorGraspSource(detector=source)
    raise TypeError(f"not a grasp source or detector: {type(source).__name__}")


def depth_image_to_array(img) -> np.ndarray:
    d = np.array(img.data[..., 0], dtype=np.float32, copy=True)
    d[~np.isfinite(d) | (d <= 0)] = np.nan
    return d


class GraspDetectorSystem(LeafSystem):
    def __init__(self, source: Any, intrinsics, X_WC, *, table_z: float = 0.0,
                 check_period_s: float = 0.01, scene_objects: list | None = None,
                 label_to_object_id: dict | None = None, table_region: tuple | None = None,
                 extra: dict | None = None, keep_history: bool = True):
        super().__init__()
        self.set_name("grasp_detector")
        self.source = as_grasp_source(source)
        self.intrinsics = intrinsics
        self.X_WC = np.asarray(X_WC, dtype=float)
        self.table_z = float(table_z)
        self.scene_objects = list(scene_objects or [])
        self.label_to_object_id = dict(label_to_object_id or {})
        # (xmin, xmax, ymin, ymax) of "still on the table" for the oracle's scene list
        self.table_region = table_region
        self.extra = dict(extra or {})
        self.keep_history = keep_history
        # fill extra["scene"] from body_poses (ground truth): only for the oracle source
        self.provide_scene = getattr(self.source, "name", "") == "oracle"
        self.history: list[Detection] = []     # every capture served (wall-clock log, not state)

        self._rgb = self.DeclareAbstractInputPort("rgb_image", AbstractValue.Make(ImageRgba8U()))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self._request = self.DeclareVectorInputPort("capture_request", 1)
        self._label = self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I()))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._state = self.DeclareAbstractState(AbstractValue.Make(EMPTY_DETECTION))
        self.DeclareAbstractOutputPort(
            "grasps", lambda: AbstractValue.Make([]), self._calc_grasps,
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareAbstractOutputPort(
            "detection", lambda: AbstractValue.Make(EMPTY_DETECTION), self._calc_detection,
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclarePeriodicUnrestrictedUpdateEvent(check_period_s, 0.0, self._on_tick)

    # ---- ports -----------------------------------------------------------------------------------
    def get_rgb_input_port(self):
        return self._rgb

    def get_depth_input_port(self):
        return self._depth

    def get_capture_request_input_port(self):
        return self._request

    def get_label_input_port(self):
        return self._label

    def get_body_poses_input_port(self):
        return self._poses

    def get_grasps_output_port(self):
        return self.GetOutputPort("grasps")

    def get_detection_output_port(self):
        return self.GetOutputPort("detection")

    def _calc_grasps(self, context, value):
        value.set_value(list(context.get_abstract_state(int(self._state)).get_value().grasps))

    def _calc_detection(self, context, value):
        value.set_value(context.get_abstract_state(int(self._state)).get_value())

    # ---- the capture -----------------------------------------------------------------------------
    def last_detection(self, context) -> Detection:
        return context.get_abstract_state(int(self._state)).get_value()

    def _requested(self, context) -> int:
        if not self._request.HasValue(context):
            return 0
        return int(round(float(self._request.Eval(context)[0])))

    def _on_tick(self, context, state):
        req = self._requested(context)
        last = context.get_abstract_state(int(self._state)).get_value()
        if req <= last.index:
            return EventStatus.DidNothing()
        state.get_mutable_abstract_state(int(self._state)).set_value(self._detect(context, req))
        return EventStatus.Succeeded()

    def detect_now(self, context, index: int | None = None) -> Detection:
        """Capture + detect at this context's state now (outside a simulation); stores and returns it."""
        last = self.last_detection(context)
        det = self._detect(context, last.index + 1 if index is None else int(index))
        context.get_mutable_abstract_state(int(self._state)).set_value(det)
        return det

    def observe(self, context) -> Observation:
        """The Observation of the current images (renders them)."""
        rgba = self._rgb.Eval(context).data
        rgb = np.ascontiguousarray(rgba[..., :3]).copy()
        depth = depth_image_to_array(self._depth.Eval(context))
        label = None
        if self._label.HasValue(context):
            raw = self._label.Eval(context).data[..., 0].astype(np.int64)
            label = np.zeros(raw.shape, np.int32)
            for body_index, oid in self.label_to_object_id.items():
                label[raw == body_index] = oid
        extra = {"table_z": self.table_z, "time_s": context.get_time(), **self.extra}
        if (self.provide_scene and self.scene_objects and self._poses.HasValue(context)
                and "scene" not in self.extra):
            poses = self._poses.Eval(context)
            scene = []
            for spec, body_index, _oid in self.scene_objects:
                X = poses[int(body_index)].GetAsMatrix4()
                if self._on_table(X):
                    scene.append((spec, X))
            extra["scene"] = scene
        return Observation(rgb, depth, self.intrinsics, self.X_WC, label, extra)

    def _on_table(self, X) -> bool:
        if X[2, 3] < self.table_z - 0.02:
            return False
        if self.table_region is None:
            return True
        x0, x1, y0, y1 = self.table_region
        return x0 <= X[0, 3] <= x1 and y0 <= X[1, 3] <= y1

    def _detect(self, context, index: int) -> Detection:
        t0 = time.perf_counter()
        obs = self.observe(context)
        t1 = time.perf_counter()
        err = ""
        try:
            grasps = tuple(g for g in self.source.grasps(obs) if isinstance(g, Grasp))
        except Exception as e:  # noqa: BLE001 - a failing source is "no grasp", recorded
            grasps, err = (), f"{type(e).__name__}: {e}"
        t2 = time.perf_counter()
        det = Detection(index, grasps, obs, context.get_time(), 1000 * (t1 - t0), 1000 * (t2 - t1),
                        getattr(self.source, "name", type(self.source).__name__), err)
        if self.keep_history:
            self.history.append(det)
        return det


def add_detector(builder, station_system, station, source, *, table_z: float = 0.0,
                 ground_truth: bool = True, table_region=None, check_period_s: float = 0.01,
                 extra: dict | None = None) -> GraspDetectorSystem:
    """Add a GraspDetectorSystem to ``builder`` wired to a station subsystem's camera ports.

    ``ground_truth`` connects ``body_poses`` and lists the station's objects, so that
    ``observation.extra["scene"]`` can be filled, which the system does only while its source is
    the oracle (``provide_scene``); the label image is always connected (the observation carries
    it, for judging; detectors must not use it).
    """
    src = as_grasp_source(source)
    scene_objects = []
    if ground_truth:
        scene_objects = [(o.spec, int(o.body.index()), o.object_id) for o in station.objects]
    det = builder.AddSystem(GraspDetectorSystem(
        src, station.intrinsics, station.X_WC, table_z=table_z, check_period_s=check_period_s,
        scene_objects=scene_objects, label_to_object_id=station.label_to_object_id(),
        table_region=table_region, extra=extra))
    builder.Connect(station_system.GetOutputPort("camera.rgb_image"), det.get_rgb_input_port())
    builder.Connect(station_system.GetOutputPort("camera.depth_image"), det.get_depth_input_port())
    builder.Connect(station_system.GetOutputPort("camera.label_image"), det.get_label_input_port())
    if ground_truth:
        builder.Connect(station_system.GetOutputPort("body_poses"), det.get_body_poses_input_port())
    return det
