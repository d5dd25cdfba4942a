"""Bad input, round two (issue 34): every case a new user typed that gave a traceback, silence or a
wrong answer, and a fuzz of every command's parser.

The standard (docs: Reliability): one line on stderr naming the problem (file, field, expected),
exit status 2, no traceback, nothing lost (no half-written or overwritten output, no silent NaN);
Ctrl-C: exit status 130, one line. The fuzz runs in this process and stops at the argument checks
(no station is built, no network run): a value that got past them would run the command.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cli_errors import one_line_error
from station.cli import COMMANDS
from station.cli import main as cli
from station.commands import common

ROOT = Path(__file__).resolve().parents[1]
UNWRITABLE = "/proc/no-such-dir/out"          # procfs: no file can be made there, not even by root


class ReachedTheWork(Exception):
    """Raised by a stubbed entry point: the command went past its checks."""


def _stop(*a, **k):
    raise ReachedTheWork()


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    from perception.datasets.toy import write_toy_dataset
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "toy", n_images=4, seed=0)


def _copy_toy(toy: Path, dst: Path) -> Path:
    import shutil
    shutil.copytree(toy, dst)
    return dst


# ---- every command's parser ---------------------------------------------------------------------
def _commands() -> dict[str, str]:
    """'scene' -> 'station.commands.scene', 'dataset card' -> ..., every parser the CLI has."""
    from station.commands.bench import TARGETS
    from station.commands.dataset import SUBCOMMANDS

    out = {n: m for n, (m, _) in COMMANDS.items() if n not in ("dataset", "bench")}
    out["dataset"] = "station.commands.dataset_generate"
    out.update({f"dataset {n}": m for n, (m, _) in SUBCOMMANDS.items()})
    out.update({f"bench {n}": m for n, (m, _) in TARGETS.items()})
    return out


def _parser(module: str) -> argparse.ArgumentParser:
    mod = importlib.import_module(module)
    return (getattr(mod, "parser", None) or mod.build_parser)()


def _options():
    """(command, action) for every option and positional of every command."""
    for cmd, module in _commands().items():
        for a in _parser(module)._actions:
            if not isinstance(a, argparse._HelpAction):
                yield cmd, a


# the string options: what kind of path each one is (checked by the body, before any work), or text
PATHS = {
    ("scene", "--out"): "out_dir", ("scene", "--config"): "in_file", ("scene", "--record"): "out_file",
    ("pick", "--weights"): "in_file", ("pick", "--json"): "out_file", ("pick", "--config"): "in_file",
    ("pick", "--record"): "out_file", ("pick", "--hardware"): "in_file",
    ("validate-labels", "--config"): "in_file", ("validate-labels", "--json"): "out_file",
    ("clear", "--weights"): "in_file", ("clear", "--json"): "out_file", ("clear", "--config"): "in_file",
    ("clear", "--record"): "out_file",
    ("train", "--data"): "in_dir", ("train", "--backbone-checkpoint"): "in_file", ("train", "--out"): "out_dir",
    ("train", "--object-map"): "in_file", ("train", "--init"): "in_file", ("train", "--mix-data"): "in_dir",
    ("eval", "--weights"): "in_file", ("eval", "--data"): "in_dir", ("eval", "--object-map"): "in_file",
    ("eval", "--out"): "out_dir",
    ("detect", "--weights"): "in_file", ("detect", "--rgb"): "in_file", ("detect", "--depth"): "in_file",
    ("detect", "--camera"): "in_file", ("detect", "--out"): "out_file", ("detect", "--json"): "out_file",
    ("export-onnx", "--weights"): "in_file", ("export-onnx", "--out"): "out_file",
    ("soak", "--mesh-dir"): "out_dir", ("soak", "--json"): "out_file", ("soak", "--jsonl"): "out_file",
    ("soak", "--config"): "in_file",
    ("dataset", "--out"): "out_dir", ("dataset", "--config"): "in_file",
    ("dataset card", "dir"): "in_dir", ("dataset export", "--src"): "in_dir",
    ("dataset export", "--out"): "out_dir", ("dataset relabel", "dir"): "in_dir",
    ("dataset validate", "root"): "in_dir", ("dataset validate", "--json"): "out_file",
    ("bench station", "--json"): "out_file", ("bench dataset", "--out"): "out_dir",
    ("bench dataset", "--json"): "out_file", ("bench planning", "--json"): "out_file",
    ("bench detector", "--weights"): "in_file", ("bench detector", "--data"): "in_dir",
    ("bench detector", "--onnx"): "in_file", ("bench detector", "--json"): "out_file",
    ("bench detector", "--baseline"): "in_file",
}
TEXT = {("scene", "--objects"), ("pick", "--objects"), ("clear", "--objects"), ("validate-labels", "--objects"),
        ("scene", "--meshcat-host"), ("pick", "--sources"), ("pick", "--only"), ("validate-labels", "--only"),
        ("pick", "--ray"), ("clear", "--ray"), ("dataset", "--ray"), ("train", "--device"), ("train", "--set"),
        ("soak", "--sources"), ("soak", "--policies"), ("dataset", "--randomise"), ("bench dataset", "--randomise")}


def _name(a: argparse.Action) -> str:
    return a.option_strings[-1] if a.option_strings else a.dest


def test_every_option_has_help_and_no_help_text_shows_rst_markup():
    missing = [f"{c} {_name(a)}" for c, a in _options() if not a.help]
    assert not missing, missing
    for cmd, module in _commands().items():
        text = _parser(module).format_help()
        assert "``" not in text, cmd
    detect = _parser("station.commands.detect").format_help()
    assert "vis.png in the current directory" in detect


def test_every_string_option_is_classified():
    """A new path option must join PATHS (and so the fuzz below), a free-text one TEXT."""
    strings = {(c, _name(a)) for c, a in _options()
               if type(a).__name__ in ("_StoreAction", "_AppendAction") and a.type is None and not a.choices}
    assert strings - set(PATHS) - TEXT == set()
    assert set(PATHS) - strings == set(), "PATHS names an option that is gone"


BAD_NUMBERS = ["nan", "inf", "-inf", "1e400", "", "abc", "0x"]


def _bad_numbers(r) -> list[str]:
    vals = list(BAD_NUMBERS)
    if r.kind is int:
        vals += ["2.5", "99999999999999999999"]
    if r.lo is not None and r.lo >= 0:
        vals.append("-1")
    if r.lo is not None and (r.lo > 0 or r.lo_open):
        vals.append("0")
    return vals


def _fuzz_cases():
    for cmd, a in _options():
        if not a.option_strings or a.nargs == 0:
            continue
        r = getattr(a.type, "range", None)
        if r is not None:
            yield cmd, a.option_strings[-1], _bad_numbers(r)
        elif a.choices:
            yield cmd, a.option_strings[-1], ["bogus", ""]
        elif a.type is not None:              # a list type: bench detector --threads / --backends / --peers
            yield cmd, a.option_strings[-1], ["", ",", "0", "-1", "nan"]


def test_fuzz_every_number_and_choice_of_every_parser(capsys, tmp_path, monkeypatch):
    """Negative, zero, NaN, inf, huge, empty and non-numbers for every number option (NaN and inf
    fail every range), bogus choices: exit 2, one line naming the option, no traceback, nothing
    written. Parse-level: the parser refuses the value before any body runs."""
    monkeypatch.chdir(tmp_path)
    n = 0
    for cmd, opt, values in _fuzz_cases():
        for v in values:
            if cmd == "bench detector" and opt == "--peers" and v in ("0", "-1", "nan"):
                continue                  # names of checkpoints: '0' is a file name, checked later
            line = one_line_error(capsys, cli([*cmd.split(), opt, v]), opt)
            assert "1e-09" not in line and " .. inf" not in line, line
            n += 1
    assert n > 500
    assert not any(tmp_path.iterdir())


def test_ranges_read_as_words(capsys):
    line = one_line_error(capsys, cli(["train", "--epochs", "0"]), "--epochs")
    assert "expected a number greater than 0" in line
    line = one_line_error(capsys, cli(["scene", "--seed", "99999999999999999999"]), "--seed")
    assert "expected an integer from 0 to 4294967295" in line
    one_line_error(capsys, cli(["scene", "--scale", "nan"]), "nan is not a finite number")


# ---- path options: every kind of bad path, each refused before the work ----------------------------
@pytest.fixture
def world(tmp_path, toy, monkeypatch):
    """A scratch directory with a dataset, images and the stubs that stop a command that got past
    its checks (ReachedTheWork: the fuzz below would fail, not run a job)."""
    monkeypatch.chdir(tmp_path)
    import perception.detect
    import perception.detector
    import perception.evaluate
    import perception.onnx_backend
    import perception.train
    import planning.motion
    import station.commands.bench_station
    import station.data.card
    import station.data.export
    import station.data.generate
    import station.data.relabel
    import station.data.validate
    import station.sim.builder
    import station.trials.clearing
    import station.trials.protocol
    import station.trials.soak
    for mod, name in [(station.trials.protocol, "run_protocol"), (station.trials.clearing, "clear_table"),
                      (station.trials.clearing, "clear_tables"), (station.trials.soak, "run_soak"),
                      (station.sim.builder, "build_station"), (perception.train, "train"),
                      (perception.evaluate, "evaluate"), (perception.onnx_backend, "export_onnx"),
                      (perception.detect, "benchmark"), (perception.detector.Detector, "from_pretrained"),
                      (station.data.generate, "generate"), (station.data.export, "export"),
                      (station.data.validate, "validate_free_gripper"), (station.data.relabel, "relabel"),
                      (station.data.card, "write_card"), (station.commands.bench_station, "bench_contact_model"),
                      (planning.motion, "MotionPlanner")]:
        monkeypatch.setattr(mod, name, _stop)
    (tmp_path / "a_dir").mkdir()
    (tmp_path / "a_file").write_text("precious\n")
    return tmp_path


def _base(cmd: str, toy: Path, w: Path) -> list[str]:
    """Valid arguments of ``cmd`` besides the one under test (sources without weights, toy data)."""
    img = toy / "images"
    return {
        "pick": ["--source", "oracle"], "clear": ["--source", "oracle"], "validate-labels": [],
        "scene": [], "soak": ["--sources", "oracle"],
        "train": ["--data", str(toy), "--out", str(w / "run")],
        "eval": ["--data", str(toy)],
        "detect": ["--rgb", str(img / "000000_rgb.png"), "--depth", str(img / "000000_depth.png")],
        "export-onnx": [], "dataset": ["--out", str(w / "ds")],
        "dataset card": [str(toy)], "dataset export": ["--format", "cornell", "--src", str(toy), "--out", str(w / "exp")],
        "dataset relabel": [str(toy)], "dataset validate": [str(toy)],
        "bench station": [], "bench dataset": [], "bench planning": [], "bench detector": [],
    }[cmd]


def _bad_paths(kind: str, w: Path) -> list[tuple[str, str]]:
    """(value, what the error line must say) per kind of path."""
    common_ = [("", "empty value")]
    return common_ + {
        "in_file": [(str(w / "a_dir"), "is a directory"), (str(w / "missing.x"), "missing.x")],
        "in_dir": [(str(w / "a_file"), "a_file"), (str(w / "missing"), "missing")],
        "out_file": [(str(w / "a_dir"), "is a directory"), (f"{UNWRITABLE}/x.json", UNWRITABLE),
                     (str(w / "a_file" / "x.json"), "a_file is a file")],
        "out_dir": [(str(w / "a_file"), "a_file"), (UNWRITABLE, UNWRITABLE)],
    }[kind]


def _with(base: list[str], opt: str, value: str) -> list[str]:
    """``base`` with ``opt`` (or the positional, when ``opt`` is not an option) set to ``value``."""
    if not opt.startswith("-"):
        return [value] + base[1:] if base and not base[0].startswith("-") else [value] + base
    out = list(base)
    if opt in out:
        out[out.index(opt) + 1] = value
        return out
    return out + [opt, value]


@pytest.mark.parametrize("cmd", sorted({c for c, _ in PATHS}))
def test_fuzz_every_path_option(cmd, capsys, world, toy):
    """Empty, a directory, a missing file, an unwritable place, a path under a file: exit 2, one
    line naming the user's path (never an internal temporary name), before any work, and the
    existing file under test left as it was."""
    for (c, opt), kind in sorted(PATHS.items()):
        if c != cmd:
            continue
        base = _base(cmd, toy, world)
        if opt == "--weights" and cmd in ("pick", "clear"):
            base = _with(base, "--source", "detector")
        for value, says in _bad_paths(kind, world):
            argv = [*cmd.split(), *_with(base, opt, value)]
            line = one_line_error(capsys, cli(argv), says)
            assert ".tmp" not in line, line
    assert (world / "a_file").read_text() == "precious\n"
    assert not (world / "out").exists() and not (world / "run").exists() and not (world / "ds").exists()


def test_atomic_writes_name_the_users_path(tmp_path):
    from perception.reporting import atomic_path, write_json
    with pytest.raises(OSError) as e:
        write_json(f"{UNWRITABLE}/x.json", {"a": 1})
    assert ".tmp" not in str(e.value)
    with pytest.raises(OSError) as e:
        with atomic_path(Path("/proc/x.json")) as tmp:
            tmp.write_text("x")
    assert e.value.filename == "/proc/x.json"


# ---- one place for the one line -----------------------------------------------------------------
def test_run_says_a_systemexit_message_and_marked_errors(capsys):
    def drake_fails():
        raise SystemExit("Failure at multibody_plant.cc:323 in MultibodyPlant(): condition 'time_step >= 0' failed.")

    one_line_error(capsys, common.run("p", drake_fails), "p: Failure at", "time_step >= 0")

    class Corrupt(ValueError):
        bad_input = True

    def corrupt():
        raise Corrupt("x.json: not valid JSON\nmore")

    one_line_error(capsys, common.run("p", corrupt), "p: x.json: not valid JSON")
    with pytest.raises(SystemExit):                         # a plain status still passes through
        common.run("p", lambda: sys.exit(3))


def test_dispatch_says_a_systemexit_message(capsys, monkeypatch):
    import types

    def main(argv):
        raise SystemExit("condition 'width > 0' failed")

    mod = types.ModuleType("fake_command")
    mod.main = main
    monkeypatch.setitem(sys.modules, "fake_command", mod)
    rc = common.dispatch("grasp-station", {"fake": ("fake_command", "")}, ["fake"])
    one_line_error(capsys, rc, "grasp-station fake:", "width > 0")


def test_version_and_help_answer_without_torch_or_drake():
    code = ("import sys, json\nfrom station.cli import main\n"
            "rc = [main(['--version']), main(['--help'])]\n"
            "from test_bad_input import _commands, _parser\n"
            "for m in _commands().values(): _parser(m)\n"
            "print(json.dumps({'rc': rc, 'heavy': [k for k in ('torch', 'pydrake', 'torchvision') if k in sys.modules]}))")
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "tests"), env["PYTHONPATH"]])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    res = json.loads(lines[-1])
    assert res == {"rc": [0, 0], "heavy": []}, res
    assert lines[0].startswith("grasp-station ") and lines[0].split()[1][0].isdigit()


def test_ctrl_c_while_torch_imports_is_one_line_and_130(tmp_path, toy):
    """SIGINT while the command's heavy modules load (torch here): exit 130, one line, nothing
    written; before, station imported torchvision before main() could catch anything."""
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "station.cli", "train", "--data", str(toy), "--out", str(out)],
                         cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    maps = Path(f"/proc/{p.pid}/maps")
    t_end = time.monotonic() + 600
    try:
        while p.poll() is None and time.monotonic() < t_end:
            try:
                if "libtorch" in maps.read_text():
                    break
            except OSError:
                pass
            time.sleep(0.01)
        assert p.poll() is None, "finished before torch was loaded"
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and "interrupted" in err, err
    assert not out.exists()


# ---- --config gets the checks of the flags ------------------------------------------------------
@pytest.mark.parametrize("yaml, field", [
    ("plant_config: {time_step: .nan}", "plant_config.time_step"),
    ("plant_config: {time_step: .inf}", "plant_config.time_step"),
    ("scene: {seed: -5}", "scene.seed"),
    ("scene: {object_scale: .nan}", "scene.object_scale"),
    ("cameras: {camera: {width: 0}}", "cameras.camera.width"),
    ("cameras: {camera: {fps: 0}}", "cameras.camera.fps"),
    ("cameras: {camera: {focal: !FocalLength {x: -1}}}", "cameras.camera.focal.x"),
    ("plant_config: {contact_model: bogus}", "contact_model"),
    ("plant_config: {stiction_tolerance: -1}", "plant_config.stiction_tolerance"),
    ("scene: {objects: []}", "scene.objects"),
    ("scene: [1]", "mapping"),
    ("", "empty file"),
])
def test_config_values_are_refused_in_one_line(capsys, tmp_path, yaml, field):
    p = tmp_path / "c.yaml"
    p.write_text(yaml + "\n")
    rc = cli(["scene", "--config", str(p), "--count", "1", "--no-robot", "--out", str(tmp_path / "o")])
    one_line_error(capsys, rc, str(p), field)
    assert not (tmp_path / "o").exists()


def test_every_number_field_of_the_config_refuses_nan_inf_and_out_of_range():
    """Each field of station/sim/limits.py FIELDS, set in --config to NaN, inf, a huge or a
    negative value (an integer field: a float, a huge or a negative one), is refused naming it."""
    from station.sim.config import StationConfig
    from station.sim.limits import FIELDS

    for name, r in FIELDS.items():
        part, attr = name.split(".", 1)
        bad = ["-1e9", "1e30"] + ([".nan", ".inf", "-.inf"] if r.kind is float else ["99999999999", "-7"])
        if r.lo is not None and (r.lo > 0 or r.lo_open):
            bad.append("0")
        camera_field = attr.startswith("*.")    # a field of every camera: the default camera's
        attr = attr.removeprefix("*.")
        for v in bad:
            if camera_field:
                text, named = f"{part}: {{camera: {{{attr}: {v}}}}}\n", rf"{part}\.camera\.{attr}"
            else:
                text, named = f"{part}: {{{attr}: {v}}}\n", rf"{part}.*{attr}"
            with pytest.raises(ValueError, match=rf"c\.yaml: .*{named}"):
                StationConfig.from_yaml_text(text, "c.yaml")


def test_a_flag_and_its_config_field_refuse_with_the_same_words(capsys, tmp_path):
    flag = one_line_error(capsys, cli(["scene", "--seed", "-5"]), "--seed")
    (tmp_path / "c.yaml").write_text("scene: {seed: -5}\n")
    field = one_line_error(capsys, cli(["scene", "--config", str(tmp_path / "c.yaml")]), "scene.seed")
    assert flag.split("--seed: ")[1] == field.split("scene.seed: ")[1]     # '-5 is out of range: expected ...'


def test_config_objects_get_the_checks_of_objects(capsys, tmp_path):
    (tmp_path / "c.yaml").write_text(f"scene: {{objects: [{tmp_path / 'nope.obj'}]}}\n")
    one_line_error(capsys, cli(["scene", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "o")]),
                   "nope.obj", "mesh file not found")


# ---- user meshes ----------------------------------------------------------------------------------
def _box(path: Path, size=(0.05, 0.04, 0.03), open_side: bool = False) -> Path:
    import trimesh
    m = trimesh.creation.box(size)
    if open_side:
        m = trimesh.Trimesh(m.vertices, m.faces[:-2])
    m.export(path)
    return path


@pytest.mark.parametrize("cmd", ["pick", "scene"])
@pytest.mark.parametrize("kind", ["empty", "text", "suffix"])
def test_a_mesh_file_that_holds_no_mesh_is_one_line(cmd, kind, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = {"empty": tmp_path / "e.obj", "text": tmp_path / "t.obj", "suffix": tmp_path / "m.xyz"}[kind]
    path.write_text({"empty": "", "text": "this is a shopping list, not a mesh\n", "suffix": "v 0 0 0\n"}[kind])
    argv = [cmd, "--objects", str(path)] + (["--source", "oracle"] if cmd == "pick" else ["--count", "1"])
    line = one_line_error(capsys, cli(argv), str(path))
    assert {"empty": "empty", "text": "mesh", "suffix": "unsupported mesh format"}[kind] in line


def test_mesh_repairs_are_said_once_and_the_library_prints_nothing(capsys, tmp_path, monkeypatch):
    """A 10 m mesh is taken as millimetres (scaled by 0.001), an open one gets its hull's mass:
    each said in one line on stderr, once per run; the library itself prints nothing (each
    spawned worker loads the file again: it printed once per load)."""
    from station.objects import load_user_meshes
    monkeypatch.setenv("GRASP_STATION_CACHE", str(tmp_path / "cache"))
    big = _box(tmp_path / "big.stl", (10.0, 8.0, 6.0))
    lid = _box(tmp_path / "open.stl", open_side=True)
    for _ in range(2):                       # what two workers would do
        (b, o) = load_user_meshes([big, lid])
    assert capsys.readouterr().err == ""
    assert any("millimetres" in n for n in b.notices) and any("not watertight" in n for n in o.notices)
    import station.trials.protocol as protocol
    monkeypatch.setattr(protocol, "run_protocol", _stop)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ReachedTheWork):
        cli(["pick", "--source", "oracle", "--objects", str(big), str(lid), "--json", str(tmp_path / "p.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert len([ln for ln in err if "millimetres" in ln]) == 1 and "scaled by 0.001" in err[0], err
    assert len([ln for ln in err if "not watertight" in ln]) == 1, err
    assert all(ln.startswith("grasp-station pick: note: ") for ln in err), err


# ---- clear: count and seeds -----------------------------------------------------------------------
def test_clear_refuses_more_mesh_files_than_count(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    files = [str(_box(tmp_path / f"{c}.stl")) for c in "ABCDEFG"]
    line = one_line_error(capsys, cli(["clear", "--count", "5", "--source", "oracle", "--objects", *files]),
                          "--count 5", "7 mesh files")
    assert "at most 5" in line


@pytest.mark.parametrize("cmd", ["clear", "pick"])
def test_a_seed_given_twice_is_refused(cmd, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_line_error(capsys, cli([cmd, "--source", "oracle", "--seeds", "3", "3"]), "--seeds 3 3", "twice")


def test_duplicated_work_in_lists_is_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_line_error(capsys, cli(["pick", "--sources", "oracle,oracle"]), "--sources", "twice")
    one_line_error(capsys, cli(["bench", "station", "--contact", "point", "point"]), "--contact", "twice")
    one_line_error(capsys, cli(["dataset", "--out", "d", "--export", "cornell", "--export", "cornell"]),
                   "--export", "twice")
    one_line_error(capsys, cli(["bench", "detector", "--backends", "torch,torch"]), "--backends", "twice")
    one_line_error(capsys, cli(["bench", "detector", "--peers", "ggcnn,ggcnn"]), "--peers", "twice")


def test_pick_has_no_progress(tmp_path):
    from station.commands import pick
    assert pick.parser().parse_args(["--no-progress"]).no_progress


# ---- output paths are checked before the work -----------------------------------------------------
def test_pick_json_in_an_unwritable_place_is_refused_before_the_trials(capsys, tmp_path, monkeypatch):
    import station.trials.protocol as protocol
    monkeypatch.setattr(protocol, "run_protocol", _stop)
    monkeypatch.chdir(tmp_path)
    line = one_line_error(capsys, cli(["pick", "--source", "oracle", "--json", "/proc/x.json"]), "/proc/x.json")
    assert ".tmp" not in line


def test_detect_json_in_an_unwritable_place_writes_no_png(capsys, tmp_path, toy):
    img = toy / "images"
    vis = tmp_path / "vis.png"
    rc = cli(["detect", "--rgb", str(img / "000000_rgb.png"), "--depth", str(img / "000000_depth.png"),
              "--out", str(vis), "--json", "/proc/x.json"])
    line = one_line_error(capsys, rc, "/proc/x.json")
    assert ".tmp" not in line and not vis.exists()


def test_export_onnx_out_in_an_unwritable_place(capsys):
    line = one_line_error(capsys, cli(["export-onnx", "--out", "/proc/x.onnx"]), "/proc/x.onnx")
    assert ".tmp" not in line


# ---- data folders ---------------------------------------------------------------------------------
DAMAGE = {"garbage": ('{"positives": [', "not valid JSON"), "empty": ("", "empty file"),
          "list": ("[1, 2]", "expected a JSON object"),
          "bad grasp": ('{"positives": [{"center_px": [1, 2]}], "negatives": []}', "is not valid")}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_a_corrupt_sample_json_is_refused_by_every_reader(damage, capsys, tmp_path, toy):
    """eval, train and dataset validate name the file and say what is wrong; train writes no
    log.csv / run.json (it read the data before writing anything)."""
    ds = _copy_toy(toy, tmp_path / "ds")
    text, says = DAMAGE[damage]
    for p in (ds / "images").glob("*.json"):
        p.write_text(text)
    run = tmp_path / "run"
    for argv in (["eval", "--data", str(ds), "--split", "image", "--part", "all"],
                 ["train", "--data", str(ds), "--split", "image", "--out", str(run), "--epochs", "1"]):
        one_line_error(capsys, cli(argv), str(ds / "images" / "0000"), ".json: ", says)
    # the free-gripper check reads other fields (the 3-D labels): the file, and what is wrong with it
    one_line_error(capsys, cli(["dataset", "validate", str(ds), "--json", str(tmp_path / "v.json")]),
                   str(ds / "images" / "0000"), ".json: ")
    assert not run.exists() and not (tmp_path / "v.json").exists()      # no log.csv, no run.json


def test_a_dataset_resume_refuses_a_corrupt_sample_before_any_work(capsys, tmp_path, monkeypatch):
    from perception.reporting import write_json
    from station.data import generate
    from station.data.spec import GenConfig
    monkeypatch.setattr(generate, "map_jobs", _stop)
    out = tmp_path / "d"
    (out / "images").mkdir(parents=True)
    cfg = GenConfig(out=str(out), scenes=2, seed=0, views=1, objects="random", random_pool=1000, command="x")
    write_json(out / "generator.json", generate.resume_key(cfg, generate.Engine()))
    (out / "images" / "000000.json").write_text("{not json")
    rc = cli(["dataset", "--out", str(out), "--scenes", "2", "--views", "1", "--objects", "random",
              "--workers", "1", "--no-progress"])
    one_line_error(capsys, rc, "000000.json", "not valid JSON", "re-run")


def test_eval_over_zero_images_is_refused(capsys, tmp_path):
    from perception.datasets.toy import write_toy_dataset
    one = write_toy_dataset(tmp_path / "one", n_images=1, seed=0)       # its one image is the test part
    rc = cli(["eval", "--data", str(one), "--split", "image", "--part", "train"])
    one_line_error(capsys, rc, str(one), "no images in the image-wise train part")


def _cornell(root: Path, n: int = 1) -> Path:
    import cv2
    for k in range(n):
        d = root / "01"
        d.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(d / f"pcd{100 + k:04d}r.png"), np.full((480, 640, 3), 128, np.uint8))
        cv2.imwrite(str(d / f"pcd{100 + k:04d}d.tiff"), np.full((480, 640), 0.7, np.float32))
        (d / f"pcd{100 + k:04d}cpos.txt").write_text("100 100\n200 100\n200 150\n100 150\n")
    return root


def test_eval_of_a_one_image_cornell_folder_image_wise_is_refused(capsys, tmp_path):
    root = _cornell(tmp_path / "cornell", 1)
    rc = cli(["eval", "--data", str(root), "--format", "cornell", "--split", "image"])
    one_line_error(capsys, rc, "no images in the image-wise test part")


def _aug(root: Path, lines: str, originals=(100, 101, 102, 103, 104)) -> Path:
    import cv2
    (root / "images").mkdir(parents=True)
    (root / "annotations").mkdir()
    for o in originals:
        stem = f"pcd{o:04d}r_preprocessed_1"
        cv2.imwrite(str(root / "images" / f"{stem}.jpg"), np.full((224, 224, 3), 200, np.uint8))
        (root / "annotations" / f"{stem}.txt").write_text(lines)
    return root


def test_cornell_aug_with_every_line_malformed_is_refused_with_the_count(capsys, tmp_path):
    root = _aug(tmp_path / "aug", "10 50 60\n3 x 1 2 3\n0 1 2 3 4\n")
    rc = cli(["eval", "--weights", "cornell_rgb", "--data", str(root), "--format", "cornell-aug",
              "--split", "image", "--part", "all"])
    one_line_error(capsys, rc, "no labels", "skipped 15 annotation lines in 5 files")
    rc = cli(["train", "--data", str(root), "--format", "cornell-aug", "--input-mode", "rgb", "--split", "image",
              "--out", str(tmp_path / "run"), "--no-eval"])
    one_line_error(capsys, rc, "no labels", "skipped")
    assert not (tmp_path / "run").exists()


def test_skipped_annotation_lines_are_counted_in_one_line(tmp_path):
    from perception.datasets import open_dataset
    root = _aug(tmp_path / "aug", "10 50 60 90 80\nnot a label\n3 nan 1 2 3\n")
    ds = open_dataset(root, "cornell-aug", "image", "all")
    assert ds.scan.labels == 5 and ds.scan.skipped == 10 and ds.scan.skipped_files == 5
    line = ds.scan.skipped_line(root)
    assert "skipped 10 annotation lines in 5 files" in line and "line 2" in line


def test_a_corrupt_annotation_or_image_is_named(tmp_path):
    from perception.datasets import DatasetError, open_dataset
    root = _aug(tmp_path / "aug", "10 50 60 90 80\n")
    (root / "annotations" / "pcd0100r_preprocessed_1.txt").write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(DatasetError, match="pcd0100r_preprocessed_1.txt: not a text file"):
        open_dataset(root, "cornell-aug", "image", "all")
    root = _aug(tmp_path / "aug2", "10 50 60 90 80\n")
    (root / "images" / "pcd0101r_preprocessed_1.jpg").write_bytes(b"")
    with pytest.raises(DatasetError, match="pcd0101r_preprocessed_1.jpg: empty file"):
        open_dataset(root, "cornell-aug", "image", "all")


# ---- what eval says it evaluates; plurals ----------------------------------------------------------
def test_eval_names_the_weights_it_evaluates(capsys, toy):
    rc = cli(["eval", "--weights", "cornell_rgb", "--data", str(toy), "--split", "image", "--part", "all",
              "--max-images", "1"])
    out = capsys.readouterr().out
    assert rc == 0
    first = next(ln for ln in out.splitlines() if ln.startswith("evaluating "))
    assert "cornell_rgb.pt" in first and "1 image-wise all image " in first, first


def test_plurals():
    assert common.plural(1, "object") == "1 object" and common.plural(2, "trial") == "2 trials"
    assert common.plural(0, "trial") == "0 trials"


def test_pick_and_clear_read_the_configs_objects(capsys, tmp_path, monkeypatch):
    # --config's scene.objects is what pick and clear place when --objects is not given (it was
    # ignored without a word): a missing mesh there is named with the file and the field
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.yaml").write_text("scene: {objects: [nowhere.obj]}\n")
    for cmd in ("pick", "clear"):
        one_line_error(capsys, cli([cmd, "--config", "c.yaml"]), "nowhere.obj")
    # the flag still wins over the config
    one_line_error(capsys, cli(["pick", "--config", "c.yaml", "--objects", "elsewhere.obj"]), "elsewhere.obj")


def test_the_protocol_scales_user_meshes_by_the_configs_object_scale(tmp_path):
    from station.objects.sample_meshes import write_user_mesh_files
    from station.trials.protocol import object_set
    paths = [str(p) for p in write_user_mesh_files(tmp_path).values()][:1]
    a, b = object_set(paths, 0)[0], object_set(paths, 0, scale=2.0)[0]
    assert b.visual_mesh.extents == pytest.approx(2.0 * a.visual_mesh.extents)
