# One command each on a fresh clone: the first use creates .venv and installs curio into it.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo known-answers test test-slow bench pictures lint format clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found; run 'make PYTHON=/path/to/python3.11 ...'"; exit 2; }
	@echo "make: creating the virtual environment $(VENV) with $(PYTHON)"
	$(PYTHON) -m venv $(VENV)
	@echo "make: installing curio-robot (editable) and its dependencies into $(VENV): jax, flax, brax,"
	@echo "      OpenCV, numba and the rest, several hundred MB on a first install"
	@# uv installs the same pinned set as pip in about a tenth of the time (12 s against 85 s in a
	@# fresh clone, BENCHMARKS.md); where uv cannot be had or cannot reach the index, pip does it.
	@# --compile-bytecode writes every package's .pyc now, as pip does by default: where Python
	@# may not write them itself (PYTHONDONTWRITEBYTECODE, as on CI's machine, or a read-only
	@# venv) every process would compile jax's, flax's and scipy's source again at each start
	@# (`import curio.agents.rooms` 4.9 s without, 2.4 s with; the suite's CPU: BENCHMARKS.md)
	@if [ -z "$(CURIO_PIP)" ] && $(BIN)/python -m pip install --quiet uv && $(BIN)/uv pip install --compile-bytecode --python $(BIN)/python -e '.[dev,robot,replay]'; then \
	  echo "make: installed with uv (make CURIO_PIP=1 ... installs with pip instead)"; \
	else \
	  [ -n "$(CURIO_PIP)" ] || echo "make: uv did not install; installing with pip instead (minutes)"; \
	  $(BIN)/python -m pip install --quiet --upgrade pip && \
	  $(BIN)/python -m pip install --progress-bar on -e '.[dev,robot,replay]'; \
	fi
	@echo "make: installed; $(BIN)/curio is the command (or: source $(BIN)/activate)"
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/curio surprise --config surprise_pen --seeds 4 --out runs/surprise --overwrite

known-answers: $(STAMP)
	$(BIN)/curio known-answers --out runs/known_answers

# the suite's processes (pytest-xdist), whole test modules each. 3 on CI's two cores: the robot's
# tests wait on real time (a fake Create driving for seconds) and leave a core idle, which a
# third process fills (the whole suite, side by side: 243 s against 285 s, 248 s against 266 s
# with 2; BENCHMARKS.md). Each process holds its own JAX (a few GB at most)
TEST_WORKERS ?= 3

test: $(STAMP) lint
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=20

test-slow: $(STAMP)  ## the suite with its long checks (CURIO_SLOW=1): full-length runs, the wheel install
	CURIO_SLOW=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	$(BIN)/python scripts/bench_horde.py --sweep --markdown BENCHMARKS.md
	$(BIN)/python scripts/bench_envs.py --markdown BENCHMARKS.md
	$(BIN)/python scripts/bench_robot.py --duration 60 --markdown BENCHMARKS.md
	$(BIN)/python scripts/bench_models.py --markdown BENCHMARKS.md
	$(BIN)/python scripts/bench_replay.py --markdown BENCHMARKS.md

pictures: $(STAMP)
	$(BIN)/python scripts/render_frames.py --out docs/images

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
