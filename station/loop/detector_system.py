"""The grasp detector as a Drake ``LeafSystem``: camera images in, ranked grasps out, on request.

``GraspDetectorSystem(source, intrinsics, X_WC)`` wraps any grasp source of
``planning.grasp_source`` (the learned detector through ``station.loop.detector_source``, the oracle, the
geometric baseline, a ``StaticGraspSource``) or a bare ``perception.detector.Detector`` (wrapped in
a ``DetectorGraspSource``).

Ports
=====

=====================  ====  ===========================================================================
``rgb_image``          in    abstract ``ImageRgba8U`` (connect ``camera.rgb_image``)
``depth_image``        in    abstract ``ImageDepth32F``, metres (connect ``camera.depth_image``)
``capture_request``    in    vector(1): a counter; each increase asks for one capture + detection
``label_image``        in    optional abstract ``ImageLabel16I`` (ground truth: for judging only)
``body_poses``         in    optional abstract list of RigidTransform (ground truth: oracle only)
``ground_truth``       in    optional abstract ``GroundTruth`` (fixed by a trial: scene + labels)
``grasps``             out   abstract ``list[Grasp]``: the latest detection, ranked best first
``detection``          out   abstract ``Detection``: grasps + observation + timings + capture index
=====================  ====  ===========================================================================

The system does *not* run every simulation step. A periodic unrestricted update (``check_period_s``,
default 10 ms) compares ``capture_request`` with the index of the last capture it served; only when
the request is newer does it evaluate the image inputs (the renderer runs only then), call the
source, and append a new ``Detection`` to its abstract state (``history(context)``; the last one
is on the outputs). Outside a simulation (notebooks, tests) ``detect_now(context)`` does the same at
once. The latency of every capture is recorded: ``capture_ms`` (rendering/reading the images),
``detect_ms`` (the grasp source), both in wall time.

The grasp source is an abstract *parameter* of the system (``set_source(context, source)``): a
fresh context has the constructor's source, and a harness can swap it per run without rebuilding.

Ground truth goes only to a source with ``needs_ground_truth`` (the oracle): the ``ground_truth``
input's value if it has one (a trial fixes the scene and labels it judges with), else a
``GroundTruth`` of the objects still on the table, from ``body_poses`` and ``scene_objects``
(``[(spec, body_index, object_id), ...]``). A real sensor has no such inputs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

# perception.detector imports torch + torchvision, which import torch._dynamo -> triton (LLVM).
# Loading triton after Drake's VTK renderer has rendered segfaults the process (measured: render,
# then `import torch._dynamo`). Import it here, before any station is built, so that a detector can
# be loaded at any time later in the process (e.g. a source comparison: oracle, then detector).
import perception.detector  # noqa: F401
from perception.grasp import Grasp
from planning.grasp_source import GraspSource, Observation, needs_ground_truth
from station.labels.oracle import GroundTruth
from station.loop.detector_source import DetectorGraspSource
from station.sim.placement import map_labels
from station.sim.values import Immutable


@dataclass(frozen=True, eq=False)
class Detection(Immutable):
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


@dataclass(frozen=True, eq=False)
class SourceParameter(Immutable):
    """The grasp source, held in the context (a parameter, not copied with it)."""

    source: Any = None


@dataclass(frozen=True, eq=False)
class DetectionLog(Immutable):
    """The detector's state: every capture served, oldest first (only the last with keep_history=False)."""

    detections: tuple = ()

    @property
    def last(self) -> Detection:
        return self.detections[-1] if self.detections else EMPTY_DETECTION


def as_grasp_source(source: Any) -> GraspSource:
    """A GraspSource as is; a ``perception.detector.Detector`` wrapped in a DetectorGraspSource."""
    if hasattr(source, "grasps") and callable(source.grasps):
        return source
    if hasattr(source, "detect") and callable(source.detect):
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
                 keep_history: bool = True, gripper=None):
        super().__init__()
        self.set_name("grasp_detector")
        self.intrinsics = intrinsics
        self.X_WC = np.asarray(X_WC, dtype=float)
        self.table_z = float(table_z)
        self.scene_objects = list(scene_objects or [])
        self.label_to_object_id = dict(label_to_object_id or {})
        # (xmin, xmax, ymin, ymax) of "still on the table" for the oracle's scene list
        self.table_region = table_region
        self.keep_history = keep_history
        self.gripper = gripper              # the station's, for the oracle's ground truth

        self._rgb = self.DeclareAbstractInputPort("rgb_image", AbstractValue.Make(ImageRgba8U()))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self._request = self.DeclareVectorInputPort("capture_request", 1)
        self._label = self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I()))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._truth = self.DeclareAbstractInputPort("ground_truth", AbstractValue.Make(GroundTruth()))
        self._source = self.DeclareAbstractParameter(
            AbstractValue.Make(SourceParameter(as_grasp_source(source))))
        self._state = self.DeclareAbstractState(AbstractValue.Make(DetectionLog()))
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

    def get_ground_truth_input_port(self):
        return self._truth

    def get_grasps_output_port(self):
        return self.GetOutputPort("grasps")

    def get_detection_output_port(self):
        return self.GetOutputPort("detection")

    def _calc_grasps(self, context, value):
        value.set_value(list(self._log(context).last.grasps))

    def _calc_detection(self, context, value):
        value.set_value(self._log(context).last)

    # ---- the source (a parameter) ----------------------------------------------------------------
    def source(self, context) -> GraspSource:
        return context.get_abstract_parameter(int(self._source)).get_value().source

    def set_source(self, context, source: Any) -> None:
        """Use ``source`` (a GraspSource or a Detector) in this context from now on."""
        context.get_mutable_abstract_parameter(int(self._source)).set_value(
            SourceParameter(as_grasp_source(source)))

    # ---- the capture -----------------------------------------------------------------------------
    def _log(self, context) -> DetectionLog:
        return context.get_abstract_state(int(self._state)).get_value()

    def last_detection(self, context) -> Detection:
        return self._log(context).last

    def history(self, context) -> tuple:
        """Every capture served in this context (only the last with keep_history=False)."""
        return self._log(context).detections

    def _requested(self, context) -> int:
        if not self._request.HasValue(context):
            return 0
        return int(round(float(self._request.Eval(context)[0])))

    def _logged(self, context, det: Detection) -> DetectionLog:
        kept = self._log(context).detections if self.keep_history else ()
        return DetectionLog(kept + (det,))

    def _on_tick(self, context, state):
        req = self._requested(context)
        if req <= self.last_detection(context).index:
            return EventStatus.DidNothing()
        det = self._detect(context, req)
        state.get_mutable_abstract_state(int(self._state)).set_value(self._logged(context, det))
        return EventStatus.Succeeded()

    def detect_now(self, context, index: int | None = None) -> Detection:
        """Capture + detect at this context's state now (outside a simulation); stores and returns it."""
        last = self.last_detection(context)
        det = self._detect(context, last.index + 1 if index is None else int(index))
        context.get_mutable_abstract_state(int(self._state)).set_value(self._logged(context, det))
        return det

    def observe(self, context, source: GraspSource | None = None) -> Observation:
        """The Observation of the current images (renders them), with ground truth only for a
        source that needs it."""
        rgba = self._rgb.Eval(context).data
        rgb = np.ascontiguousarray(rgba[..., :3]).copy()
        depth = depth_image_to_array(self._depth.Eval(context))
        label = None
        if self._label.HasValue(context):
            label = map_labels(self._label.Eval(context).data[..., 0], self.label_to_object_id)
        source = self.source(context) if source is None else source
        truth = self._ground_truth(context) if needs_ground_truth(source) else None
        return Observation(rgb, depth, self.intrinsics, self.X_WC, label, self.table_z,
                           context.get_time(), truth)

    def _ground_truth(self, context) -> GroundTruth | None:
        if self._truth.HasValue(context):
            return self._truth.Eval(context)
        if not (self.scene_objects and self._poses.HasValue(context)):
            return None
        poses = self._poses.Eval(context)
        scene = []
        for spec, body_index, _oid in self.scene_objects:
            X = poses[int(body_index)].GetAsMatrix4()
            if self._on_table(X):
                scene.append((spec, X))
        return GroundTruth(tuple(scene), gripper=self.gripper)

    def _on_table(self, X) -> bool:
        if X[2, 3] < self.table_z - 0.02:
            return False
        if self.table_region is None:
            return True
        x0, x1, y0, y1 = self.table_region
        return x0 <= X[0, 3] <= x1 and y0 <= X[1, 3] <= y1

    def _detect(self, context, index: int) -> Detection:
        source = self.source(context)
        t0 = time.perf_counter()
        obs = self.observe(context, source)
        t1 = time.perf_counter()
        err = ""
        try:
            grasps = tuple(g for g in source.grasps(obs) if isinstance(g, Grasp))
        except Exception as e:  # noqa: BLE001 - a failing source is "no grasp", recorded
            grasps, err = (), f"{type(e).__name__}: {e}"
        t2 = time.perf_counter()
        return Detection(index, grasps, obs, context.get_time(), 1000 * (t1 - t0), 1000 * (t2 - t1),
                         getattr(source, "name", type(source).__name__), err)


def add_detector(builder, station_system, station, source, *, table_z: float = 0.0,
                 ground_truth: bool = True, table_region=None,
                 check_period_s: float = 0.01) -> GraspDetectorSystem:
    """Add a GraspDetectorSystem to ``builder`` wired to a station subsystem's camera ports.

    ``ground_truth`` connects ``body_poses`` and lists the station's objects, so that a source
    that needs ground truth (the oracle) can be given the objects on the table; the label image is
    always connected (the observation carries it, for judging; detectors must not use it).
    """
    src = as_grasp_source(source)
    scene_objects = []
    if ground_truth:
        scene_objects = [(o.spec, int(o.body.index()), o.object_id) for o in station.objects]
    det = builder.AddSystem(GraspDetectorSystem(
        src, station.intrinsics, station.X_WC, table_z=table_z, check_period_s=check_period_s,
        scene_objects=scene_objects, label_to_object_id=station.label_to_object_id(),
        table_region=table_region, gripper=station.gripper))
    camera = station.config.detector_camera
    builder.Connect(station_system.GetOutputPort(f"{camera}.rgb_image"), det.get_rgb_input_port())
    builder.Connect(station_system.GetOutputPort(f"{camera}.depth_image"), det.get_depth_input_port())
    builder.Connect(station_system.GetOutputPort(f"{camera}.label_image"), det.get_label_input_port())
    if ground_truth:
        builder.Connect(station_system.GetOutputPort("body_poses"), det.get_body_poses_input_port())
    return det
