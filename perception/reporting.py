"""Small reporting helpers shared by every command: aligned text tables and atomic JSON files."""

from __future__ import annotations

import json
import os
import platform
import statistics
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def print_table(title: str, rows: list[dict]) -> None:
    """Print a list of flat dicts as an aligned text table."""
    if not rows:
        print(f"{title}: (no rows)")
        return
    cols = list(rows[0])
    cells = [[_fmt(r.get(c)) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    print(title)
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths)))
    print("  ".join("-" * w for w in widths))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths)))


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` when the block ends
    without an error (removed otherwise), so an interrupted run leaves the old file or the new
    one, never half of one. The temporary name keeps the suffix (writers that go by it work)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as e:          # say the user's path, not the temporary one
        if e.filename is not None and Path(e.filename) == tmp and e.errno is not None:
            raise type(e)(e.errno, e.strerror, str(path)) from None
        raise
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


# the packages whose arithmetic a trial's outcome depends on
ENVIRONMENT_PACKAGES = ("drake", "torch", "torchvision", "onnxruntime", "numpy", "scipy",
                        "opencv-python-headless")


def run_environment() -> dict:
    """The machine and package versions a measurement ran on. Simulated picks are chaotic in the
    last bit: the same seeds gave 90 % physical on one CPU and 94 % on another (README), so a
    result file says where it came from."""
    from importlib.metadata import PackageNotFoundError, version

    def installed(name: str) -> str | None:
        try:
            return version(name)
        except PackageNotFoundError:
            return None

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"python": platform.python_version(), "platform": platform.platform(), "cpu": cpu,
            "cpu_count": os.cpu_count(), "packages": {n: installed(n) for n in ENVIRONMENT_PACKAGES}}


def write_json(path: str | Path, payload: dict, compact: bool = False) -> None:
    """Write JSON atomically; ``compact`` drops the indentation (numpy scalars become floats)."""
    text = (json.dumps(payload, separators=(",", ":"), default=float) if compact
            else json.dumps(payload, indent=2))
    write_text(path, text)


def plural(n: int, word: str, many: str | None = None) -> str:
    """'1 object', '2 objects', '0 trials' (``many``: an irregular plural)."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def median(values) -> float | None:
    """Median of the values that are not None (None when there are none)."""
    xs = [v for v in values if v is not None]
    return float(statistics.median(xs)) if xs else None
