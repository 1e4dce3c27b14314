# Developer entry points. Every target installs the project into $(VENV) first (once),
# from this repository's own files, so they work on a fresh machine.
VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.sb3_corridor-installed

.PHONY: install run test lint format bench

$(STAMP): setup.cfg pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

# the main job: evaluate the baselines on the default scenario and print the table
run: $(STAMP)
	$(PY) -m sb3_corridor.evaluate

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(PY) -m ruff check sb3_corridor tests
	$(PY) -m ruff format --check sb3_corridor tests

format: $(STAMP)
	$(PY) -m ruff format sb3_corridor tests
	$(PY) -m ruff check --fix sb3_corridor tests

bench: $(STAMP)
	$(PY) -m sb3_corridor.benchmark env
