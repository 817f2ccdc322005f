# Two commands do all the set-up on a fresh machine:
#   make demo   -- create .venv, install, run a whole demo session (the paper's protocol) headless
#   make test   -- create .venv, install, run the test suite
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast lint bench bench-study venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

DEMO_OUT ?= runs/demo-$(shell date +%Y%m%d-%H%M%S)

demo: $(STAMP)
	$(VENV)/bin/bbw-sim session --subject 01 --out $(DEMO_OUT) --plot

# first everything that needs no CI bus, on both cores (the timing-sensitive modules, tests/conftest.py
# TIMING_MODULES, one after the other on one worker); then the bus tests alone, one at a time: a real-time
# trial beside the rest of the suite starves its log writer and plant, as a loaded rig PC would
test: $(STAMP) lint
	$(PY) -m pytest -q -n 2 --dist loadgroup -m "not bus"
	$(PY) -m pytest -q -m bus

# ruff (pyproject.toml [tool.ruff]): lint, and the code formatted as ruff format writes it
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# a developer's edit loop: everything that needs no CI bus and is not marked slow (tests/conftest.py)
test-fast: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadgroup -m "not bus and not slow"

bench: $(STAMP)
	tools/ci-bus run -- sh -c '$(VENV)/bin/bbw-sim bench --rig "$$BBW_CI_RIG_CONFIG" --with-plant --seconds 10'

# trial-steps/s of one trial, of a study on one core and on all cores, the 16-driver study's wall time
bench-study: $(STAMP)
	$(PY) -m bbw_sim.bench.study --drivers 16

clean:
	rm -rf $(VENV) runs .pytest_cache
