# nanoswarm — the only commands a newcomer needs: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install pyc demo test bench firmware-size screenshots lint clean

install: $(STAMP)

KERNELS := $(wildcard agent/csrc/*.c agent/csrc/*.h) setup.py
CC ?= cc

$(STAMP): pyproject.toml $(KERNELS)
	@command -v $(CC) > /dev/null || command -v gcc > /dev/null || command -v clang > /dev/null || \
	  { echo "nanoswarm: a C compiler is needed to build the on-board kernels (e.g. apt-get install gcc)" >&2; exit 1; }
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -m pip install -q --disable-pip-version-check --upgrade pip 2>&1 | grep -v '^WARNING' || true
	@$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[bridge,dev]' 2>&1 | grep -v '^WARNING' || true
	@$(BIN)/python -c "import zenoh, numpy, scipy, msgpack, rerun, cflib, pytest, agent._grid, agent._slam, agent._sight, agent._align, agent._rssi"
	@touch $(STAMP)

# Compiled modules for every process of a run: where PYTHONDONTWRITEBYTECODE is set, each
# one would otherwise compile the project's sources afresh (0.05-0.1 s of CPU a process).
pyc: $(STAMP)
	@$(BIN)/python -m compileall -q agent world protocol deploy bench > /dev/null

# The paper's mission: three UAVs exploring two adjacent rooms for 180 s, at 4x real time,
# in a live viewer (native with a display, else a web page on 127.0.0.1; its URL is printed).
demo: pyc
	$(BIN)/nanoswarm run --world two_rooms --agents 3 --duration 180 --speed 4 --viewer --out runs/demo --overwrite $(DEMO_ARGS)

test: pyc
	$(BIN)/nanoswarm --version
	$(BIN)/ruff check agent world protocol deploy tests bench
	$(BIN)/mypy
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

# Every benchmark into bench/results.json, then its tables into docs/benchmarks.md and the README.
bench: pyc
	$(BIN)/python -m bench.run
	$(BIN)/python -m bench.render

# The on-board kernels cross-compiled for the Crazyflie's Cortex-M4: their flash and RAM
# (skips with a note without arm-none-eabi-gcc: apt-get install gcc-arm-none-eabi libnewlib-dev).
firmware-size: $(STAMP)
	@$(BIN)/python -m bench.firmware

# Pictures of the viewer in headless Chromium (`nanoswarm view` of 3 and of 16 UAVs, and the
# live viewer of a run), each checked for what it must show; saved in a temporary folder whose
# path is printed (skips with a note without Chromium; docs/viewer.md).
screenshots: pyc
	$(BIN)/python -m bench.screenshots $(SCREENSHOTS_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) runs bench/runs build .pytest_cache .mypy_cache .ruff_cache agent/*.so
