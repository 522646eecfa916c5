# walkerd: set-up and the everyday commands. Everything runs from a venv in .venv.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

# The main job: the S-shape walk of the paper's Section V, summary printed, plots in out/.
demo: $(STAMP)
	$(VENV)/bin/walker-sim scenarios/s-shape.yaml --out out/s-shape

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) bench/bench_controller.py
	$(PY) bench/bench_protocol.py

clean:
	rm -rf $(VENV) out build *.egg-info
