# KneeFES: `make demo` (the main job), `make test` (lint, then the whole suite: CI) and `make test-fast`
# (lint, then the suite without the tests marked slow). All build .venv when missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# CPU build of PyTorch (the RL baselines); installed first so that nothing pulls a multi-GB CUDA build.
TORCH ?= torch==2.13.0

.PHONY: demo lint test test-fast fuzz bench clean-venv

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q "$(TORCH)"
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m lab.demo
	$(BIN)/python evaluate.py

lint: $(STAMP)
	$(BIN)/python -m ruff check .

test: lint  # one pytest worker per core, as test-fast; an idle worker takes tests from a busy one (worksteal)
	$(BIN)/python -m pytest -q -p no:cacheprovider -n auto --dist worksteal

test-fast: lint  # one pytest worker per core (pytest-xdist, in the dev extra)
	$(BIN)/python -m pytest -q -p no:cacheprovider -n auto --dist worksteal -m "not slow"

# the fuzzing suite with many more examples than CI runs (tests/test_fuzz.py; minutes)
fuzz: $(STAMP)
	HYPOTHESIS_PROFILE=fuzz $(BIN)/python -m pytest -q -p no:cacheprovider tests/test_fuzz.py

bench: $(STAMP)
	$(BIN)/python -m fes_gym.bench

clean-venv:
	rm -rf $(VENV)
