# bondcal — set-up and everyday commands. Everything goes into .venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench install clean

# uv installs the same packages from the same index as pip, several times faster (a fresh clone's
# install took 27 s against 3 min 23 s with pip on this project's machine); where uv cannot be
# installed or fails, pip does it. --compile-bytecode as pip does: where PYTHONDONTWRITEBYTECODE is set
# (as on this machine) a venv without .pyc files recompiles every imported module in every process
# (pytest took 508 s instead of 211 s).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q uv || true
	if test -x $(BIN)/uv && $(BIN)/uv pip install -q --compile-bytecode --python $(BIN)/python -e '.[test]'; then :; \
	else $(BIN)/python -m pip install -q --upgrade pip && $(BIN)/python -m pip install -q -e '.[test]'; fi
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/bondcal init demo-study --profile quick --force
	$(BIN)/bondcal run demo-study/study.toml

# pytest-xdist workers; 0: one process. Each test file stays on one worker (its module fixtures run
# once). Since the bad-input corpus forks its cases from one server instead of starting 258
# interpreters, 2 workers are faster on the 2-core machine: pytest 222 s against 378 s in one
# process (981 tests, idle machine). Before that change 2 workers were slower (13 min 15 s against
# 9 min 20 s for a fresh clone). TEST_WORKERS=0 runs one process; try 4 on more cores.
TEST_WORKERS ?= 2

# the kernels are compiled (or loaded) once by `bondcal warmup` before pytest, so that the test
# workers load numba's cache instead of compiling the same kernels side by side
#
# bondcal's own modules are compiled to bytecode here too (compileall skips what is up to date): an
# editable install leaves src/ without .pyc files, and where PYTHONDONTWRITEBYTECODE is set every
# interpreter the tests start (two workers, the corpus's fresh processes and its ~290 forked cases,
# each `python -m bondcal` of a test) compiled the 34,000 lines it imports again, about 1 CPU s for all
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/python -m compileall -q src
	$(BIN)/bondcal warmup
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder --hypothesis-profile=repeatable

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_engine.py
	$(BIN)/python benchmarks/bench_packing.py
	$(BIN)/python benchmarks/bench_targets.py
	$(BIN)/python benchmarks/bench_stats.py
	$(BIN)/python benchmarks/bench_surrogate.py
	$(BIN)/python benchmarks/bench_study.py
	$(BIN)/python benchmarks/bench_report_scale.py --runs 20000
	$(BIN)/python benchmarks/bench_fidelity.py
	$(BIN)/python benchmarks/bench_calibration.py --engine analytic

clean:
	rm -rf $(VENV) demo-study build *.egg-info src/*.egg-info
