"""The one range check of each number a user can give: a command-line flag and the matching
``--config`` field (StationConfig) use the same :class:`Range`, so ``scene --seed -5`` and
``scene: {seed: -5}`` are refused with the same words. Light (no Drake): the argument parsers use it.

Floats must be finite (NaN and inf fail every range); integers have an upper end (2**31 - 1 unless
given), so a huge value is refused here instead of overflowing a C type later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

INT_MAX = 2**31 - 1
SEED_MAX = 2**32 - 1          # numpy / Drake random generators take 32-bit seeds


def _num(v: float) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


@dataclass(frozen=True)
class Range:
    """Numbers of ``kind`` (int or float) with ``lo <= v <= hi`` (``lo < v`` if ``lo_open``)."""

    kind: type = float
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False

    @property
    def _hi(self) -> float | None:
        return INT_MAX if self.hi is None and self.kind is int else self.hi

    def describe(self, value: float | None = None) -> str:
        """What is expected, e.g. 'a number greater than 0', 'an integer from 0 to 10'."""
        what = "an integer" if self.kind is int else "a number"
        if self.hi is not None or (value is not None and self._hi is not None and value > self._hi):
            hi = self._hi
            if self.lo is None:
                return f"{what} of at most {_num(hi)}"
            if self.lo_open:
                return f"{what} greater than {_num(self.lo)} and at most {_num(hi)}"
            return f"{what} from {_num(self.lo)} to {_num(hi)}"
        if self.lo is None:
            return "a finite number" if self.kind is float else what
        return f"{what} {'greater than' if self.lo_open else 'of at least'} {_num(self.lo)}"

    def ok(self, v) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return False
        if self.kind is int and not isinstance(v, int):
            return False
        if isinstance(v, float) and not math.isfinite(v):
            return False
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        hi = self._hi
        return hi is None or v <= hi

    def problem(self, v) -> str | None:
        """None when ``v`` is in range, else what is wrong ('-5 is out of range: expected ...')."""
        if self.ok(v):
            return None
        if self.kind is int and (isinstance(v, bool) or not isinstance(v, int)):
            return f"expected an integer, got {v!r}"
        if self.kind is float and (isinstance(v, bool) or not isinstance(v, (int, float))):
            return f"expected a number, got {v!r}"
        if isinstance(v, float) and not math.isfinite(v):
            return f"{_num(v)} is not a finite number: expected {self.describe()}"
        return f"{_num(v)} is out of range: expected {self.describe(v)}"

    def check(self, v, name: str):
        """``v`` if in range, else ValueError('NAME: ...')."""
        why = self.problem(v)
        if why is not None:
            raise ValueError(f"{name}: {why}")
        return v

    def parse(self, text: str):
        """A command-line value: ValueError with what is wrong (argparse's types say it)."""
        try:
            v = self.kind(text.strip()) if self.kind is int else float(text)
        except (ValueError, OverflowError):
            raise ValueError(f"expected {'an integer' if self.kind is int else 'a number'}, "
                             f"got {text!r}") from None
        why = self.problem(v)
        if why is not None:
            raise ValueError(why.replace(_num(v), text.strip() or repr(text), 1))
        return v


POSITIVE = Range(float, 0.0, lo_open=True)
NON_NEGATIVE = Range(float, 0.0)
SEED = Range(int, 0, SEED_MAX)
OBJECT_COUNT = Range(int, 0, 10)              # the 0.32 m workspace holds about ten objects apart
TIME_STEP = Range(float, 0.0, 0.05, lo_open=True)
IMAGE_SIDE = Range(int, 1, 8192)
UNIT = Range(float, 0.0, 1.0)

def positive_to(hi: float) -> Range:
    return Range(float, 0.0, hi, lo_open=True)


# StationConfig's fields (``cameras.*.x``: field x of every camera) and the flags that set them (station/sim/config.py checks them all, and
# reads these before Drake's loader: its messages for a bad number do not name the field). The
# upper ends keep a value in what a table-top station can simulate (a 1e30 camera rate or
# penetration allowance is finite and still no scene).
FIELDS: dict[str, Range] = {
    "scene.count": OBJECT_COUNT,
    "scene.seed": SEED,
    "scene.object_scale": positive_to(1000.0),
    "scene.workspace_size_m": positive_to(1.0),
    "scene.drop_height_m": Range(float, 0.0, 1.0),
    "scene.settle_max_time_s": positive_to(600.0),
    "scene.settle_speed_tol": positive_to(1.0),
    "plant_config.time_step": TIME_STEP,
    "plant_config.penetration_allowance": positive_to(0.1),
    "plant_config.stiction_tolerance": positive_to(1.0),
    "cameras.*.width": IMAGE_SIDE,
    "cameras.*.height": IMAGE_SIDE,
    "cameras.*.fps": positive_to(1000.0),
    "cameras.*.clipping_near": positive_to(1000.0),
    "cameras.*.clipping_far": positive_to(1000.0),
    "cameras.*.z_near": positive_to(1000.0),
    "cameras.*.z_far": positive_to(1000.0),
    "cameras.*.capture_offset": Range(float, 0.0, 3600.0),
    "cameras.*.output_delay": Range(float, 0.0, 1.0),
    "robot.wsg_home_opening_m": positive_to(0.11),
    "robot.wsg_force_limit_n": positive_to(1000.0),
    "hardware.first_status_timeout_s": positive_to(600.0),
    "hardware.status_timeout_s": positive_to(10.0),
    "hardware.velocity_fraction": positive_to(1.0),
    "hardware.joint_margin_rad": Range(float, 0.0, 0.5),
}
