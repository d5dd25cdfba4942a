"""What several commands share: argument helpers, range-checked types, one-line errors.

Every command answers bad input the same way: one line on stderr that names the problem
(``grasp-station <command>: <file or option>: <what was expected>``), exit status 2, no
traceback, and nothing written. ``run(prog, body)`` turns the errors a user can cause
(``UsageError``, a missing or unreadable file, a bad value) into that line.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Callable

import yaml


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``prog: problem`` and exit status 2 (no usage dump)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message}\n")


# ---------------------------------------------------------------------- range-checked types
def _number(kind: type, lo: float | None, hi: float | None) -> Callable[[str], float]:
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {kind.__name__}, got {text!r}") from None
        if v != v or (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = f"{'-inf' if lo is None else lo} .. {'inf' if hi is None else hi}"
            raise argparse.ArgumentTypeError(f"{text} is out of range {rng}")
        return v

    parse.__name__ = kind.__name__
    return parse


def int_in(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """argparse type: an int in [lo, hi]."""
    return _number(int, lo, hi)


def float_in(lo: float | None = None, hi: float | None = None) -> Callable[[str], float]:
    """argparse type: a finite float in [lo, hi]."""
    return _number(float, lo, hi)


positive_int = int_in(1)
non_negative_int = int_in(0)


# ---------------------------------------------------------------------- shared options
def result_header(command: str, args: argparse.Namespace) -> dict:
    """The head of a station command's ``--json`` result: the command, its arguments and the
    machine it ran on (perception.reporting.run_environment: simulated outcomes change with it)."""
    from perception.reporting import run_environment

    return {"command": command, "args": vars(args), "environment": run_environment()}


def add_seed(p: argparse.ArgumentParser, default: int = 0) -> None:
    p.add_argument("--seed", type=non_negative_int, default=default, help=f"random seed (default {default})")


def add_json(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--json", default=default, metavar="FILE.json",
                   help="write the results here" + (f" (default {default})" if default else ""))


def add_objects(p: argparse.ArgumentParser, default: tuple[str, ...] = ("household",)) -> None:
    p.add_argument("--objects", nargs="+", default=list(default),
                   help="'household' (the ten fixed objects), 'random' (seeded shapes), 'categories' "
                        "(new instances of 16 everyday classes) or mesh files (OBJ, STL, PLY, GLB)")


def add_weights(p: argparse.ArgumentParser) -> None:
    p.add_argument("--weights", default=None,
                   help="detector checkpoint or shipped name (default: models/detector/default.pt)")


def add_viewer(p: argparse.ArgumentParser) -> None:
    p.add_argument("--meshcat", action="store_true", help="watch in Meshcat (served on localhost)")
    p.add_argument("--record", default=None, metavar="FILE.html",
                   help="save a static HTML Meshcat recording")


def add_workers(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=positive_int, default=None,
                   help="parallel processes, same results (default: the CPU count, at most 4)")


def add_ray(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the jobs as Ray tasks (pip install -e '.[cluster]'): no ADDRESS = a "
                        "local Ray instance of --workers CPUs; 'auto' = the cluster of this node; "
                        "'ray://HEAD:10001' = a remote head. Same results as without")


def ray_address(address: str | None, *conflicts: tuple[str, object]) -> str | None:
    """``--ray``'s address after checks: Ray installed (not imported here), no option that needs
    this process (``conflicts``: (option name, value) pairs, e.g. ("--meshcat", args.meshcat))."""
    if address is None:
        return None
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise UsageError("--ray: Ray is not installed; pip install -e '.[cluster]'")
    for name, value in conflicts:
        if value:
            raise UsageError(f"--ray cannot be combined with {name} (it runs in this process)")
    return address


def default_workers(requested: int | None, serial: bool = False) -> int:
    if requested is not None:
        return requested
    return 1 if serial else max(1, min(4, os.cpu_count() or 1))


# ---------------------------------------------------------------------- input checks
def existing_file(path: str | Path, what: str = "file") -> Path:
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{p}: {what} not found")
    return p


def existing_dir(path: str | Path, what: str = "directory") -> Path:
    p = Path(path)
    if not p.is_dir():
        raise UsageError(f"{p}: {what} not found")
    return p


def dataset_args(data: str | Path, object_map: str | Path | None = None) -> Path:
    """``--data`` (an existing dataset directory) and ``--object-map`` (an existing file, if given)."""
    d = existing_dir(data, "dataset directory")
    if object_map:
        existing_file(object_map, "object map")
    return d


def output_file(path: str | Path) -> Path:
    """An output file path: its parent may be created, it must not be a directory."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{p}: is a directory, expected an output file path")
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise UsageError(f"{p}: {parent} is a file, expected a directory")
    return p


def output_dir(path: str | Path) -> Path:
    """An output directory: it may exist (as a directory) or be created."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{p}: is a file, expected an output directory")
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise UsageError(f"{p}: {parent} is a file, expected a directory")
    return p


def load_station_config(path: str | None):
    """The StationConfig of ``--config`` (or the default); errors become UsageError."""
    from station.sim.config import StationConfig

    if path is None:
        return StationConfig()
    existing_file(path, "station config")
    try:
        return StationConfig.from_yaml(path)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise UsageError(f"{path}:{where} not valid YAML ({getattr(e, 'problem', e)})") from None
    except (TypeError, ValueError, RuntimeError) as e:
        raise UsageError(str(e).splitlines()[0]) from None


# ---------------------------------------------------------------------- running a command
class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that cleanup runs (worker processes stopped)."""


def _terminate(signum, frame):
    raise Terminated()


def run(prog: str, body: Callable[[], int | None]) -> int:
    """Run a command's body; a user error is one line on stderr and exit status 2.

    SIGTERM (``kill``, a scheduler's stop) ends the command like Ctrl-C does: ``finally`` blocks
    run, so worker pools stop their processes instead of leaving them orphaned (exit status 143)."""
    import signal
    import threading

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main else None
    try:
        return int(body() or 0)
    except Terminated:
        print(f"{prog}: terminated", file=sys.stderr)
        return 143
    except UsageError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as e:
        name = getattr(e, "filename", None)
        print(f"{prog}: {name + ': ' if name else ''}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)


def objects_arg(values: list[str]):
    """``--objects`` as the library takes it: 'household' / 'random', or a list of mesh files."""
    if values in (["household"], ["random"], ["categories"]):
        return values[0]
    for v in values:
        if v in ("household", "random", "categories"):
            raise UsageError(f"--objects: {v!r} cannot be mixed with mesh paths")
        existing_file(v, "mesh file")
    return list(values)


def detector_weights(weights: str | None) -> str | None:
    """Check ``--weights`` (or that the shipped weights exist) before anything is built."""
    from perception.detector import DEFAULT_WEIGHTS

    if weights is None:
        if not DEFAULT_WEIGHTS.is_file():
            raise UsageError(f"{DEFAULT_WEIGHTS}: the shipped detector weights are missing; train "
                             "them ('grasp-station train'), pass --weights, or use another --source")
        return None
    existing_file(weights, "detector weights")
    return weights


def start_viewer(meshcat: bool, record: str | None):
    """A Meshcat server on localhost when watching or recording, else None."""
    if not (meshcat or record):
        return None
    if record:
        output_file(record)
    from station.sim.meshcat import start_meshcat

    viewer = start_meshcat()
    print(f"Meshcat: {viewer.web_url()}", file=sys.stderr, flush=True)
    return viewer


# ---------------------------------------------------------------------- sub-command dispatch
Commands = dict[str, tuple[str, str]]   # name -> (module with main(argv), one-line help)


def dispatch(prog: str, commands: Commands, argv: list[str]) -> int:
    """``prog <command> [options]``: import the command's module only when it runs (so e.g.
    ``train`` never loads Drake) and call its ``main(argv)``."""
    import importlib

    width = max(map(len, commands))
    usage = "\n".join([f"usage: {prog} <command> [options]", "", "commands:",
                       *(f"  {n:<{width}}  {h}" for n, (_, h) in commands.items()), "",
                       f"Run '{prog} <command> --help' for a command's options."])
    if not argv or argv[0] in ("-h", "--help"):
        print(usage)
        return 0
    name, rest = argv[0], argv[1:]
    if name not in commands:
        print(f"{prog}: unknown command {name!r}; choose from {', '.join(commands)}", file=sys.stderr)
        return 2
    try:
        return int(importlib.import_module(commands[name][0]).main(rest) or 0)
    except SystemExit as e:          # argparse: --help (0) or a refused option (2)
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
