# Each target creates .venv when it is missing and installs in the order these machines need:
# torch==2.13.0 first (a CPU wheel), then the project with its extras.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
# make demo RUNS=50 for the paper's 50 Monte Carlo runs (3 keep the demo's work near 1 min 16 s here)
RUNS ?= 3

.PHONY: install demo tutorial test test-slow test-fuzz test-distributed test-install docs bench lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[rl,dev]'
	rm -f $(VENV)/.installed-*
	touch $@

install: $(STAMP)

$(VENV)/.bench-installed: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[rl,dev,bench]'
	touch $@

demo: $(STAMP)
	$(BIN)/tdoa-swarm compare --scenario paper --runs $(RUNS) --out results/paper --workers 2

# train -> evaluate -> GIF (examples/tutorial.py; 4 min 21 s here); the suite runs its --quick form
tutorial: $(STAMP)
	$(BIN)/python examples/tutorial.py --out tutorial

# Hypothesis profiles (tests/conftest.py): "ci" is derandomized, so every clean clone draws the
# same examples; "fuzz" is a longer randomized search with new examples every run.
# The fast suite runs on TEST_WORKERS processes (pytest-xdist; 2: CI's cores), tests handed out
# as workers free up (worksteal); TEST_WORKERS=0 runs it in this process.
TEST_WORKERS ?= 2
test: $(STAMP)
	HYPOTHESIS_PROFILE=ci $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal

# The distributed suite in its own venv: ray[rllib] pins gymnasium==1.2.2 (the default install stays free of Ray).
RAY_VENV := .venv-ray
RAY_STAMP := $(RAY_VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)

$(RAY_STAMP): pyproject.toml
	test -x $(RAY_VENV)/bin/python || $(PYTHON) -m venv $(RAY_VENV)
	$(RAY_VENV)/bin/python -m pip install -q --upgrade pip
	$(RAY_VENV)/bin/python -m pip install -q torch==2.13.0
	$(RAY_VENV)/bin/python -m pip install -q -e '.[rl,dev,distributed]'
	rm -f $(RAY_VENV)/.installed-*
	touch $@

test-distributed: $(RAY_STAMP)
	OMP_NUM_THREADS=1 RAY_DEDUP_LOGS=0 HYPOTHESIS_PROFILE=ci $(RAY_VENV)/bin/python -m pytest -q -m distributed

# The README's install lines, one after the other from a fresh venv (.venv-core, removed after):
# pip install -e . (no torch, no matplotlib) runs the snippets and compare; then the plots, rl and
# bench extras, each checked as it lands (the distributed line: make test-distributed).
CORE_VENV := .venv-core
test-install:
	rm -rf $(CORE_VENV)
	$(PYTHON) -m venv $(CORE_VENV)
	$(CORE_VENV)/bin/python -m pip install -q --upgrade pip
	$(CORE_VENV)/bin/python -m pip install -q -e .
	$(CORE_VENV)/bin/python tests/install_check.py core
	$(CORE_VENV)/bin/python -m pip install -q -e '.[plots]'
	$(CORE_VENV)/bin/python tests/install_check.py plots
	$(CORE_VENV)/bin/python -m pip install -q torch==2.13.0
	$(CORE_VENV)/bin/python -m pip install -q -e '.[rl]'
	$(CORE_VENV)/bin/python tests/install_check.py rl
	$(CORE_VENV)/bin/python -m pip install -q -e '.[bench]'
	$(CORE_VENV)/bin/python tests/install_check.py bench
	rm -rf $(CORE_VENV)

# The documentation site: the task pages and the env page generated from the registry and the env
# classes (docs/_scripts/gen_pages.py), then Sphinx with every warning an error (a broken link too).
$(VENV)/.docs-installed: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[rl,dev,docs]'
	touch $@

docs: $(VENV)/.docs-installed
	$(BIN)/python docs/_scripts/gen_pages.py
	$(BIN)/sphinx-build -q -W --keep-going -b html docs docs/_build/html
	@echo "the site: docs/_build/html/index.html"

test-slow: $(STAMP)
	HYPOTHESIS_PROFILE=ci $(BIN)/python -m pytest -q -m slow

test-fuzz: $(STAMP)
	HYPOTHESIS_PROFILE=fuzz $(BIN)/python -m pytest -q -m "not slow" tests/test_geometry.py tests/test_locate.py \
		tests/test_tracker_motion.py tests/test_fuzz.py

bench: $(VENV)/.bench-installed
	$(BIN)/python benchmarks/bench_core.py
	$(BIN)/python benchmarks/bench_env.py
	$(BIN)/python benchmarks/bench_pso.py

lint: $(STAMP)
	$(BIN)/ruff check tdoa_env baselines agents tests benchmarks examples docs
	$(BIN)/mypy

clean:
	rm -rf $(VENV) $(RAY_VENV) $(CORE_VENV) results runs .pytest_cache .ruff_cache .mypy_cache
