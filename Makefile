# gcomreg developer entry points. Every target creates or updates .venv itself.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip

.PHONY: demo example test test-fast bench peers lint reproduce clean

# Byte-compiled files are cached (__pycache__, ignored by git) even where the environment turns
# that off: without the cache pytest re-compiles and re-rewrites every test module at each run
# (about 5 s of the collection on 2 cores).
unexport PYTHONDONTWRITEBYTECODE

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

# One stamp per set of extras; re-installed whenever pyproject.toml changes.
$(VENV)/.installed-base: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e .
	@touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e ".[test]"
	@touch $@

$(VENV)/.installed-dev: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e ".[test,dev]"
	@touch $@

# The quick MCAT noise study (64³): the paper's Tables I-III, Figs. 1-2 and its claims tested over
# noise replicates. The quick profile has 5 replicates (3-4 minutes on 2 cores); the demo runs
# DEMO_REPLICATES of them (2: about 2 minutes). make demo DEMO_REPLICATES=5 runs them all.
DEMO_REPLICATES ?= 2
demo: $(VENV)/.installed-base
	@echo "Quick MCAT study with $(DEMO_REPLICATES) noise replicates (the quick profile has 5; make demo DEMO_REPLICATES=5)"
	$(BIN)/gcomreg run workflows/mcat_noise.yaml --set profile=quick --set replicates=$(DEMO_REPLICATES) \
		--output out/mcat_noise-quick --jobs 2
	@echo "Report: out/mcat_noise-quick/report.md (results.json, figures and provenance.json beside it)"

# Estimate a known motion between two images the example makes (a few seconds).
example: $(VENV)/.installed-base
	$(BIN)/python examples/estimate_known_motion.py

# The paper's three studies at the paper's sizes (128³, 20 replicates each; several hours on 2 cores:
# docs/studies.md, "Time", gives each study's measured or extrapolated full-profile time).
reproduce: $(VENV)/.installed-base
	$(BIN)/gcomreg run workflows/mcat_noise.yaml --output out/mcat_noise --jobs 2
	$(BIN)/gcomreg run workflows/anthropomorphic.yaml --output out/anthropomorphic --jobs 2
	$(BIN)/gcomreg run workflows/gated_ed_es.yaml --output out/gated_ed_es --jobs 2
	@echo "Reports: out/mcat_noise/report.md out/anthropomorphic/report.md out/gated_ed_es/report.md"

# The whole suite, the slow study-level tests too (a few minutes on 2 cores), on both cores.
test: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=25

# Everything but the tests marked @pytest.mark.slow (whole studies and workflows, process and Dask
# tests, any test over about 1 s): about 75 s on 2 cores (1198 tests, 2026-12-22), for the edit-test loop.
# make test still runs them all.
test-fast: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "not slow"

# The peers' own environment for the side-by-side benchmark (PyTomography with the CPU build of
# torch; kept out of .venv and out of the test extras). If it cannot be built the benchmark says so.
PEERS := .venv-peers
$(PEERS)/.installed:
	$(PYTHON) -m venv $(PEERS)
	$(PEERS)/bin/python -m pip install -q torch==2.13.0 pytomography
	@touch $@

peers:
	@$(MAKE) $(PEERS)/.installed || echo "peers: could not build $(PEERS); the peer benchmarks will skip PyTomography"

bench: $(VENV)/.installed-test peers
	scripts/install-system-tools.sh --bench
	$(BIN)/python benchmarks/run.py --out docs/benchmarks.md

lint: $(VENV)/.installed-dev
	$(BIN)/ruff check gcomreg tests benchmarks examples
	$(BIN)/ruff format --check gcomreg tests benchmarks examples
	$(BIN)/mypy

clean:
	rm -rf $(VENV) $(PEERS) .pytest_cache .mypy_cache .ruff_cache
