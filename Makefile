# walkerd: set-up and the everyday commands. Everything runs from a venv in .venv.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo suite test test-fast lint typecheck bench wheel deb clean

setup: $(STAMP)

# (pip install -e compiles walkerd/control/_replan.c in place: again when it changes)
$(STAMP): pyproject.toml setup.py walkerd/control/_replan.c
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,bench,cluster]'
	touch $(STAMP)

# The main job: the daemon and the plant emulator on a built-in virtual bus, walking the
# S-shape of the paper's Section V in simulated time; summary printed, plots in out/demo/.
demo: $(STAMP)
	$(VENV)/bin/walkerd demo --out out/demo

# The real-walker suite: every scenario of scenarios/realistic held to its target
# (targets.yaml), beside the paper's walker in the same run; table and JSON in out/suite/.
suite: $(STAMP)
	$(VENV)/bin/walker-sim --suite scenarios/realistic --out out/suite --jobs 2

test: $(STAMP)
	$(PY) -m pytest

# The edit loop: the tests without the `slow` marker (whole closed-loop walks, runs of a
# second or more); `make test` runs them all.
test-fast: $(STAMP)
	$(PY) -m pytest -m "not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# mypy, configured in pyproject.toml ([tool.mypy]): strict on walkerd.control and the protocol.
typecheck: $(STAMP)
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) bench/bench_controller.py
	$(PY) bench/bench_protocol.py
	$(PY) bench/bench_daemon.py
	$(PY) bench/bench_peers.py
	$(PY) bench/bench_sweep.py

# Packaging (docs/deployment.md): the sdist and the self-contained wheel in dist/, and the
# Debian package for the walker's PC (a venv under /opt/walkerd from the wheel and
# constraints.txt; needs dpkg-deb and python3.11-venv from apt).
wheel: $(STAMP)
	deploy/build-wheel.sh --out dist --python $(PY)

deb: $(STAMP)
	PYTHON=$(PY) deploy/build-deb.sh --out dist

clean:
	rm -rf $(VENV) out build dist *.egg-info
