# Developer and CI entry points. Everything runs from the project's virtual
# environment in .venv; the requirements are declared in setup.py (ranges) and installed at
# the exact versions of requirements-lock.txt (made by .ci/lock.py).

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
RUFF   := $(VENV)/bin/ruff
# Written after a successful install; (re)install when the packaging files change.
STAMP  := $(VENV)/.installed

.PHONY: venv test test-unit test-node test-system mutation planted-bugs lint demo demo-unknown clean distclean

venv: $(STAMP)

$(STAMP): setup.py setup.cfg pyproject.toml package.xml requirements-lock.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -c requirements-lock.txt -e '.[bench,test]'
	touch $@

lint: venv
	$(RUFF) check .
	$(PY) -m ppo_explorer.param_files --check
	$(PY) -m ppo_explorer.reference --check

# Lint and tests both run, so one run reports every failure; either failing fails.
# The suite runs on TEST_WORKERS processes (pytest-xdist): the process tests in one group
# on one worker, the in-process tests on all (test/conftest.py). One worker more than the
# cores: the missions' processes spend much of their time waiting, and on 2 cores a third
# worker takes the suite from about 9 to under 8 minutes. TEST_WORKERS=0: one process.
# The slowest tests' durations end the report.
TEST_WORKERS ?= $(shell echo $$(( $$(nproc) + 1 )))
# The JUnit XML gives the tests and time per layer (.ci/layer_times.py, docs/TESTING.md).
PYTEST_PARALLEL := -n $(TEST_WORKERS) --dist loadgroup --durations=25 --junitxml=build/test-results.xml

test: venv
	@status=0; \
	echo "+ $(RUFF) check ."; $(RUFF) check . || status=1; \
	echo "+ $(PY) -m pytest -q $(PYTEST_PARALLEL)"; $(PY) -m pytest -q $(PYTEST_PARALLEL) || status=1; \
	$(PY) .ci/layer_times.py build/test-results.xml || status=1; \
	exit $$status

# One group of the suite (docs/ARCHITECTURE.md): pure units, in-process nodes, processes.
test-unit test-node test-system: venv
	$(PY) -m pytest -q $(PYTEST_PARALLEL) test/$(@:test-%=%)

# Mutation score of the pure cores, one module at a time with its own unit tests (mutmut;
# hours on 2 cores for all of them, so not part of make test or CI). MODULES=... picks some;
# the table goes to stdout and build/mutation/scores.md (docs/TESTING.md).
MODULES ?=
mutation: venv
	$(PY) .ci/mutation.py $(MODULES)

# The ten one-line bugs that once passed every unit test, each planted in a scratch copy:
# each must fail the tests named for it (docs/TESTING.md).
planted-bugs: venv
	$(PY) .ci/planted_bugs.py

# The full mission over DDS: world, coordinator and 4 agents as separate processes on
# the shipped office map; writes out/demo/report.json and out/demo/mission.png.
demo: venv
	$(PY) -m ppo_explorer.mission --out out/demo

# A building nobody has mapped: 4 frontier agents explore a generated office with range sensors,
# the team map growing on /map; writes out/demo-unknown/report.json and mission.png.
demo-unknown: venv
	$(PY) -m ppo_explorer.mission --unknown-map --map office:24:16:1 --robots 4 \
	    --policy frontier --time-scale 15 --out out/demo-unknown

clean:
	rm -rf build install log out .pytest_cache .ruff_cache .hypothesis *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

# Also removes the virtual environment (recreating it takes several minutes).
distclean: clean
	rm -rf $(VENV)
