# Two commands on a fresh machine: `make demo` (set up + headless pick trials), `make test`.
# Python 3.11-3.13: the first one found, or PYTHON=python3.12 make test (tools/ensure_venv.sh).
VENV := .venv
PY := $(VENV)/bin/python
export PYTHON

.PHONY: demo test setup clean

setup:
	@./tools/ensure_venv.sh

demo: setup
	$(VENV)/bin/grasp-station pick

test: setup
	$(PY) -m pytest

clean:
	rm -rf $(VENV)
