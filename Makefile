# groundctl — every entry point sets up .venv on a fresh machine first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install test lint format bench fuzz demo screenshot interop clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "groundctl needs Python >= 3.11")'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,bench,mocap,campaign]"
	touch $(STAMP)

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# pytest exits 5 when it collects nothing; make treats any non-zero exit as failure.
# Workers (pytest-xdist): most of the suite's time is real-time flights waiting on the
# clock; worksteal evens out the long ones at the end. Three on two cores where a flight
# can run above the CPU-bound tests beside it (sim-bridge at niceness -10, groundctl's
# loop at -5: labspec/priority.py; this 2-core VM: 9.6 min, and 11.4 with another
# program busy on a core, against 11-12 min with two); two where raising a priority is
# refused (at normal priority a third worker starved the flights off their bounds).
TEST_WORKERS := $(shell $(PYTHON) -c 'import os; os.setpriority(os.PRIO_PROCESS, 0, -10)' 2>/dev/null && echo 3 || echo 2)

test: lint
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist worksteal

# The paper's experiments with every controller (published, mission and re-tuned gains),
# the per-step cost and the sim's speed; writes docs/results.md and its plots.
bench: install
	$(BIN)/groundctl bench all --gains published,mission,tuned --sweeps --step-cost --realtime --latency \
	    --plots docs/results --json docs/results/bench.json --markdown docs/results.md

# The fuzz and fault suite at full size (make test runs it bounded): 100,000 datagrams of
# MAVLink into sim-bridge and of NatNet into groundctl, extreme values of every field
# included, and 20 SIGKILLs of a flying groundctl; prints the README's reliability figures.
fuzz: install
	FUZZ_DATAGRAMS=100000 FUZZ_KILLS=20 $(BIN)/python -m pytest tests/fuzz tests/e2e/test_faults.py -p no:cacheprovider -q

# Flights on real PX4 firmware (PX4 SITL with SIH, in a mocap lab): build it as
# ../shared/px4-sitl/README.md says and set PX4_SITL_ROOTFS. INTEROP_FLIGHTS=1 for a quick
# pass (about 20 min); the default 5 flights per configuration take about 75 min. Prints one
# table of every flight and writes docs/interop.md and docs/px4-attitude-bode.png;
# INTEROP_DOCS=merge with a -k selection replaces only the rows it flies (marked so).
interop: install
	@test -n "$(PX4_SITL_ROOTFS)" || { echo "make interop flies real PX4 SITL: build it (../shared/px4-sitl/README.md) and set PX4_SITL_ROOTFS to its rootfs folder" >&2; exit 2; }
	GROUNDCTL_INTEROP=1 $(BIN)/python -m pytest tests/interop -p no:cacheprovider -v

# The operator console on sim-bridge in loopback: s flies the circle under wind.
demo: install
	$(BIN)/groundctl console --sim

# The README's screenshot, from the real console during a loopback flight.
screenshot: install
	$(BIN)/groundctl console --sim --headless --fly missions/circle-wind.toml \
	    --screenshot docs/console.svg --screenshot-at 22 --quit-after-flight

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache *.egg-info
