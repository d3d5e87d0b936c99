# Bootstrap and everyday commands. Only Python 3.11 is needed on the machine.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO_STAMP := $(VENV)/.installed-demo

.PHONY: venv test demo bench lint clean

# everything: flying, the simulator, the research tools (torch, SB3, gymnasium) and the test tools
venv: $(STAMP)

# torch is installed first at the pin the CPU wheel on these machines carries,
# so that the [train] extra's loose range is already satisfied and pip fetches nothing big.
# pip would compile all ~12,000 installed modules (~27 s, most of them never imported: MAVProxy's vtk and opencv,
# sympy); instead the stack is imported once, which compiles and caches the ~2,200 modules it loads, and anything
# imported later is compiled on its first import.
STACK_IMPORTS := import torch, stable_baselines3, gymnasium, optuna, numba, scipy.linalg, matplotlib.pyplot, \
	mavsdk, pymavlink.mavutil, MAVProxy.mavproxy, hypothesis, pytest, xdist, psycopg, pgserver, tensorboard, \
	supervisor.cli, supervisor.learning.cli, sim_bridge.cli, mission.cli
$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) on PATH (or: make PYTHON=python3 ...)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile torch==2.13.0
	$(BIN)/python -m pip install --quiet --no-compile -e '.[train,dev]'
	PYTHONDONTWRITEBYTECODE= $(BIN)/python -W ignore -c '$(STACK_IMPORTS)'
	touch $(STAMP)

# the demo's light install: what flying and the simulator need (the [sim] extra: numba), no torch
$(DEMO_STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) on PATH (or: make PYTHON=python3 ...)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[sim]'
	touch $(DEMO_STAMP)

lint: venv
	$(BIN)/ruff check .

# three pytest workers per core (pytest-xdist), each test file kept on one worker (module fixtures): many tests
# wait on simulated flights, links and real-time peers rather than compute (sim-bridge, the daemon and the CLIs are
# forked from the warm workers, tests/forkproc.py, so a start costs no import), and with two per core the cores
# idled ~40 % of the run; files in the order tests/conftest.py gives (long first). With bytecode caching on (an
# empty PYTHONDONTWRITEBYTECODE, should the environment set it) collecting takes half the CPU.
TEST_WORKERS ?= $(shell echo $$(( 3 * $$(nproc 2>/dev/null || echo 1) )))

test: venv
	$(BIN)/ruff check .
	PYTHONDONTWRITEBYTECODE= $(BIN)/python -m pytest tests -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

demo: $(DEMO_STAMP)
	$(BIN)/python -m supervisor.tools.demo

# runs every benchmark with --markdown (the list and its settings: BENCHES in mission/tools/benchreport.py) and
# rewrites docs/benchmarks.md with the latest run only; the git log keeps the earlier ones
bench: venv
	$(BIN)/python -m mission.tools.benchreport --output docs/benchmarks.md

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
