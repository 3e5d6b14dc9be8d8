# One entry point for users and CI. `make test` and `make demo` create .venv on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export PYTHONHASHSEED ?= 0

.PHONY: setup test test-all lint demo analyze clean

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	# CPU build of torch first: an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[train,dev]'
	touch $@

setup: $(VENV)/.installed

# The default tier (what CI runs): everything but the tests marked slow. The tests that
# bound wall-clock time (marked realtime) run alone, one at a time, after the rest have run
# on two workers: a neighbour's fit on the other core would be measured as their jitter.
# A file's tests stay on one worker, so module fixtures and servers are made once.
PYTEST_WORKERS ?= 2
test: setup
	$(PY) -m pytest -q -m "not slow and not realtime" -n $(PYTEST_WORKERS) --dist loadfile
	$(PY) -m pytest -q -m "realtime and not slow"

# Every test: the default tier as above, then the slow tier (long fits that use every
# core, real-time walks) one test at a time.
test-all: test
	$(PY) -m pytest -q -m slow

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	# The robot side (policies/, every room of deploy/ and the helpers they import) is typed
	# and kept to Python 3.8; tests/test_robot_side.py checks that these paths cover it.
	$(PY) -m mypy dogzilla_gait/policies dogzilla_gait/deploy dogzilla_gait/emulator dogzilla_gait/commands/emulate.py
	$(VENV)/bin/vermin -t=3.8- --violations --no-tips --eval-annotations dogzilla_gait/policies dogzilla_gait/deploy dogzilla_gait/atomic.py dogzilla_gait/errors.py dogzilla_gait/arguments.py dogzilla_gait/reading.py
	# The layers (pyproject.toml [tool.importlinter]): which part may import which.
	$(VENV)/bin/lint-imports

analyze: setup
	$(VENV)/bin/dogzilla-gait analyze --out runs/analyze

# The main job: a quickstart PPO run (4.5-8 min on 2 cores, depending on their load), then
# its gait against the thesis baseline at 0.10 m/s, both scored by the same evaluator.
DEMO_STAMP := $(shell date +%Y%m%d-%H%M%S)
DEMO_RUN ?= runs/quickstart-$(DEMO_STAMP)
demo: setup
	$(VENV)/bin/dogzilla-gait train --config configs/quickstart.yaml --out $(DEMO_RUN)
	$(VENV)/bin/dogzilla-gait evaluate --gait configs/gaits/thesis.json --target-speed 0.1
	$(VENV)/bin/dogzilla-gait evaluate --gait $(DEMO_RUN)/best_gait.json --target-speed 0.1
	@echo "run directory: $(DEMO_RUN)  (report with video: $(VENV)/bin/dogzilla-gait evaluate $(DEMO_RUN))"
	@echo "the commands are in $(VENV): . $(VENV)/bin/activate, then dogzilla-gait --help"

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
