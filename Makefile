# groundctl — every entry point sets up .venv on a fresh machine first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install test lint format bench demo screenshot clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "groundctl needs Python >= 3.11")'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,bench,mocap]"
	touch $(STAMP)

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# pytest exits 5 when it collects nothing; make treats any non-zero exit as failure.
test: lint
	$(BIN)/python -m pytest

# The paper's experiments with every controller (published, mission and re-tuned gains),
# the per-step cost and the sim's speed; writes docs/results.md and its plots.
bench: install
	$(BIN)/groundctl bench all --gains published,mission,tuned --sweeps --step-cost --realtime \
	    --plots docs/results --json docs/results/bench.json --markdown docs/results.md

# The operator console on sim-bridge in loopback: s flies the circle under wind.
demo: install
	$(BIN)/groundctl console --sim

# The README's screenshot, from the real console during a loopback flight.
screenshot: install
	$(BIN)/groundctl console --sim --headless --fly missions/circle-wind.toml \
	    --screenshot docs/console.svg --screenshot-at 22 --quit-after-flight

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache *.egg-info
