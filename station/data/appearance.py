"""Domain randomisation for the synthetic dataset: colours, textures, lights, camera jitter, sensor noise.

What is randomised, and where:

* per scene (the render engine is built once per settled scene, Drake's VTK lights are fixed at
  construction): light count, direction, intensity and colour; background colour; table colour and
  an optional procedural table texture (``phong/diffuse_map``: VTK maps textures on the table box).
* per view (changed in the Drake context, no rebuild): each object's colour and the table colour
  (perception role replaced in the context), the camera pose (``RgbdSensor.SetX_PB``): a new
  pose per view (``sample_camera``: height, tilt, turn about the optical axis, aim point) plus a
  small jitter, or (generator v1) only the jitter around the nominal pose.
* per image (post-processing of the rendered images): exposure / gamma / white balance / sensor
  noise on RGB, a low-frequency procedural texture per object (our meshes have no UV coordinates,
  so object textures are applied in image space through the label image), and a depth-sensor noise
  model on the metric depth: disparity-like quantisation, noise growing with distance
  (sigma = a + b (z - 0.4)^2, the Kinect/RealSense axial model), stereo shadows next to depth
  steps, missing pixels at depth edges, on dark surfaces and in random speckles/blobs.

A dataset with a look (``station.data.look``, e.g. ``--look cornell``) draws these with the look's
ranges instead, aims a close-up camera at one object (``closeup_camera``), may cast shadows,
re-encodes some images as JPEG and uses the look's depth sensor (``DEPTH_SENSORS``); see
``station.data.closeups``.

Everything takes a ``numpy.random.Generator`` so the dataset stays a pure function of its seed.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from pydrake.geometry import LightParameter, Rgba

from perception.reporting import atomic_path


# ---------------------------------------------------------------------------------------------
# Colours, lights, camera
# ---------------------------------------------------------------------------------------------
def random_rgba(rng: np.random.Generator, dark_prob: float = 0.12) -> tuple[float, float, float, float]:
    """A random object colour: mostly saturated mid/bright hues, sometimes near-black or grey."""
    u = rng.random()
    if u < dark_prob:
        v = rng.uniform(0.03, 0.15)
        s = rng.uniform(0.0, 0.4)
    elif u < dark_prob + 0.15:
        v = rng.uniform(0.3, 0.95)
        s = rng.uniform(0.0, 0.12)
    else:
        v = rng.uniform(0.35, 1.0)
        s = rng.uniform(0.35, 1.0)
    r, g, b = colorsys.hsv_to_rgb(rng.random(), s, v)
    return (float(r), float(g), float(b), 1.0)


def random_table_rgba(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Table colours: wood, greys, white, and some saturated surfaces."""
    u = rng.random()
    if u < 0.35:   # wood-like
        r, g, b = colorsys.hsv_to_rgb(rng.uniform(0.05, 0.11), rng.uniform(0.3, 0.7), rng.uniform(0.35, 0.85))
    elif u < 0.75:  # greys / white / black
        v = rng.uniform(0.15, 0.95)
        r = g = b = v
        r, g, b = (float(np.clip(c + rng.normal(0, 0.02), 0, 1)) for c in (r, g, b))
    else:
        r, g, b = colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.2, 0.8), rng.uniform(0.3, 0.9))
    return (float(r), float(g), float(b), 1.0)


def random_lights(rng: np.random.Generator, elevation_deg: tuple[float, float] = (35.0, 90.0),
                  colour_spread: float = 0.08) -> list[LightParameter]:
    """1-3 directional lights from above at random elevations (``elevation_deg``) and azimuths,
    tinted warm or cool by up to ``colour_spread``, plus sometimes a camera-frame fill light
    (VTK's default headlight is replaced as soon as lights are given)."""
    lights = []
    for i in range(int(rng.integers(1, 4))):
        elev = math.radians(rng.uniform(*elevation_deg))
        az = rng.uniform(0, 2 * math.pi)
        d = np.array([math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), -math.sin(elev)])
        warm = rng.uniform(-colour_spread, colour_spread)
        color = tuple(float(np.clip(c, 0, 1)) for c in (1.0, 1.0 - abs(warm) * 0.5, 1.0 - warm))
        inten = float(rng.uniform(0.5, 1.1) if i == 0 else rng.uniform(0.15, 0.5))
        lights.append(LightParameter(type="directional", direction=d, intensity=inten,
                                     color=Rgba(*color, 1.0), frame="world"))
    if rng.random() < 0.6:
        lights.append(LightParameter(type="directional", direction=[0.0, 0.0, 1.0],
                                     intensity=float(rng.uniform(0.15, 0.45)), frame="camera"))
    return lights


def light_dict(light: LightParameter) -> dict:
    """A render light as plain JSON (type, direction, intensity, colour RGB, frame, position)."""
    c = light.color
    return {"type": light.type, "direction": [float(v) for v in light.direction],
            "intensity": float(light.intensity), "color": [c.r(), c.g(), c.b()],
            "frame": light.frame, "position": [float(v) for v in light.position]}


def random_background(rng: np.random.Generator) -> tuple[float, float, float]:
    return tuple(float(c) for c in rng.uniform(0.2, 1.0, 3))


def jitter_pose(X: np.ndarray, rng: np.random.Generator, trans_m: float = 0.01,
                rot_deg: float = 2.0) -> np.ndarray:
    """X with a small random translation (each axis N(0, trans_m)) and rotation (N(0, rot_deg))."""
    w = np.radians(rng.normal(0, rot_deg, 3))
    R, _ = cv2.Rodrigues(w.reshape(3, 1))
    out = np.array(X, dtype=float, copy=True)
    out[:3, :3] = R @ out[:3, :3]
    out[:3, 3] = out[:3, 3] + rng.normal(0, trans_m, 3)
    return out


def look_at(eye_W: np.ndarray, target_W: np.ndarray, up_W=(1.0, 0.0, 0.0), roll_rad: float = 0.0) -> np.ndarray:
    """X_WC of a camera at ``eye_W`` looking at ``target_W`` (C: +x right, +y down, +z along the
    optical axis), image "up" towards ``up_W`` (the station's camera: +x_W), then turned by
    ``roll_rad`` about its optical axis."""
    eye = np.asarray(eye_W, float)
    z = np.asarray(target_W, float) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up_W, float)
    up = up - z * (up @ z)
    if np.linalg.norm(up) < 1e-9:          # looking along up_W: any perpendicular will do
        up = np.cross(z, [0.0, 1.0, 0.0])
    y = -up / np.linalg.norm(up)
    x = np.cross(y, z)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([c * x + s * y, -s * x + c * y, z])
    X[:3, 3] = eye
    return X


def closeup_camera(rng: np.random.Generator, centre_W, extent_m: float, fx: float, short_px: int,
                   fill=(0.2, 0.5), distance_m=(0.25, 1.2), tilt_deg: float = 20.0,
                   roll_deg: float = 180.0, aim_sigma: float = 0.15) -> np.ndarray:
    """A camera pose X_WC aimed at one object: from the distance at which its largest extent
    ``extent_m`` spans a fraction (uniform in ``fill``) of the image's short side ``short_px``
    (clamped to ``distance_m``), the optical axis tilted by up to ``tilt_deg`` from the vertical,
    turned by up to +-``roll_deg``, aimed at ``centre_W`` + N(0, ``aim_sigma`` x extent) in x, y."""
    f = rng.uniform(*fill)
    d = float(np.clip(fx * extent_m / (f * short_px), *distance_m))
    tilt = math.radians(tilt_deg) * math.sqrt(rng.random())
    az = rng.uniform(-math.pi, math.pi)
    roll = math.radians(rng.uniform(-roll_deg, roll_deg))
    target = np.asarray(centre_W, float).copy()
    target[:2] += rng.normal(0, aim_sigma * extent_m, 2)
    eye = target + d * np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
    return look_at(eye, target, roll_rad=roll)


def sample_camera(rng: np.random.Generator, target_xy, height_m=(0.6, 1.0), tilt_deg: float = 18.0,
                  roll_deg: float = 180.0, target_sigma_m: float = 0.03) -> np.ndarray:
    """A random camera pose X_WC looking down at the table (z_W = 0) around ``target_xy``.

    Height above the table uniform in ``height_m``; the optical axis tilted from the vertical by
    up to ``tilt_deg`` (uniform over the cap) towards a random azimuth; turned about the optical
    axis by up to +-``roll_deg`` (the image rotates, grasp angles with it: labels are re-projected);
    the aim point ``target_xy`` + N(0, ``target_sigma_m``) per axis on the table."""
    h = rng.uniform(*height_m)
    tilt = math.radians(tilt_deg) * math.sqrt(rng.random())
    az = rng.uniform(-math.pi, math.pi)
    roll = math.radians(rng.uniform(-roll_deg, roll_deg))
    target = np.array([*(np.asarray(target_xy, float) + rng.normal(0, target_sigma_m, 2)), 0.0])
    off = h * math.tan(tilt)
    eye = target + np.array([off * math.cos(az), off * math.sin(az), h])
    return look_at(eye, target, roll_rad=roll)


# ---------------------------------------------------------------------------------------------
# Procedural textures
# ---------------------------------------------------------------------------------------------
def _smooth_noise(shape, rng: np.random.Generator, scale_px: float) -> np.ndarray:
    h, w = shape
    sh, sw = max(2, int(h / scale_px) + 2), max(2, int(w / scale_px) + 2)
    small = rng.random((sh, sw)).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def procedural_texture(rng: np.random.Generator, size: int = 256, kind: str | None = None) -> np.ndarray:
    """A float32 HxW texture in [0, 1]: wood grain, stripes, checker, marble-ish noise, or plain."""
    kind = kind or str(rng.choice(["wood", "stripes", "checker", "noise", "plain"]))
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    if kind == "wood":
        n = _smooth_noise((size, size), rng, size / 4)
        t = 0.5 + 0.5 * np.sin((xx / size * rng.uniform(8, 25) + 6 * n) * 2 * np.pi)
    elif kind == "stripes":
        a = rng.uniform(0, np.pi)
        period = rng.uniform(6, 40)
        t = (np.sin((np.cos(a) * xx + np.sin(a) * yy) / period * 2 * np.pi) > 0).astype(np.float32)
    elif kind == "checker":
        c = int(rng.integers(8, 48))
        t = (((xx // c) + (yy // c)) % 2).astype(np.float32)
    elif kind == "noise":
        t = 0.6 * _smooth_noise((size, size), rng, size / 8) + 0.4 * _smooth_noise((size, size), rng, size / 32)
    else:
        t = np.full((size, size), 0.5, np.float32)
    t = (t - t.min()) / max(float(t.max() - t.min()), 1e-6)
    return t.astype(np.float32)


def write_texture_png(path: Path, rgb: tuple[float, float, float], rng: np.random.Generator,
                      contrast: float | None = None, kind: str | None = None) -> Path:
    """A coloured procedural texture PNG (for Drake's ``phong/diffuse_map``)."""
    t = procedural_texture(rng, 256, kind)
    c = rng.uniform(0.15, 0.5) if contrast is None else contrast
    base = np.asarray(rgb[:3], np.float32)
    img = base[None, None, :] * (1 - c / 2 + c * t[..., None])
    img = np.clip(img * 255, 0, 255).astype(np.uint8)
    path = Path(path)
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return path


# ---------------------------------------------------------------------------------------------
# Image post-processing
# ---------------------------------------------------------------------------------------------
@dataclass
class RgbNoiseParams:
    exposure_range: tuple[float, float] = (0.75, 1.25)
    gamma_range: tuple[float, float] = (0.85, 1.2)
    white_balance_sigma: float = 0.05
    pixel_noise_sigma: float = 0.012       # of full scale
    object_texture_prob: float = 0.5
    object_texture_contrast: tuple[float, float] = (0.1, 0.45)
    blur_prob: float = 0.2
    blur_sigma_px: tuple[float, float] = (0.4, 1.0)
    jpeg_prob: float = 0.0                 # re-encoded as JPEG (its block artefacts) this often
    jpeg_quality: tuple[float, float] = (35.0, 95.0)


def augment_rgb(rgb: np.ndarray, label_obj: np.ndarray | None, rng: np.random.Generator,
                params: RgbNoiseParams | None = None) -> np.ndarray:
    """Exposure, gamma, white balance, per-object image-space texture and sensor noise (uint8 RGB)."""
    p = params or RgbNoiseParams()
    img = rgb[..., :3].astype(np.float32) * np.float32(1 / 255)
    h, w = img.shape[:2]
    if label_obj is not None:
        for oid in np.unique(label_obj):
            if oid == 0 or rng.random() > p.object_texture_prob:
                continue
            mask = label_obj == oid
            ys, xs = np.nonzero(mask)
            y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
            size = max(y1 - y0, x1 - x0)
            t = procedural_texture(rng, max(size, 8))[: y1 - y0, : x1 - x0]
            c = rng.uniform(*p.object_texture_contrast)
            sub = img[y0:y1, x0:x1]
            m = mask[y0:y1, x0:x1]
            sub[m] = sub[m] * (1 - c / 2 + c * t[m])[:, None]
    exposure = rng.uniform(*p.exposure_range)
    wb = 1.0 + rng.normal(0, p.white_balance_sigma, 3)
    # exposure x white balance x a slow illumination gradient (vignetting / uneven light), one
    # in-place product; then gamma, sensor noise, blur (float32 throughout, in place: this runs
    # once per image)
    g = _smooth_noise((h, w), rng, max(h, w) / 2)
    g = g * np.float32(0.24) + np.float32(0.88)
    img *= g[..., None] * (exposure * wb).astype(np.float32)
    np.clip(img, 0, 1, out=img)
    cv2.pow(img, rng.uniform(*p.gamma_range), dst=img)
    img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(p.pixel_noise_sigma)
    if rng.random() < p.blur_prob:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(*p.blur_sigma_px))
    img *= np.float32(255)
    img += np.float32(0.5)
    np.clip(img, 0, 255, out=img)
    out = img.astype(np.uint8)
    if p.jpeg_prob > 0 and rng.random() < p.jpeg_prob:
        out = jpeg_roundtrip(out, int(round(rng.uniform(*p.jpeg_quality))))
    return out


def jpeg_roundtrip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """``rgb`` (uint8 RGB) encoded as a JPEG of ``quality`` and decoded: its block artefacts."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV could not encode a JPEG")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


@dataclass(frozen=True)
class DepthNoiseParams:
    """A structured-light / active-stereo depth camera (RealSense D415-like by default;
    ``DEPTH_SENSORS`` names the models)."""

    sigma_a_m: float = 0.0012            # axial noise sigma(z) = a + b (z - 0.4)^2
    sigma_b_m: float = 0.0019
    quant_c: float = 0.0025              # disparity quantisation: step = c * z^2 (m, z in m)
    baseline_m: float = 0.055            # emitter-to-camera / stereo baseline along +x_C
    edge_threshold_m: float = 0.008      # a depth step this big is an edge
    edge_drop_prob: float = 0.55
    dark_threshold: float = 0.10         # luminance below which returns weaken
    dark_drop_prob: float = 0.7
    speckle_prob: float = 0.002
    blob_count: tuple[int, int] = (0, 4)
    blob_radius_px: tuple[int, int] = (2, 7)
    min_range_m: float = 0.16
    max_range_m: float = 2.0
    lateral_jitter_px: float = 0.5


# the depth cameras a look may name (look.DepthSensor): the Cornell images were taken with a
# Kinect (v1): a wider baseline, coarser disparity steps (1/8 px at fx 580) and a 0.4 m near limit
DEPTH_SENSORS = {
    "realsense": DepthNoiseParams(),
    "kinect": DepthNoiseParams(quant_c=0.00285, baseline_m=0.075, min_range_m=0.4,
                               edge_drop_prob=0.65, lateral_jitter_px=0.8),
}


def depth_noise(depth_m: np.ndarray, rgb: np.ndarray | None, fx: float, rng: np.random.Generator,
                params: DepthNoiseParams | None = None) -> np.ndarray:
    """Apply the sensor model to a rendered metric depth image; 0 = missing (float32, metres)."""
    p = params or DepthNoiseParams()
    z = np.array(depth_m, dtype=np.float32, copy=True)
    valid = np.isfinite(z) & (z > p.min_range_m) & (z < p.max_range_m)
    z[~valid] = 0.0
    h, w = z.shape
    zf = np.where(valid, z, np.float32(p.max_range_m))
    missing = ~valid

    # stereo shadow: pixel u is unseen by the emitter if a nearer pixel at u - s occludes it,
    # i.e. fx * b * (1 / z_near - 1 / z) >= s  (baseline along +x_C)
    fb = fx * p.baseline_m
    inv = 1.0 / zf
    for s in range(1, 12):
        near = np.empty_like(inv)
        near[:, s:] = inv[:, :-s]
        near[:, :s] = inv[:, :1]
        missing |= (near - inv) * fb >= s
    # depth edges: drop with some probability, slightly dilated
    k = np.ones((3, 3), np.uint8)
    zmax = cv2.dilate(zf, k)
    zmin = cv2.erode(zf, k)
    edge = (zmax - zmin) > p.edge_threshold_m
    edge = cv2.dilate(edge.astype(np.uint8), k, iterations=int(rng.integers(0, 2))).astype(bool)
    missing |= edge & (rng.random((h, w)) < p.edge_drop_prob)
    # dark surfaces return little light
    if rgb is not None:
        lum = (rgb[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0
        pdark = np.clip((p.dark_threshold - lum) / p.dark_threshold, 0, 1) * p.dark_drop_prob
        missing |= rng.random((h, w)) < pdark
    # speckles and blobs
    missing |= rng.random((h, w)) < p.speckle_prob
    blobs = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(p.blob_count[0], p.blob_count[1] + 1))):
        cv2.circle(blobs, (int(rng.integers(0, w)), int(rng.integers(0, h))),
                   int(rng.integers(p.blob_radius_px[0], p.blob_radius_px[1] + 1)), 1, -1)
    missing |= blobs.astype(bool)

    # lateral jitter: shift each row by a small random sub-pixel amount (edge wobble)
    if p.lateral_jitter_px > 0:
        dx = rng.normal(0, p.lateral_jitter_px, (h, 1)).astype(np.float32)
        mx = (np.arange(w, dtype=np.float32)[None, :] + dx).astype(np.float32)
        my = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, axis=1)
        zf = cv2.remap(zf, np.broadcast_to(mx, (h, w)).copy(), my, cv2.INTER_NEAREST,
                       borderMode=cv2.BORDER_REPLICATE)
    # axial noise (low-frequency component + white) and quantisation
    sigma = p.sigma_a_m + p.sigma_b_m * (zf - 0.4) ** 2
    lowf = (_smooth_noise((h, w), rng, 40) - 0.5) * 2.0
    noisy = zf + sigma * (0.8 * rng.standard_normal((h, w)).astype(np.float32) + 0.6 * lowf)
    step = p.quant_c * noisy ** 2
    noisy = np.round(noisy / step) * step
    noisy[missing] = 0.0
    return noisy.astype(np.float32)


@dataclass
class ViewAppearance:
    """What one view changes in the context: object colours, table colour, camera pose."""

    object_rgba: dict = field(default_factory=dict)   # object_id -> rgba
    table_rgba: tuple = (0.62, 0.50, 0.38, 1.0)
    X_WC: np.ndarray = field(default_factory=lambda: np.eye(4))


def sample_view(rng: np.random.Generator, object_ids, X_WC_nominal: np.ndarray,
                table_rgba=None, keep_colors: dict | None = None,
                trans_m: float = 0.01, rot_deg: float = 1.5, dark_prob: float = 0.12) -> ViewAppearance:
    """Random colours for the objects (or ``keep_colors``; near-black with ``dark_prob``), the
    table, and a jittered camera."""
    cols = {int(i): (keep_colors or {}).get(int(i)) or random_rgba(rng, dark_prob) for i in object_ids}
    return ViewAppearance(cols, table_rgba or random_table_rgba(rng),
                          jitter_pose(X_WC_nominal, rng, trans_m, rot_deg))
