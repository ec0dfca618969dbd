# metacomp-lite: every entry point a researcher needs, each one creating the environment first.
# `make reproduce` and `make test` are the two commands of the README.

SHELL := /bin/bash
PY_BOOT ?= python3
VENV    := .venv
PY      := $(VENV)/bin/python
UV      := $(VENV)/bin/uv
UV_VERSION := 0.13.8
PROFILE ?= quick
OUT     ?= results/$(PROFILE)
# Tests run single-threaded-deterministic; keep BLAS from oversubscribing the 2 cores.
export PYTHONHASHSEED := 0

.PHONY: setup test test-fast reproduce meta-budget many-seeds rerun-check notebooks bench lock clean help

help:
	@echo "make reproduce   - set up .venv, run notebooks 01-09 at PROFILE=$(PROFILE), regenerate paper_figures/"
	@echo "make meta-budget - after make reproduce: notebook 10 (meta-training's share), then 09 again"
	@echo "make many-seeds  - after make reproduce: notebook 11 (Table I at N_SEEDS=$(N_SEEDS) seeds), then 09 again"
	@echo "make rerun-check - PROFILE twice, the default CPU kernels against RERUN_ENV's; which verdicts change"
	@echo "make test        - set up .venv, run the unit tests and the papermill smoke runs"
	@echo "make test-fast   - unit tests only (no notebooks)"
	@echo "make bench       - speed/memory benchmarks -> benchmarks/results/*.json"
	@echo "make notebooks   - regenerate notebooks/*.ipynb from their jupytext .py twins"
	@echo "make lock        - re-resolve environment.lock with uv (needs network to PyPI)"

# The stamp depends on the lock and pyproject, so `make setup` is idempotent and cheap when nothing changed.
$(VENV)/.stamp: environment.lock pyproject.toml
	@test -x $(PY) || $(PY_BOOT) -m venv $(VENV)
	@test -x $(UV) || $(PY) -m pip install -q "uv==$(UV_VERSION)"
	VIRTUAL_ENV=$(abspath $(VENV)) $(UV) pip sync -q environment.lock
	VIRTUAL_ENV=$(abspath $(VENV)) $(UV) pip install -q --no-deps -e .
	@touch $@

setup: $(VENV)/.stamp

test: setup
	$(PY) -m pytest -q

test-fast: setup
	$(PY) -m pytest -q -m "not notebooks"

reproduce: setup
	$(VENV)/bin/metacomp reproduce --profile $(PROFILE) --out $(OUT) --figures paper_figures

meta-budget: setup
	$(VENV)/bin/metacomp reproduce --profile $(PROFILE) --out $(OUT) --figures paper_figures \
		--notebooks 10_meta_budget 09_paper_tables_and_figures

# Table I's question at N_SEEDS trained models (notebook 11): after make reproduce, only the further seeds train
N_SEEDS ?= 15
many-seeds: setup
	$(VENV)/bin/metacomp reproduce --profile $(PROFILE) --out $(OUT) --figures paper_figures \
		--notebooks 11_many_seeds 09_paper_tables_and_figures --parameter N_SEEDS=$(N_SEEDS)

# Another machine's round-off on this one: torch's kernels below the CPU's best. ATen's scalar kernels (oneDNN's
# convolutions unchanged) cost 1.3x a training step on an AVX2 CPU; adding ONEDNN_MAX_CPU_ISA=SSE41 costs 2.6x (on an
# AVX-512 CPU use RERUN_ENV="ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2"); the fast tests run under it too.
# RERUN_NOTEBOOKS: a subset for both runs (e.g. "01_data_preparation ... 05_online_adaptation": Table I, S1, S2).
RERUN_ENV ?= ATEN_CPU_CAPABILITY=default
RERUN_NOTEBOOKS ?=
# the comparison and the rerun floor it measures (rerun_noise.json), which notebook 09 reads from paper_figures/rerun_check;
# the check ends by rendering paper_figures from the first run with that floor: the figures notebooks 02-08 drew in that
# run are copied first (the learning curve, Tables II, III and V's figures), so that every file comes from one store
RERUN_OUT ?= paper_figures/rerun_check
# RERUN_HOLDOUT: a rerun_noise.json of another pair (e.g. paper_figures/rerun_check/holdout_floor_binomial_profile.json):
# the verdicts decided a third time with that floor, an out-of-sample test of the pair's own
RERUN_HOLDOUT ?=
# RERUN_A: a committed store of an earlier run (e.g. paper_figures/rerun_check/store.csv.gz, which the check writes) in
# place of the first run: only the second runs (one leg, e.g. on another machine: RERUN_ENV= for its default kernels),
# and paper_figures are rendered from it
RERUN_A ?=
RERUN_RENDER = results/$(PROFILE)-kernels-$(if $(RERUN_A),b,a)
rerun-check: setup
ifeq ($(RERUN_A),)
	$(VENV)/bin/metacomp reproduce --profile $(PROFILE) --out results/$(PROFILE)-kernels-a \
		--figures results/$(PROFILE)-kernels-a/paper_figures $(if $(RERUN_NOTEBOOKS),--notebooks $(RERUN_NOTEBOOKS))
endif
	env $(RERUN_ENV) $(VENV)/bin/metacomp reproduce --profile $(PROFILE) --out results/$(PROFILE)-kernels-b \
		--figures results/$(PROFILE)-kernels-b/paper_figures $(if $(RERUN_NOTEBOOKS),--notebooks $(RERUN_NOTEBOOKS))
	env $(RERUN_ENV) $(PY) -m pytest -q -m "not notebooks"
	$(PY) scripts/rerun_check.py $(or $(RERUN_A),results/$(PROFILE)-kernels-a) results/$(PROFILE)-kernels-b \
		--profile $(PROFILE) --out $(RERUN_OUT) --env-b "$(RERUN_ENV)" $(if $(RERUN_HOLDOUT),--holdout $(RERUN_HOLDOUT))
	find $(RERUN_RENDER)/paper_figures -maxdepth 1 -type f -exec cp {} paper_figures/ \;
	$(VENV)/bin/metacomp reproduce --profile $(PROFILE) --out $(RERUN_RENDER) --figures paper_figures \
		--notebooks 09_paper_tables_and_figures
	gzip -n -c $(RERUN_RENDER)/store/results.csv > $(RERUN_OUT)/store.csv.gz

notebooks: setup
	$(VENV)/bin/jupytext --update --to ipynb notebooks/[0-9]*.py

bench: setup
	$(PY) benchmarks/run_all.py --profile quick --out benchmarks/results

lock:
	@test -x $(UV) || $(MAKE) setup
	$(UV) pip compile pyproject.toml --extra dev --universal --python-version 3.11 -o environment.lock

clean:
	rm -rf $(VENV) .pytest_cache
