"""A real RGB-D camera's profile: intrinsics, depth units and range, optional pose; one YAML file.

    camera_profile: 1                 # format version
    name: realsense_d415_640x480
    intrinsics: {width: 640, height: 480, fx: 615.0, fy: 615.0, cx: 319.5, cy: 239.5}
    depth:
      unit: mm                        # the unit of one step of an integer depth image: mm | m
      scale_m: 0.001                  # metres per step (optional; must agree with unit when both given)
      range_m: [0.1, 2.0]             # the camera's valid depth range, metres
    X_WC:                             # optional: the camera's pose in the world, either
      translation: [0.55, 0.0, 0.80]  #   translation (m) + rpy_deg (roll, pitch, yaw in degrees,
      rpy_deg: [180.0, 0.0, -90.0]    #   R = Rz(yaw) Ry(pitch) Rx(roll), as Drake's RollPitchYaw)
    # X_WC: [[4x4 rows]]              #   or a 4x4 homogeneous matrix

Only ``depth.scale_m`` applies to integer (16-bit) depth images; float depth (32-bit TIFF or a
float ``.npy``) is in metres. ``unit`` may also be a custom scale: give ``scale_m`` alone (e.g.
0.0001 for 0.1 mm steps) and ``unit`` is derived ("0.1mm" style names are not parsed).

:func:`load_profile` / :func:`save_profile` read and write the file (PyYAML ``safe_load``); every
error is a :class:`CameraProfileError` whose one-line message names the file and the field.
:meth:`CameraProfile.intrinsics` is the project's :class:`perception.camera.CameraIntrinsics`.
:func:`read_depth_file` decodes a depth file and says which unit it assumed, and
:func:`depth_sanity` summarises it (median, missing fraction, share outside the range) so that a
wrong scale shows at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from perception.camera import CameraIntrinsics

FORMAT_VERSION = 1
UNITS_M = {"mm": 0.001, "m": 1.0}


class CameraProfileError(ValueError):
    """A camera profile that cannot be read or makes no sense (the message names file and field)."""

    bad_input = True    # the command line prints it as one line, exit status 2


# ---- rotations ----------------------------------------------------------------------------------
def rpy_to_rotation(rpy_rad) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes X, then Y, then Z; Drake's RollPitchYaw)."""
    r, p, y = (float(v) for v in rpy_rad)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def rotation_to_rpy(R: np.ndarray) -> np.ndarray:
    """The inverse of :func:`rpy_to_rotation` (pitch in [-pi/2, pi/2])."""
    R = np.asarray(R, dtype=float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-9:          # gimbal lock: put everything in roll
        return np.array([math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0])
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def pose_from_xyz_rpy(translation, rpy_deg) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = rpy_to_rotation(np.radians(np.asarray(rpy_deg, dtype=float)))
    X[:3, 3] = np.asarray(translation, dtype=float)
    X[np.abs(X) < 1e-12] = 0.0                      # cos(90 deg) = 6e-17 -> exact zeros
    return X


# ---- the profile --------------------------------------------------------------------------------
@dataclass(frozen=True)
class CameraProfile:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale_m: float = 0.001             # metres per step of an integer depth image
    depth_range_m: tuple[float, float] = (0.1, 2.0)
    X_WC: np.ndarray | None = field(default=None, compare=False)
    name: str = ""

    def __post_init__(self) -> None:
        if self.X_WC is not None:
            X = np.array(self.X_WC, dtype=float)
            X.setflags(write=False)
            object.__setattr__(self, "X_WC", X)

    def __eq__(self, other) -> bool:
        if not isinstance(other, CameraProfile):
            return NotImplemented
        same_pose = ((self.X_WC is None and other.X_WC is None) or
                     (self.X_WC is not None and other.X_WC is not None and np.allclose(self.X_WC, other.X_WC, atol=1e-9)))
        return same_pose and self.to_dict(with_pose=False) == other.to_dict(with_pose=False)

    __hash__ = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    @property
    def depth_unit(self) -> str:
        for name, s in UNITS_M.items():
            if math.isclose(self.depth_scale_m, s, rel_tol=1e-9):
                return name
        return f"{self.depth_scale_m:g} m"

    @classmethod
    def from_intrinsics(cls, intr: CameraIntrinsics, **kw) -> "CameraProfile":
        return cls(intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy, **kw)

    def to_dict(self, with_pose: bool = True) -> dict:
        d = {"camera_profile": FORMAT_VERSION}
        if self.name:
            d["name"] = self.name
        d["intrinsics"] = {"width": int(self.width), "height": int(self.height), "fx": float(self.fx),
                           "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy)}
        depth = {"unit": self.depth_unit} if self.depth_unit in UNITS_M else {}
        depth["scale_m"] = float(self.depth_scale_m)
        depth["range_m"] = [float(self.depth_range_m[0]), float(self.depth_range_m[1])]
        d["depth"] = depth
        if with_pose and self.X_WC is not None:
            d["X_WC"] = {"translation": [float(v) for v in self.X_WC[:3, 3]],
                         "rpy_deg": [float(v) for v in np.degrees(rotation_to_rpy(self.X_WC[:3, :3]))]}
        return d


# ---- reading and writing ------------------------------------------------------------------------
def _num(src: str, where: str, v, lo: float | None = None, integer: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CameraProfileError(f"{src}: {where}: expected a number, got {v!r}")
    if not math.isfinite(v):
        raise CameraProfileError(f"{src}: {where}: expected a finite number, got {v!r}")
    if integer and int(v) != v:
        raise CameraProfileError(f"{src}: {where}: expected a whole number, got {v!r}")
    if lo is not None and v <= lo:
        raise CameraProfileError(f"{src}: {where}: expected a number > {lo:g}, got {v!r}")
    return int(v) if integer else float(v)


def _vector(src: str, where: str, v, n: int) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise CameraProfileError(f"{src}: {where}: expected a list of {n} numbers, got {v!r}")
    return [_num(src, f"{where}[{i}]", x) for i, x in enumerate(v)]


def _mapping(src: str, where: str, v) -> dict:
    if not isinstance(v, dict):
        raise CameraProfileError(f"{src}: {where}: expected a mapping, got {v!r}")
    return v


def _unknown(src: str, where: str, d: dict, known: set[str]) -> None:
    extra = sorted(set(map(str, d)) - known)
    if extra:
        raise CameraProfileError(f"{src}: {where + ': ' if where else ''}unknown field {extra[0]!r} "
                                 f"(expected {', '.join(sorted(known))})")


def _pose(src: str, v) -> np.ndarray:
    if isinstance(v, (list, tuple)):
        if len(v) not in (3, 4) or not all(isinstance(r, (list, tuple)) and len(r) == 4 for r in v):
            raise CameraProfileError(f"{src}: X_WC: expected a 4x4 matrix (or 3x4 rows), or "
                                     "{translation, rpy_deg}")
        X = np.eye(4)
        X[: len(v)] = [_vector(src, f"X_WC[{i}]", r, 4) for i, r in enumerate(v)]
        if len(v) == 4 and not np.allclose(X[3], [0, 0, 0, 1], atol=1e-9):
            raise CameraProfileError(f"{src}: X_WC[3]: expected [0, 0, 0, 1], got {X[3].tolist()}")
    else:
        d = _mapping(src, "X_WC", v)
        _unknown(src, "X_WC", d, {"translation", "rpy_deg"})
        t = _vector(src, "X_WC.translation", d.get("translation", [0.0, 0.0, 0.0]), 3)
        rpy = _vector(src, "X_WC.rpy_deg", d.get("rpy_deg", [0.0, 0.0, 0.0]), 3)
        X = pose_from_xyz_rpy(t, rpy)
    R = X[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise CameraProfileError(f"{src}: X_WC: the rotation part is not a rotation matrix")
    return X


def profile_from_dict(d, src: str = "<camera profile>") -> CameraProfile:
    """Validate a parsed profile (``src`` names the file in the messages)."""
    d = _mapping(src, "the file", d)
    _unknown(src, "", d, {"camera_profile", "name", "intrinsics", "depth", "X_WC"})
    version = d.get("camera_profile", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise CameraProfileError(f"{src}: camera_profile: format version {version!r}, this reader knows {FORMAT_VERSION}")
    name = d.get("name", "")
    if not isinstance(name, str):
        raise CameraProfileError(f"{src}: name: expected text, got {name!r}")
    if "intrinsics" not in d:
        raise CameraProfileError(f"{src}: intrinsics: missing (width, height, fx, fy, cx, cy)")
    intr = _mapping(src, "intrinsics", d["intrinsics"])
    _unknown(src, "intrinsics", intr, {"width", "height", "fx", "fy", "cx", "cy"})
    vals = {}
    for k in ("width", "height", "fx", "fy", "cx", "cy"):
        if k not in intr:
            raise CameraProfileError(f"{src}: intrinsics.{k}: missing")
        vals[k] = _num(src, f"intrinsics.{k}", intr[k], lo=0.0 if k not in ("cx", "cy") else None,
                       integer=k in ("width", "height"))
    depth = _mapping(src, "depth", d.get("depth", {}))
    _unknown(src, "depth", depth, {"unit", "scale_m", "range_m"})
    unit, scale = depth.get("unit"), depth.get("scale_m")
    if unit is not None and unit not in UNITS_M:
        raise CameraProfileError(f"{src}: depth.unit: expected one of {', '.join(UNITS_M)}, got {unit!r} "
                                 "(for another step give depth.scale_m alone)")
    if scale is not None:
        scale = _num(src, "depth.scale_m", scale, lo=0.0)
        if unit is not None and not math.isclose(scale, UNITS_M[unit], rel_tol=1e-9):
            raise CameraProfileError(f"{src}: depth.scale_m: {scale:g} m per step contradicts depth.unit "
                                     f"{unit!r} ({UNITS_M[unit]:g} m)")
    else:
        scale = UNITS_M[unit] if unit is not None else 0.001
    rng = _vector(src, "depth.range_m", depth.get("range_m", [0.1, 2.0]), 2)
    if not 0 <= rng[0] < rng[1]:
        raise CameraProfileError(f"{src}: depth.range_m: expected [near, far] with 0 <= near < far, got {rng}")
    X_WC = _pose(src, d["X_WC"]) if d.get("X_WC") is not None else None
    return CameraProfile(vals["width"], vals["height"], vals["fx"], vals["fy"], vals["cx"], vals["cy"],
                         scale, (rng[0], rng[1]), X_WC, name)


def load_profile(path: str | Path) -> CameraProfile:
    """Read a profile YAML file. Missing file: FileNotFoundError; anything else: CameraProfileError."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "camera profile not found", str(path))
    try:
        d = yaml.safe_load(path.read_text())
    except UnicodeDecodeError:
        raise CameraProfileError(f"{path}: not a text (YAML) file") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}:" if mark is not None else ""
        raise CameraProfileError(f"{path}:{where} not valid YAML ({getattr(e, 'problem', None) or e})") from None
    if d is None:
        raise CameraProfileError(f"{path}: empty file, expected a camera profile (intrinsics, depth)")
    return profile_from_dict(d, str(path))


def save_profile(profile: CameraProfile, path: str | Path) -> Path:
    """Write a profile as YAML (atomically); :func:`load_profile` reads back an equal profile."""
    import yaml

    from perception.reporting import write_text

    d = profile.to_dict()
    if profile.X_WC is not None:          # keep the exact matrix: rpy of a generic pose is lossy
        d["X_WC"] = [[float(v) for v in row] for row in profile.X_WC]
    text = "# camera profile (perception/camera_profile.py)\n" + yaml.safe_dump(d, sort_keys=False,
                                                                                  default_flow_style=None)
    write_text(path, text)
    return Path(path)


# ---- depth files --------------------------------------------------------------------------------
@dataclass(frozen=True)
class DepthReading:
    depth_m: np.ndarray        # (H, W) float32 metres, 0 = missing
    assumed: str               # what the file was taken to be, for the user


def read_depth_file(path: str | Path, scale_m: float = 0.001, source: str = "--depth-scale") -> DepthReading:
    """Decode a depth file and say which unit was assumed.

    * integer images (16-bit PNG / TIFF, or an integer ``.npy``): ``value * scale_m`` metres;
    * float images (32-bit float TIFF, float ``.npy``): metres; if the median of the valid values
      exceeds 20 they are taken as millimetres (divided by 1000), and the message says so.
    NaN / inf / <= 0 is missing (0). ``source`` names where ``scale_m`` came from.
    """
    import cv2

    from perception.detect import ImageReadError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "depth image not found", str(path))
    if path.suffix.lower() == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise ImageReadError(f"{path}: not a readable .npy depth array ({str(e).splitlines()[0]})") from None
        kind = ".npy array"
    else:
        data = np.fromfile(str(path), np.uint8)
        d = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if d is None:
            raise ImageReadError(f"cannot read depth image {path}: not a PNG/TIFF image (empty or corrupt file?)")
        kind = "image"
    if d.ndim != 2:
        raise ImageReadError(f"depth {kind} {path} has shape {d.shape}; expected one channel (H, W): a 16-bit "
                             "image in depth steps or float metres")
    if np.issubdtype(d.dtype, np.integer):
        depth = np.where(d > 0, d.astype(np.float64) * scale_m, 0.0).astype(np.float32)
        bits = d.dtype.itemsize * 8
        unit = {0.001: "millimetres"}.get(scale_m, f"{scale_m:g} m per step")
        return DepthReading(depth, f"{bits}-bit integer {kind}: {unit} (x {scale_m:g} m, from {source})")
    if not np.issubdtype(d.dtype, np.floating):
        raise ImageReadError(f"depth {kind} {path} has dtype {d.dtype}; expected integers or floats")
    f = np.where(np.isfinite(d) & (d > 0), d, 0).astype(np.float32)
    v = f[f > 0]
    bits = d.dtype.itemsize * 8
    if v.size and float(np.median(v)) > 20:
        return DepthReading(f / 1000.0, f"{bits}-bit float {kind}: millimetres (median {float(np.median(v)):.0f} "
                                        "> 20, so not metres; divided by 1000)")
    return DepthReading(f, f"{bits}-bit float {kind}: metres")


def depth_sanity(depth_m: np.ndarray, range_m: tuple[float, float] | None = None) -> dict:
    """Median valid depth, the fraction missing and (with a range) the fraction of valid pixels
    outside it; ``suspect`` is a reason to doubt the scale, or None."""
    d = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    n = d.size
    out = {"median_m": float(np.median(d[valid])) if valid.any() else None,
           "missing_fraction": float(1.0 - valid.sum() / n) if n else 1.0,
           "outside_range_fraction": None, "range_m": list(range_m) if range_m else None, "suspect": None}
    if not valid.any():
        out["suspect"] = "no valid depth at all"
        return out
    med = out["median_m"]
    if range_m is not None:
        v = d[valid]
        out["outside_range_fraction"] = float(((v < range_m[0]) | (v > range_m[1])).mean())
        if not range_m[0] <= med <= range_m[1]:
            out["suspect"] = (f"median {med:.3g} m is outside the camera's range "
                              f"{range_m[0]:g}-{range_m[1]:g} m: wrong depth scale?")
    elif not 0.05 <= med <= 20.0:
        out["suspect"] = f"median {med:.3g} m is implausible for a tabletop camera: wrong depth scale?"
    if out["suspect"] is None and out["missing_fraction"] > 0.5:
        out["suspect"] = f"{100 * out['missing_fraction']:.0f} % of the pixels have no depth"
    return out


def sanity_line(s: dict) -> str:
    """One line for the user: ``depth check: median 0.801 m, 2.1 % missing, ...``."""
    med = "none" if s["median_m"] is None else f"{s['median_m']:.3f} m"
    line = f"depth check: median {med}, {100 * s['missing_fraction']:.1f} % missing"
    if s["outside_range_fraction"] is not None:
        lo, hi = s["range_m"]
        line += f", {100 * s['outside_range_fraction']:.1f} % outside {lo:g}-{hi:g} m"
    return line + (f"  WARNING: {s['suspect']}" if s["suspect"] else "  (plausible)")
