"""A look's views (``station.data.look``): its render settings per scene, its close-up camera per
view and its camera images per sample. The generator calls these only for a dataset with a look;
today's default views do not pass through here."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.geometry import RenderEngineVtkParams
from pydrake.systems.sensors import CameraConfig

from perception.camera import CameraIntrinsics
from station.data import appearance as ap
from station.data.look import Look
from station.data.surfaces import paint_surfaces

HORIZONTAL_DIRECTIONS = np.stack([np.cos(np.linspace(0, np.pi, 12, endpoint=False)),
                                  np.sin(np.linspace(0, np.pi, 12, endpoint=False))], axis=1)


def set_scene_camera(camera: CameraConfig, look: Look, rng: np.random.Generator) -> None:
    """The look's per-scene camera settings on ``camera``: lights, shadows, focal length."""
    lights = ap.random_lights(rng, look.light_elevation_deg, look.light_colour_spread)
    camera.renderer_class = RenderEngineVtkParams(lights=lights,
                                                  cast_shadows=bool(rng.random() < look.shadow_prob))
    fx = float(rng.uniform(*look.focal_px))
    camera.focal = CameraConfig.FocalLength(x=fx, y=fx)


def object_extent(points_B: np.ndarray, X_WO: np.ndarray) -> tuple[np.ndarray, float]:
    """(centre of the bounding box in W, largest horizontal extent in m) of an object at X_WO."""
    pts = points_B @ np.asarray(X_WO)[:3, :3].T + np.asarray(X_WO)[:3, 3]
    lo, hi = pts.min(0), pts.max(0)
    proj = pts[:, :2] @ HORIZONTAL_DIRECTIONS.T
    return (lo + hi) / 2, float((proj.max(0) - proj.min(0)).max())


def aim_camera(rng: np.random.Generator, look: Look, station, on_table,
               intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """(X_WC, aimed object's centre in W): a close-up of one object on the table, drawn
    uniformly; the workspace centre from 0.6 m when the table is empty."""
    if not on_table:
        centre = np.array([*station.config.scene.workspace_center, 0.0])
        return ap.closeup_camera(rng, centre, 0.3, intr.fx, min(intr.width, intr.height), (0.5, 0.5),
                                 look.distance_m, look.tilt_deg, look.roll_deg, 0.0), centre
    points = {o.object_id: o.points_B for o in station.objects}
    spec, X_WO = on_table[int(rng.integers(len(on_table)))]
    centre, extent = object_extent(points[spec.object_id], X_WO)
    X = ap.closeup_camera(rng, centre, extent, intr.fx, min(intr.width, intr.height), look.fill_fraction,
                          look.distance_m, look.tilt_deg, look.roll_deg, look.aim_sigma)
    return X, centre


def rgb_params(look: Look) -> ap.RgbNoiseParams:
    """The look's camera image pipeline: its settings of augment_rgb's parameters, by name."""
    names = {f.name for f in dataclasses.fields(ap.RgbNoiseParams)} & {f.name for f in dataclasses.fields(look)}
    return ap.RgbNoiseParams(**{n: getattr(look, n) for n in names})


def camera_images(look: Look, cap, label: np.ndarray, table_rgba, centre_W, intr: CameraIntrinsics,
                  X_WC: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(RGB uint8, depth m float32 with 0 = missing) of one view as the look's camera gives them:
    surfaces painted, the image pipeline, the depth sensor's noise."""
    painted = paint_surfaces(cap.rgb, label, cap.depth_m, intr, X_WC, table_rgba, centre_W[:2], rng,
                             look.board_prob, look.board_side_m, look.wall_prob)
    rgb = ap.augment_rgb(painted, label, rng, rgb_params(look))
    depth = ap.depth_noise(np.nan_to_num(cap.depth_m, nan=0.0), painted, intr.fx, rng,
                           ap.DEPTH_SENSORS[look.depth_sensor])
    return rgb, depth
