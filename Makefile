# Two commands on a fresh machine: `make test` and `make demo`. Each builds .venv/ by itself.
# `make package-check` installs the built wheel beside LeRobot 0.4.4; `make test-lerobot-latest` runs the suite
# and the package check beside LeRobot 0.7 (CI runs all three).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl
# pytest-xdist workers; whole test files go to one worker, so a module's fixtures are built once, in the order
# tests/conftest.py gives them (the long ones first); the 20 slowest tests are listed at the end.
PYTEST_WORKERS ?= 2
PYTEST := HF_HUB_OFFLINE=1 $(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile --no-loadscope-reorder --durations=20

.PHONY: test test-fast test-lerobot-latest package-check lint demo

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[aloha,async,bench,dev,kitchen,metaworld,robomimic,lite6,peft,ray]"
	touch $@

lint: $(VENV)/.installed
	$(BIN)/ruff check src tests examples benchmarks
	$(BIN)/ruff format --check src tests examples benchmarks

# Everything, the LeRobot CLI subprocess tests included (offline: no Hub, no ImageNet weights), but for the
# tests marked latest_line, which `make test-lerobot-latest` runs (pyproject.toml's markers say why).
test: lint
	$(PYTEST) -m "not latest_line"

# Without the slow subprocess / simulation tests.
test-fast: $(VENV)/.installed
	$(PYTEST) -m "not slow"

# The sdist and wheel built and checked, the wheel installed into a fresh venv beside LeRobot 0.4.4 and used.
package-check: $(VENV)/.installed
	bash .ci/package_check.sh $(BIN)/python

# The suite again (but for the tests marked host_line) beside the newest LeRobot (0.7) on Python 3.13: a Debian 13 root filesystem built
# and cached by .ci/lerobot_latest.sh (needs root; see docs/compatibility.md).
test-lerobot-latest:
	bash .ci/lerobot_latest.sh "$(CURDIR)"

# Scripted demos -> lerobot-train MEAT -> lerobot-eval on aloha_fast -> stage-wise table (CPU, offline).
demo: $(VENV)/.installed
	BIN=$(BIN) bash examples/demo.sh
