# bondcal — set-up and everyday commands. Everything goes into .venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/bondcal init demo-study --profile quick --force
	$(BIN)/bondcal run demo-study/study.toml

# pytest-xdist workers; 0: one process. Each test file stays on one worker (its module fixtures run
# once). On the shared 2-core machine 2 workers were slower than one process (13 min 15 s against
# 9 min 20 s for a fresh clone, back to back): the bad-input corpus already runs two children at a
# time and bounds the wall time, and the extra processes cost CPU. Try TEST_WORKERS=4 on more cores.
TEST_WORKERS ?= 0

# the kernels are compiled (or loaded) once by `bondcal warmup` before pytest, so that the test
# workers load numba's cache instead of compiling the same kernels side by side
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/bondcal warmup
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_engine.py
	$(BIN)/python benchmarks/bench_packing.py
	$(BIN)/python benchmarks/bench_targets.py
	$(BIN)/python benchmarks/bench_stats.py
	$(BIN)/python benchmarks/bench_surrogate.py
	$(BIN)/python benchmarks/bench_study.py
	$(BIN)/python benchmarks/bench_fidelity.py
	$(BIN)/python benchmarks/bench_calibration.py --engine analytic

clean:
	rm -rf $(VENV) demo-study build *.egg-info src/*.egg-info
