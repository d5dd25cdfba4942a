"""What the camera of a generated dataset sees: the capture conditions behind ``dataset --look``.

``--look station`` (the default) is the generator as it always was: small objects on a table seen
from 0.6-1.0 m (``generate.Engine``), and a dataset made with it records no look at all, so its
bytes stay those of earlier code. ``--look cornell`` is a :class:`Look`: close-ups like the
Cornell grasping dataset's (one object filling a fifth to a half of the image's short side, seen
from near above), mostly single-object scenes, a plain board on a floor, harder light, shadows and
a consumer camera's exposure, white balance, blur, JPEG artefacts and a Kinect's depth. Its
settings are recorded in the dataset's manifest and card; ``--randomise NAME=VALUE`` changes one
(ablations: ``--randomise shadow_prob=0``). Only what the camera sees changes: the labels are the
labeller's, re-projected into each view as before; a look only draws their jaw side by the
convention of the images it imitates (``jaw_side_fraction``, ``jaw_per_opening``).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from typing import Callable


class LookName(str, enum.Enum):
    STATION = "station"
    CORNELL = "cornell"


class DepthSensor(str, enum.Enum):
    """The depth camera's noise model (``appearance.DEPTH_SENSORS``)."""

    REALSENSE = "realsense"
    KINECT = "kinect"


@dataclass(frozen=True)
class Look:
    """The randomisation of one look; every range is (low, high), drawn uniformly."""

    name: str = LookName.CORNELL.value
    # camera: per scene a focal length (the field of view), per view one object on the table is
    # aimed at from the distance that makes its largest extent this fraction of the short side
    fill_fraction: tuple[float, float] = (0.2, 0.5)
    focal_px: tuple[float, float] = (520.0, 640.0)
    distance_m: tuple[float, float] = (0.25, 1.2)      # the distance is clamped to this
    tilt_deg: float = 20.0                             # optical axis from the vertical, at most
    roll_deg: float = 180.0                            # turn about the optical axis, at most +-
    aim_sigma: float = 0.15                            # aim offset, a fraction of the object extent
    # scene: probability of 0, 1, 2, ... objects (single-object close-ups and some clutter)
    objects_p: tuple[float, ...] = (0.0, 0.7, 0.1, 0.1, 0.1)
    # objects: near-black colours this often (real household objects are often black; the
    # station's views: 0.12), the other colours as the station's
    dark_object_prob: float = 0.25
    # surfaces, painted in image space over the rendered table (its shading kept): a plain board
    # under the aimed object on a textured floor, a textured wall where nothing was rendered
    board_prob: float = 0.7
    board_side_m: tuple[float, float] = (0.2, 0.6)
    wall_prob: float = 0.5
    # lights (per scene): elevation of the directional lights, colour spread (warm / cool), shadows
    light_elevation_deg: tuple[float, float] = (20.0, 90.0)
    light_colour_spread: float = 0.25
    shadow_prob: float = 0.5
    # the camera's image pipeline (per image; the names of appearance.RgbNoiseParams)
    exposure_range: tuple[float, float] = (0.55, 1.5)
    gamma_range: tuple[float, float] = (0.8, 1.25)
    white_balance_sigma: float = 0.1
    pixel_noise_sigma: float = 0.015
    blur_prob: float = 0.35
    blur_sigma_px: tuple[float, float] = (0.4, 1.5)
    jpeg_prob: float = 0.6
    jpeg_quality: tuple[float, float] = (35.0, 95.0)
    depth_sensor: str = DepthSensor.KINECT.value
    # the drawn rectangles' jaw side (only the drawing: which grasps, where, how wide stay the
    # labeller's): ``jaw_side_fraction`` of the image's short side + ``jaw_per_opening`` of the
    # drawn opening, the convention of Cornell's annotators (a least-squares fit to the jaw sides of
    # the object-wise training labels of cornell-aug224: SIM_RGB_MODEL_CARD.md); both 0: the projected
    # finger width, as the station's views and the looks made before it draw it
    jaw_side_fraction: float = 0.045
    jaw_per_opening: float = 0.28

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """ValueError naming the setting and what it expects."""
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple) and not all(_finite(x) for x in v):
                raise ValueError(f"{f.name}: expected finite numbers, got {v!r}")
            if isinstance(v, float) and not _finite(v):
                raise ValueError(f"{f.name}: expected a finite number, got {v!r}")
        for name in ("fill_fraction", "focal_px", "distance_m", "board_side_m", "light_elevation_deg",
                     "exposure_range", "gamma_range", "blur_sigma_px", "jpeg_quality"):
            lo, hi = _pair(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name}: expected 0 < low <= high, got {getattr(self, name)!r}")
        for name in ("board_prob", "wall_prob", "shadow_prob", "blur_prob", "jpeg_prob", "dark_object_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name}: expected a probability from 0 to 1, got {getattr(self, name)!r}")
        if self.fill_fraction[1] > 1:
            raise ValueError(f"fill_fraction: expected at most 1, got {self.fill_fraction!r}")
        if self.light_elevation_deg[1] > 90 or self.jpeg_quality[1] > 100:
            raise ValueError("light_elevation_deg: at most 90; jpeg_quality: at most 100")
        p = self.objects_p
        if len(p) < 2 or min(p) < 0 or sum(p[1:]) <= 0:
            raise ValueError(f"objects_p: expected probabilities of 0, 1, 2, ... objects with some "
                             f"weight on 1 or more, got {p!r}")
        if self.depth_sensor not in {s.value for s in DepthSensor}:
            raise ValueError(f"depth_sensor: one of {', '.join(s.value for s in DepthSensor)}, "
                             f"got {self.depth_sensor!r}")
        for name in ("tilt_deg", "roll_deg", "aim_sigma", "white_balance_sigma", "pixel_noise_sigma",
                     "light_colour_spread", "jaw_side_fraction", "jaw_per_opening"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    def jaw_rule(self, width_px: int, height_px: int) -> Callable[[float], float] | None:
        """The drawn jaw side in pixels as a function of the drawn opening for an image of this
        size; None where the look draws the projected finger width."""
        if self.jaw_side_fraction == 0 and self.jaw_per_opening == 0:
            return None
        base = self.jaw_side_fraction * min(width_px, height_px)
        return lambda opening_px: base + self.jaw_per_opening * opening_px

    @classmethod
    def from_dict(cls, d: dict) -> Look:
        # a manifest from before the jaw settings: those looks drew the finger width
        d = {"jaw_side_fraction": 0.0, "jaw_per_opening": 0.0, **d}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _pair(look: Look, name: str) -> tuple[float, float]:
    v = getattr(look, name)
    if len(v) != 2:
        raise ValueError(f"{name}: expected two numbers (low, high), got {v!r}")
    return v


CORNELL = Look()


def look_preset(name: str) -> Look | None:
    """The Look of ``--look NAME`` (None for "station": today's generator, nothing recorded)."""
    return None if LookName(name) is LookName.STATION else CORNELL


def with_settings(look: Look, settings: list[str]) -> Look:
    """``look`` with ``NAME=VALUE`` settings applied (a range as ``LOW,HIGH``); ValueError naming
    the setting for an unknown name or a value of the wrong kind or range."""
    fields = {f.name: f for f in dataclasses.fields(Look) if f.name != "name"}
    changes: dict = {}
    for item in settings:
        name, sep, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in fields:
            raise ValueError(f"{item!r}: expected NAME=VALUE with NAME one of {', '.join(fields)}")
        if name in changes:
            raise ValueError(f"{name}: given twice")
        current = getattr(look, name)
        try:
            if isinstance(current, tuple):
                value = tuple(float(x) for x in text.split(","))
            elif isinstance(current, str):
                value = text.strip()
            else:
                value = float(text)
        except ValueError:
            raise ValueError(f"{name}: expected {'numbers LOW,HIGH' if isinstance(current, tuple) else 'a number'}, "
                             f"got {text!r}") from None
        changes[name] = value
    return dataclasses.replace(look, **changes) if changes else look
