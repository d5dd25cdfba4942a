"""What several commands share: argument helpers, range-checked types, one-line errors.

Every command answers bad input the same way: one line on stderr that names the problem
(``grasp-station <command>: <file or option>: <what was expected>``), exit status 2, no
traceback, and nothing written. ``run(prog, body)`` is the one place that turns the errors a user
can cause into that line: ``UsageError``, a missing or unreadable file, an error class marked
``bad_input = True`` (a corrupt dataset file, checkpoint, image or camera profile), a ``SystemExit``
carrying a message (Drake's checks raise those); Ctrl-C is exit status 130 and one line
(``dispatch`` too, while a command's modules are still importing). Numbers are checked by the
parser with the ranges of station/sim/limits.py (the same ones ``--config`` fields get); output
paths are checked for writability before any work starts (``output_file`` / ``output_dir``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Callable

from perception.reporting import plural  # noqa: F401  (the commands' '1 object', '2 objects')
from station.sim.limits import FIELDS, NON_NEGATIVE, POSITIVE, SEED, Range


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``prog: problem`` and exit status 2 (no usage dump); an
    empty value of a text or path option is refused here (``--json ''`` would silently write
    nothing, ``--depth ''`` would run without depth); the help is printed without
    reStructuredText's double backticks (the descriptions are docstrings)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message}\n")

    def _get_value(self, action, arg_string):
        if action.type is None and not action.choices and not arg_string.strip():
            self.error(f"argument {argparse._get_action_name(action)}: an empty value was given, "
                       f"expected {action.metavar or 'a path or a name'}")
        return super()._get_value(action, arg_string)

    def format_help(self) -> str:
        return super().format_help().replace("``", "")

    def format_usage(self) -> str:
        return super().format_usage().replace("``", "")


# ---------------------------------------------------------------------- range-checked types
def range_type(r: Range) -> Callable[[str], float]:
    """argparse type: a number in the Range ``r`` (station/sim/limits.py); ``.range`` is ``r``."""
    def parse(text: str):
        try:
            return r.parse(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = r.kind.__name__
    parse.range = r
    return parse


def int_in(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """argparse type: an int in [lo, hi] (hi: 2**31 - 1 unless given)."""
    return range_type(Range(int, lo, hi))


def float_in(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite float in [lo, hi] (``lo_open``: greater than lo)."""
    return range_type(Range(float, lo, hi, lo_open))


def field_type(name: str) -> Callable[[str], float]:
    """argparse type of the flag that sets StationConfig field ``name`` ('scene.seed'): the
    field's own range, so the flag and ``--config`` refuse the same values."""
    return range_type(FIELDS[name])


positive_int = int_in(1)
non_negative_int = int_in(0)
positive_float = range_type(POSITIVE)
non_negative_float = range_type(NON_NEGATIVE)
seed_int = range_type(SEED)


# ---------------------------------------------------------------------- shared options
def result_header(command: str, args: argparse.Namespace) -> dict:
    """The head of a station command's ``--json`` result: the command, its arguments and the
    machine it ran on (perception.reporting.run_environment: simulated outcomes change with it)."""
    from perception.reporting import run_environment

    return {"command": command, "args": vars(args), "environment": run_environment()}


def add_seed(p: argparse.ArgumentParser, default: int = 0) -> None:
    p.add_argument("--seed", type=seed_int, default=default, help=f"random seed (default {default})")


def no_duplicates(option: str, values, what: str = "value") -> list:
    """``values`` of a list option, refused when one is given twice (it would be run, or
    pooled, twice as if it were independent work)."""
    values = list(values)
    twice = sorted({str(v) for v in values if values.count(v) > 1})
    if twice:
        raise UsageError(f"{option} {' '.join(map(str, values))}: {what} {', '.join(twice)} given "
                         "twice (the same work twice, counted as independent); give each once")
    return values


def add_json(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--json", default=default, metavar="FILE.json",
                   help="write the results here" + (f" (default {default})" if default else ""))


def add_objects(p: argparse.ArgumentParser, default: tuple[str, ...] | None = ("household",)) -> None:
    """``--objects``; ``default`` None: the ``--config``'s ``scene.objects`` (household unless set),
    read with :func:`config_objects`."""
    p.add_argument("--objects", nargs="+", default=list(default) if default else None,
                   help="'household' (the ten fixed objects), 'random' (seeded shapes), 'categories' "
                        "(new instances of 16 everyday classes) or mesh files (OBJ, STL, PLY, GLB)"
                        + ("" if default else "; default: --config's scene.objects, else household"))


def config_objects(values: list[str] | None, cfg, config_path: str | None):
    """``--objects`` when given, else the config's ``scene.objects``, checked as :func:`objects_arg`
    checks the flag (an error names the file and the field)."""
    if values is not None:
        return objects_arg(values)
    return objects_arg(cfg.scene.objects, f"{config_path}: scene.objects" if config_path else "--objects")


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
def _given(path: str | Path, what: str) -> Path:
    if str(path).strip() == "":
        raise UsageError(f"{what}: an empty path was given")
    return Path(path)


def existing_file(path: str | Path, what: str = "file") -> Path:
    p = _given(path, what)
    if p.is_dir():
        raise UsageError(f"{p}: is a directory, expected a {what}")
    if not p.is_file():
        raise UsageError(f"{p}: {what} not found")
    if not os.access(p, os.R_OK):
        raise UsageError(f"{p}: {what} is not readable")
    return p


def existing_dir(path: str | Path, what: str = "directory") -> Path:
    p = _given(path, what)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{p}: is a file, expected a {what}")
    if not p.is_dir():
        raise UsageError(f"{p}: {what} not found")
    return p


def dataset_args(data: str | Path, object_map: str | Path | None = None) -> Path:
    """``--data`` (an existing dataset directory) and ``--object-map`` (an existing file, if given)."""
    d = existing_dir(data, "dataset directory")
    if object_map is not None:
        existing_file(object_map, "object map")
    return d


def data_part(ds, data, part: str, verb: str = "evaluate") -> None:
    """A dataset part a command would evaluate or train on: refused when it has no images or no
    labels (a table of a miss rate 1 over nothing, or a network fitted to nothing, is not an
    answer); annotation lines the loader skipped are said in one line."""
    if len(ds) == 0:
        raise UsageError(f"{data}: no images in the {part}: nothing to {verb} (a smaller dataset, "
                         "or another --split / --part?)")
    scan = getattr(ds, "scan", None)
    if scan is None:
        return
    skipped = scan.skipped_line(data)
    if scan.labels == 0:
        why = f" ({skipped.split(': ', 1)[1]})" if skipped else ""
        raise UsageError(f"{data}: no labels (positive grasps) in the {plural(len(ds), 'image')} of "
                         f"the {part}{why}: nothing to {verb}")
    if skipped:
        note(skipped)


def shown_path(path: str | Path) -> str:
    """A path as a user reads it: relative to the working directory or the project, if inside."""
    p = Path(path)
    for base in (Path.cwd(), Path(__file__).resolve().parents[2]):
        try:
            return str(p.resolve().relative_to(base.resolve()))
        except ValueError:
            continue
    return str(p)


def _writable(p: Path, target: Path) -> None:
    """Refuse ``p`` unless a file can be created where it goes: in ``target`` (its directory, or
    the nearest existing one above, where the missing ones would be made). Tried for real (a
    temporary file made and removed), so a read-only mount, /proc or a full quota shows now, not
    after the work."""
    import tempfile

    d = target
    while not d.exists():
        if d.parent == d:
            break
        d = d.parent
    if not d.is_dir():
        raise UsageError(f"{p}: {d} is a file, expected a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".grasp-station-write-test.", dir=d)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"{p}: cannot write there ({d}: {e.strerror or e})") from None


def output_file(path: str | Path) -> Path:
    """An output file path: its parent may be created, it must not be a directory, and a file
    can be written there (checked now, before the work)."""
    p = _given(path, "output file")
    if p.is_dir():
        raise UsageError(f"{p}: is a directory, expected an output file path")
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise UsageError(f"{p}: {parent} is a file, expected a directory")
    _writable(p, p.parent)
    return p


def output_dir(path: str | Path) -> Path:
    """An output directory: it may exist (as a directory) or be created; files can be written
    in it (checked now, before the work)."""
    p = _given(path, "output directory")
    if p.exists() and not p.is_dir():
        raise UsageError(f"{p}: is a file, expected an output directory")
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise UsageError(f"{p}: {parent} is a file, expected a directory")
    _writable(p, p)
    return p


def add_config(p) -> None:
    """``--config SCENARIO.yaml`` and ``--package-path NAME=DIR`` (every command that builds a station)."""
    p.add_argument("--config", default=None,
                   help="scenario YAML (Drake's form: directives, model_drivers, cameras, ...; any "
                        "subset over models/scenarios/default.yaml)")
    p.add_argument("--package-path", type=package_path, action="append", default=[], metavar="NAME=DIR",
                   help="a local folder for package://NAME/ (e.g. drake_models=../shared/drake_models: "
                        "offline, it replaces Drake's download); repeatable")


def package_path(text: str) -> tuple[str, str]:
    """One ``--package-path NAME=DIR``: (NAME, DIR), DIR an existing folder (argparse type)."""
    name, sep, folder = text.partition("=")
    if not sep or not name.strip() or not folder.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=DIR, e.g. drake_models=../shared/drake_models, got {text!r}")
    if not Path(folder).is_dir():
        raise argparse.ArgumentTypeError(f"{folder}: not a folder")
    return name.strip(), str(Path(folder).resolve())      # workers may start elsewhere


def package_paths(values: list[tuple[str, str]]) -> dict[str, str]:
    """``--package-path`` values as {NAME: DIR}; a package given twice is a UsageError."""
    out: dict[str, str] = {}
    for name, folder in values or []:
        if name in out:
            raise UsageError(f"--package-path {name}: given twice")
        out[name] = folder
    return out


def load_station_config(path: str | None, package_path: list[str] | None = None):
    """The StationConfig of ``--config`` (or the default) with ``--package-path``; errors become
    UsageError. Its fields are checked with the ranges their flags use (StationConfig.check,
    station/sim/limits.py), by Drake's own checks of the plant, and the directives are resolved
    (every model URL found) before any work."""
    import yaml

    from station.sim.config import StationConfig
    from station.sim.resolve import check_models

    paths = package_paths(package_path)
    try:
        if path is None:
            config = StationConfig()
        else:
            existing_file(path, "station config")
            config = StationConfig.from_yaml(path)
        config = config.with_package_paths(paths) if paths else config
        check_models(config, path or "the default scenario")
        return config
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise UsageError(f"{path}:{where} not valid YAML ({getattr(e, 'problem', e)})") from None
    except (TypeError, ValueError, RuntimeError) as e:
        raise UsageError(str(e).splitlines()[0]) from None


# ---------------------------------------------------------------------- what is said
_prog = ["grasp-station"]
_said: set[str] = set()


def note(text: str) -> None:
    """One line on stderr for something the command assumed or repaired in the user's input
    (a unit conversion, a skipped annotation line, a mesh that is not watertight): said once
    per run, however many times (or workers) it comes up."""
    if text in _said:
        return
    _said.add(text)
    print(f"{_prog[-1]}: note: {text}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- running a command
class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that cleanup runs (worker processes stopped)."""


def _terminate(signum, frame):
    raise Terminated()


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def run(prog: str, body: Callable[[], int | None]) -> int:
    """Run a command's body; a user error is one line on stderr and exit status 2.

    The user errors: ``UsageError``; a missing, unreadable or misplaced file (``OSError`` of the
    file kinds); any exception whose class says ``bad_input = True`` (perception's
    ``CheckpointError``, ``ImageReadError``, ``InputError``, ``CameraProfileError``,
    ``DatasetError``, the station's ``SettingsMismatchError``); a ``SystemExit`` carrying a
    message instead of a status (Drake's failed conditions). Ctrl-C: exit status 130, one line.
    SIGTERM (``kill``, a scheduler's stop) ends the command like Ctrl-C does: ``finally`` blocks
    run, so worker pools stop their processes instead of leaving them orphaned (exit status 143)."""
    import signal
    import threading

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main else None
    if len(_prog) == 1:
        _said.clear()                   # a new run: its notes are said again, once
    _prog.append(prog)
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
        print(f"{prog}: {str(name) + ': ' if name else ''}{e.strerror or _first_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:
        if e.code is None or isinstance(e.code, int):
            raise
        print(f"{prog}: {_first_line(e)}", file=sys.stderr)
        return 2
    except OSError as e:
        if getattr(e, "filename", None) is None or e.strerror is None:
            raise
        print(f"{prog}: {e.filename}: {e.strerror}", file=sys.stderr)      # a full disk, a read-only mount
        return 2
    except Exception as e:
        if getattr(type(e), "bad_input", False):
            print(f"{prog}: {_first_line(e)}", file=sys.stderr)
            return 2
        raise
    finally:
        _prog.pop()
        if main:
            signal.signal(signal.SIGTERM, previous)


# ---------------------------------------------------------------------- objects
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
OBJECT_KINDS = ("household", "random", "categories")


def objects_arg(values: list[str], option: str = "--objects"):
    """``--objects`` (or the config's ``scene.objects``) as the library takes it: 'household' /
    'random' / 'categories', or a list of existing mesh files of a supported format, each as
    ``PATH`` or ``NAME=PATH``."""
    from station.objects.spec import safe_name
    from station.objects.user_object import split_entry

    values = list(values)
    if not values:
        raise UsageError(f"{option}: no objects given, expected {', '.join(OBJECT_KINDS)} or mesh files")
    if len(values) == 1 and values[0] in OBJECT_KINDS:
        return values[0]
    if all(v in OBJECT_KINDS for v in values):
        raise UsageError(f"{option} {' '.join(values)}: give one of {', '.join(OBJECT_KINDS)} (or mesh files)")
    for v in values:
        if v in OBJECT_KINDS:
            raise UsageError(f"{option}: {v!r} cannot be mixed with mesh paths")
        name, path = split_entry(v)
        if name is not None and not safe_name(name):
            raise UsageError(f"{option} {v}: empty object name before '=', expected NAME=PATH")
        p = existing_file(str(path), "mesh file")
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise UsageError(f"{p}: unsupported mesh format {p.suffix or '(no suffix)'!r}, expected "
                             f"one of {', '.join(MESH_SUFFIXES)}")
        if p.stat().st_size == 0:
            raise UsageError(f"{p}: empty file, expected a mesh")
    files = [str(split_entry(v)[1].resolve()) for v in values]
    twice = sorted({split_entry(v)[1] for v, f in zip(values, files) if files.count(f) > 1})
    if twice:
        raise UsageError(f"{option}: mesh file {twice[0]} given twice; give each file once (a table of "
                         "more objects than files repeats them in turn)")
    return values


def object_count(objects, count: int, option: str = "--count") -> None:
    """A table of ``count`` objects from mesh files: more files than objects is refused (which
    ones would be left out?); fewer repeat in turn (station.objects.resolve_objects)."""
    if isinstance(objects, list) and len(objects) > count:
        more = f" or {option} {len(objects)}" if len(objects) <= FIELDS["scene.count"].hi else ""
        raise UsageError(f"{option} {count}: {plural(len(objects), 'mesh file')} given for a table of "
                         f"{plural(count, 'object')}; give at most {count} files{more}")


def check_meshes(objects, scale: float | None = None) -> None:
    """Load the user's mesh files once, here, before any work: a file that holds no mesh (empty,
    text, degenerate, too large) is one line naming it; every assumption or repair made for a
    file (millimetres scaled to metres, glTF's +Y up turned, a mass from the convex hull of a
    mesh that is not watertight) is said once, here, not once per worker. The decompositions
    are cached on disk, so the workers that load the files again do not redo them."""
    if not isinstance(objects, list):
        return
    from station.objects import load_user_meshes

    try:
        specs = load_user_meshes(objects, scale=scale)
    except (FileNotFoundError, ValueError) as e:      # no mesh in the file, or not one that fits
        raise UsageError(_first_line(e)) from None
    for spec in specs:
        for text in spec.notices:
            note(text)


def detector_weights(weights: str | None) -> str | None:
    """Check ``--weights`` (or that the shipped weights exist) before anything is built."""
    from perception.detector import DEFAULT_WEIGHTS
    from perception.weights import DEFAULT

    if weights is None or weights == DEFAULT:
        if not DEFAULT_WEIGHTS.is_file():
            raise UsageError(f"{DEFAULT_WEIGHTS}: the shipped detector weights are missing; train "
                             "them ('grasp-station train'), pass --weights, or use another --source")
        return None
    from perception.weights import resolve_weights
    existing_file(resolve_weights(weights), "detector weights")   # a path or a shipped name
    return weights


def sources_weights(sources: list[str], weights: str | None,
                    scenario_weights: str | None = None) -> dict[str, dict]:
    """Check every source's weights before anything is built; ``--weights`` goes to the
    detector, or to the one peer source when it is the only source that loads weights. The
    detector's default is the scenario's ``detector_weights``."""
    from station.loop.sources import PEER_SOURCES

    loaders = [s for s in sources if s == "detector" or s in PEER_SOURCES]
    if weights is not None and not loaders:
        raise UsageError(f"--weights: none of the sources {', '.join(sources)} loads weights")
    target = "detector" if "detector" in loaders else (loaders[0] if len(loaders) == 1 else None)
    if weights is not None and target is None:
        raise UsageError(f"--weights: several peer sources ({', '.join(loaders)}); "
                         "compare them with their shipped weights, or one at a time")
    out: dict[str, dict] = {}
    for name in loaders:
        mine = weights if name == target else None
        if name == "detector":
            out[name] = {"weights": detector_weights(mine or scenario_weights)}
        else:
            check_peer_weights(name, mine)
            out[name] = {"weights": mine}
    return out


def check_peer_weights(name: str, weights: str | None = None) -> None:
    """A peer grasp source's weights file (``--weights`` or the shipped models/detector/NAME.pt)
    must exist before anything is built: else one line naming the missing file, exit status 2."""
    from station.loop.sources import peer_weights

    path = peer_weights(name, weights)
    if not path.is_file():
        raise UsageError(f"{path}: the {name} weights are missing (--source {name} needs "
                         "them); add the file or use another --source")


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


def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("grasp-station")
    except PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


class _Interrupts:
    """Ctrl-C seen by the outermost ``dispatch``: a SIGINT during the import of torch or pydrake
    can surface as another error (an ImportError of a half-imported module); with this flag set,
    whatever ends the command then is reported as the interrupt it was."""

    seen = False

    @classmethod
    def handler(cls, signum, frame):
        cls.seen = True
        raise KeyboardInterrupt


def dispatch(prog: str, commands: Commands, argv: list[str]) -> int:
    """``prog <command> [options]``: import the command's module only when it runs (so e.g.
    ``train`` never loads Drake, and ``--help`` / ``--version`` load neither torch nor Drake)
    and call its ``main(argv)``. A parser's refusal is its one line and status 2; Ctrl-C at any
    moment, imports included, is one line and status 130."""
    import importlib
    import signal
    import threading

    width = max(map(len, commands))
    usage = "\n".join([f"usage: {prog} <command> [options]", "", "commands:",
                       *(f"  {n:<{width}}  {h}" for n, (_, h) in commands.items()), "",
                       f"Run '{prog} <command> --help' for a command's options, "
                       f"'{prog} --version' for the version."])
    if not argv or argv[0] in ("-h", "--help"):
        print(usage)
        return 0
    if argv[0] in ("-V", "--version"):
        print(f"{prog} {version()}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in commands:
        print(f"{prog}: unknown command {name!r}; choose from {', '.join(commands)}", file=sys.stderr)
        return 2
    outer = (threading.current_thread() is threading.main_thread()
             and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
    if outer:
        _Interrupts.seen = False
        signal.signal(signal.SIGINT, _Interrupts.handler)
    try:
        return int(importlib.import_module(commands[name][0]).main(rest) or 0)
    except KeyboardInterrupt:
        print(f"{prog} {name}: interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:          # argparse: --help (0) or a refused option (2)
        if _Interrupts.seen:
            print(f"{prog} {name}: interrupted", file=sys.stderr)
            return 130
        if e.code is None or isinstance(e.code, int):
            return 0 if e.code is None else e.code
        print(f"{prog} {name}: {_first_line(e)}", file=sys.stderr)
        return 2
    except BaseException:
        if _Interrupts.seen:
            print(f"{prog} {name}: interrupted", file=sys.stderr)
            return 130
        raise
    finally:
        if outer:
            signal.signal(signal.SIGINT, signal.default_int_handler)
