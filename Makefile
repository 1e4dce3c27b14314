# Developer entry points. Every target installs the project into $(VENV) first (once),
# from this repository's own files, so they work on a fresh machine: `make run` the package
# and its plots (what the main job needs), the other targets the test extra too, both with
# the exact releases CI tests (constraints.txt).
VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
RUN_STAMP := $(VENV)/.sb3_corridor-installed
STAMP := $(VENV)/.sb3_corridor-test-installed
PIP_INSTALL = $(PY) -m pip install --quiet -c constraints.txt

.PHONY: install run baselines test test-fast lint format bench mutants figures

$(VENV)/bin/python:
	@$(PYTHON) -c 'import sys; v = sys.version_info; sys.exit(0 if v >= (3, 11) else "sb3_corridor needs Python >= 3.11; $(PYTHON) is %d.%d (make PYTHON=python3.11 ...)" % v[:2])'
	$(PYTHON) -m venv $(VENV)

$(RUN_STAMP): setup.cfg pyproject.toml constraints.txt | $(VENV)/bin/python
	$(PIP_INSTALL) -e ".[plots]"
	touch $(RUN_STAMP)

$(STAMP): $(RUN_STAMP)
	$(PIP_INSTALL) -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

# the main job: train GNN-MAPPO from scratch on the congested benchmark (--preset quick),
# evaluate its best checkpoint against the baselines on held-out seeds at 67 % and 100 %
# CVs, and draw one episode of its rescue lane beside the rule's, all into the run folder
# (docs/figures.md: the measured time)
RUN_DIR = $$(ls -td logs/mappo/congested-quick_*/ | head -n 1)
RUN_EPISODES ?= 50
run: $(RUN_STAMP)
	$(PY) -m sb3_corridor.train --algo mappo --scenario congested --preset quick
	for rate in 0.67 1.0; do \
	  $(PY) -m sb3_corridor.evaluate --scenario congested --policy $(RUN_DIR)best_model.zip \
	    nocontrol throttle heuristic yield-always empty --cv-rate $$rate \
	    --episodes $(RUN_EPISODES) --seed 1 --json $(RUN_DIR)eval_cv$$rate.json \
	    || exit 1; \
	done
	$(PY) -m sb3_corridor.plot episode --scenario congested --policy $(RUN_DIR)best_model.zip \
	  --compare heuristic --cv-rate 0.67 --seed 1 --out $(RUN_DIR)episode
	@echo "run folder: $(RUN_DIR) (eval_cv0.67.json, eval_cv1.0.json, episode/road.png)"

# the baselines alone (no training), on the default scenario
baselines: $(STAMP)
	$(PY) -m sb3_corridor.evaluate

test: $(STAMP)
	$(PY) -m pytest -q

# the fast tier: no SUMO, no subprocesses (under a minute; tests/conftest.py guards it)
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

lint: $(STAMP)
	$(PY) -m ruff check sb3_corridor tests
	$(PY) -m ruff format --check sb3_corridor tests

format: $(STAMP)
	$(PY) -m ruff format sb3_corridor tests
	$(PY) -m ruff check --fix sb3_corridor tests

bench: $(STAMP)
	$(PY) -m sb3_corridor.benchmark env

# one-line mutations of the core modules against the tests that should catch them, on a
# temporary copy of the repository (docs/testing.md lists the survivors)
mutants: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) tools/mutants.py
