"""Bad input to the station's commands: one line naming the problem, exit 2, nothing overwritten.

Each case must be refused before anything is built or simulated (these tests take milliseconds).
"""

from __future__ import annotations

import pytest

from station import cli

BAD_YAML = "objects: [household\ncount: 3\n"


@pytest.fixture
def files(tmp_path):
    (tmp_path / "bad.yaml").write_text(BAD_YAML)
    (tmp_path / "unknown.yaml").write_text("no_such_field: 1\n")
    (tmp_path / "a_file").write_text("not a directory")
    (tmp_path / "old.json").write_text('{"earlier": "results"}')
    return tmp_path


def _cases(d):
    old = str(d / "old.json")
    return [
        (["pick", "--trials", "-3", "--json", old], "--trials"),
        (["pick", "--trials", "0", "--json", old], "--trials"),
        (["pick", "--config", str(d / "bad.yaml"), "--json", old], "bad.yaml"),
        (["pick", "--config", str(d / "unknown.yaml"), "--json", old], "no_such_field"),
        (["pick", "--config", str(d / "missing.yaml"), "--json", old], "missing.yaml"),
        (["pick", "--objects", str(d / "nope.obj"), "--json", old], "nope.obj"),
        (["pick", "--sources", "oracle,bogus", "--json", old], "bogus"),
        (["pick", "--json", str(d / "a_file" / "pick.json")], "a_file"),
        (["pick", "--workers", "0", "--json", old], "--workers"),
        (["pick", "--wall-limit", "nan", "--json", old], "--wall-limit"),
        (["pick", "--weights", str(d / "missing.pt"), "--json", old], "missing.pt"),
        (["pick", "--source", "geometric", "--weights", old, "--json", old], "--weights"),
        (["pick", "--sources", "ggcnn,grconvnet", "--weights", old, "--json", old], "--weights"),
        (["validate-labels", "--placements", "0", "--json", old], "--placements"),
        (["validate-labels", "--config", str(d / "bad.yaml"), "--json", old], "bad.yaml"),
        (["clear", "--count", "0", "--json", old], "--count"),
        (["clear", "--count", "11", "--json", old], "--count"),
        (["clear", "--weights", str(d / "missing.pt"), "--json", old], "missing.pt"),
        (["clear", "--source", "oracle", "--weights", old, "--json", old], "--weights"),
        (["clear", "--config", str(d / "bad.yaml"), "--json", old], "bad.yaml"),
        (["scene", "--count", "500", "--out", str(d / "scene")], "--count"),
        (["scene", "--config", str(d / "bad.yaml"), "--out", str(d / "scene")], "bad.yaml"),
        (["scene", "--out", str(d / "a_file")], "a_file"),
        (["scene", "--objects", "household", "random", "--out", str(d / "scene")], "--objects"),
        (["bench", "nothing"], "nothing"),
        (["bench", "planning", "--grasps", "0", "--json", old], "--grasps"),
        (["bench", "planning", "--json", str(d / "a_file" / "x.json")], "a_file"),
        (["bench", "station", "--count", "-1", "--json", old], "--count"),
        (["no-such-command"], "no-such-command"),
    ]


@pytest.mark.parametrize("index", range(29))
def test_bad_input_is_one_line_and_exit_2(files, capsys, index):
    cases = _cases(files)
    argv, needle = cases[index]
    before = (files / "old.json").read_text()
    code = cli.main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (argv, err)
    assert len(lines) == 1, (argv, err)
    assert "Traceback" not in err and needle in lines[0], (argv, err)
    assert (files / "old.json").read_text() == before                 # nothing overwritten
    assert not (files / "scene").exists()                             # nothing written


def test_every_case_is_listed(files):
    assert len(_cases(files)) == 29


def test_help_lists_every_command(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in cli.COMMANDS)
