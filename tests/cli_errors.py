"""The check every bad-input test makes: the command refused its input with exit status 2 and
exactly one stderr line (no traceback) containing every ``expected`` text; returns that line."""


def one_line_error(capsys, rc, *expected) -> str:
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for text in expected:
        assert text in lines[0], lines[0]
    return lines[0]
