# Two commands do everything on a fresh machine:
#   make demo   - create .venv on first use, install pamtune, run `pamtune demo`
#   make test   - the same set-up, then the whole test suite
# Both compile the shipped parameter sets' simulators first (`make precompile`: once per machine
# and version, one process per core, ~1 min on 2 cores; a cached one loads in ~0.5 s), so the first
# `pamtune simulate`/`tune` does not wait for a compile. The cache is $$PAMTUNE_CACHE_DIR or
# ~/.cache/pamtune/harness.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench venv precompile clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --disable-pip-version-check --upgrade pip
	$(BIN)/pip install -q --disable-pip-version-check -e '.[test,peers]'
	touch $(STAMP)

venv: $(STAMP)

precompile: $(STAMP)
	$(BIN)/python -m pamtune.plants.precompile

demo: precompile
	$(BIN)/pamtune demo

test: precompile
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) reports .pytest_cache
