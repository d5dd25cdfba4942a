#!/usr/bin/env bash
# Create or update .venv for `make setup` / `make demo` / `make test`.
#   PYTHON=python3.12 make test      # a given interpreter; otherwise the first supported one found
# The interpreter must be CPython 3.11, 3.12 or 3.13 (the versions the pins in constraints.txt were
# tested on). A .venv made by another Python is noticed and rebuilt; the install is repeated when
# pyproject.toml or constraints.txt is newer than the last one.
set -euo pipefail
cd "$(dirname "$0")/.."
SUPPORTED="3.11 3.12 3.13"
VENV=.venv
STAMP=$VENV/.installed

version_of() { "$1" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null; }
supported() { case " $SUPPORTED " in *" $1 "*) return 0;; esac; return 1; }

if [ -n "${PYTHON:-}" ]; then
    v=$(version_of "$PYTHON") || { echo "make: PYTHON=$PYTHON does not run (with pyenv, set PYENV_VERSION too)" >&2; exit 2; }
    supported "$v" || { echo "make: PYTHON=$PYTHON is Python $v; supported: $SUPPORTED" >&2; exit 2; }
    py=$PYTHON
else
    py=""
    for cand in python3.11 python3.12 python3.13 python3; do
        v=$(version_of "$cand") && supported "$v" && { py=$cand; break; }
    done
    [ -n "$py" ] || { echo "make: no Python $SUPPORTED found; pass one: PYTHON=/path/to/python3.12 make test" >&2; exit 2; }
fi
v=$(version_of "$py")

if [ -x "$VENV/bin/python" ]; then
    have=$(version_of "$VENV/bin/python" || echo "broken")
    if [ "$have" != "$v" ]; then
        echo "make: $VENV was made by Python $have, not $py ($v): rebuilding it"
        rm -rf "$VENV"
    fi
fi
if [ -f "$STAMP" ] && [ "$STAMP" -nt pyproject.toml ] && [ "$STAMP" -nt constraints.txt ]; then
    exit 0
fi
echo "make: setting up $VENV with $py (Python $v)"
[ -x "$VENV/bin/python" ] || "$py" -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet -c constraints.txt -e ".[dev]"
"$VENV/bin/python" -m ipykernel install --sys-prefix --name grasp-station --display-name "grasp-station" >/dev/null
touch "$STAMP"
