# Two commands on a fresh machine: `make test` and `make demo`. Each builds .venv/ by itself.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: test test-fast lint demo

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[aloha,bench,dev]"
	touch $@

lint: $(VENV)/.installed
	$(BIN)/ruff check src tests examples
	$(BIN)/ruff format --check src tests examples

# Everything, the LeRobot CLI subprocess tests included (offline: no Hub, no ImageNet weights).
test: lint
	HF_HUB_OFFLINE=1 $(BIN)/python -m pytest -q

# Without the slow subprocess / simulation tests.
test-fast: $(VENV)/.installed
	HF_HUB_OFFLINE=1 $(BIN)/python -m pytest -q -m "not slow"

# Scripted demos -> lerobot-train MEAT -> lerobot-eval on aloha_fast -> stage-wise table (CPU, offline).
demo: $(VENV)/.installed
	BIN=$(BIN) bash examples/demo.sh
