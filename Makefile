# Two commands do everything on a fresh machine:
#   make demo   create .venv if needed, install, run the main job
#   make test   the same set-up, then the tests
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
UV_VERSION := 0.13.15
STAMP := $(VENV)/.flexarm-installed
EXECUTABLES := plant_node shaper_node pd_node ppf_node rls_node excitation_node recorder_node
PREFIX_SHARE := $(VENV)/share
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
# pytest-xdist workers for make test: one per core, at most 4 (the graph tests start
# several processes each); TEST_WORKERS=0 runs them in this process. A test file stays on one worker
# (--dist loadfile), so that a module fixture runs once; --no-loadscope-reorder keeps the
# order tests/conftest.py collects them in, the longest modules first (LONGEST_FIRST).
TEST_WORKERS ?= $(shell $(PYTHON) -c "import os; print(min(4, len(os.sched_getaffinity(0))))")

.PHONY: demo test bench lint setup kernels clean

setup: $(STAMP)

# Editable install of the code, then the files `ros2 run` and ament_index look for,
# laid out as colcon's --symlink-install would: the package marker, package.xml,
# the config, and the executables under lib/flexarm_ros/. The install is uv's (pinned,
# put in the venv by the venv's own pip): the same versions as pip's, in 24 s against
# pip's 55 s on a fresh clone (2026-12-21, this 2-core machine, empty caches, one run
# each, taking turns). uv writes the bytecode, as pip does: with PYTHONDONTWRITEBYTECODE
# (set on these machines and their CI) nothing else would, and every process compiled
# numba, scipy and rclpy again (first sample in process 2.56 s against 1.00 s, medians
# of 5). Where uv cannot reach the index (it reads no pip configuration), pip installs.
$(STAMP): pyproject.toml setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check "uv==$(UV_VERSION)"
	$(VENV)/bin/uv pip install --quiet --compile-bytecode --python $(PY) -e ".[test,bench]" \
	  || { echo "make: uv could not install (above); installing with pip instead" >&2; \
	       $(PY) -m pip install --quiet --disable-pip-version-check -e ".[test,bench]"; }
	install -D -m 644 resource/flexarm_ros $(PREFIX_SHARE)/ament_index/resource_index/packages/flexarm_ros
	install -D -m 644 package.xml $(PREFIX_SHARE)/flexarm_ros/package.xml
	ln -sfn $(CURDIR)/config $(PREFIX_SHARE)/flexarm_ros/config
	mkdir -p $(VENV)/lib/flexarm_ros
	for exe in $(EXECUTABLES); do \
	  test -e $(VENV)/bin/$$exe && ln -sf ../../bin/$$exe $(VENV)/lib/flexarm_ros/$$exe || true; \
	done
	touch $(STAMP)

# Compile the numba kernels into their on-disk cache (a second or so once cached), so
# that the nodes a run or a test starts at once load them instead of compiling each.
# Compile the package's own bytecode too: where PYTHONDONTWRITEBYTECODE is set (it is on
# these machines and their CI), Python never writes it for an editable install, and every
# process compiled the ~110 modules it imports again (0.25 s of CPU per process, measured).
kernels: $(STAMP)
	$(PY) -m compileall -q flexarm_ros plant_node controllers
	$(PY) -m flexarm_ros.runs.warm

demo: kernels
	$(VENV)/bin/flexarm demo --in-process

# The tests marked realtime keep to the wall clock (248 of the suite's 1100 CPU-s on
# 2026-12-25, python benchmarks/run.py testcpu: they are not light). Where this user
# may use SCHED_FIFO (root, or CAP_SYS_NICE: CI is root), they run under SCHED_FIFO 1
# beside the others, which are SCHED_OTHER and cannot preempt them; their output comes
# after the others'. Elsewhere they run afterwards, alone. Two fresh make test runs, one
# after the other (2026-12-24, this 2-core machine, all passing): 6:12 with them beside
# the others, 10:07 with TEST_REALTIME_APART=1.
# A Ctrl-C ends both sessions and removes the realtime one's log.
# TEST_REALTIME_APART=1 runs them afterwards anyway.
TEST_REALTIME_APART ?=
RT_BESIDE := $(if $(TEST_REALTIME_APART),,$(shell chrt -f 1 true 2>/dev/null && echo yes))
TESTS_OTHER := $(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder -m "not realtime"
TESTS_REALTIME := $(PY) -m pytest -m realtime

test: kernels
	$(VENV)/bin/lint-imports --no-cache --no-logo
	@status=0; \
	if [ -n "$(RT_BESIDE)" ]; then \
	  log=$$(mktemp -t flexarm-realtime-tests.XXXXXX); \
	  echo "make: the realtime tests run under SCHED_FIFO 1 beside the others (output in $$log, shown at the end)"; \
	  chrt -f 1 $(TESTS_REALTIME) -o cache_dir=.pytest_cache/realtime > $$log 2>&1 & rt=$$!; \
	  trap 'kill -INT $$rt 2>/dev/null; wait $$rt; rm -f $$log; exit 130' INT TERM; \
	  $(TESTS_OTHER) || status=$$?; \
	  wait $$rt || status=$$?; \
	  echo "make: the realtime tests (SCHED_FIFO 1, beside the others):"; cat $$log; rm -f $$log; \
	else \
	  $(TESTS_OTHER) || status=$$?; \
	  $(TESTS_REALTIME) || status=$$?; \
	fi; \
	exit $$status

bench: kernels
	$(PY) benchmarks/run.py

lint: $(STAMP)
	$(VENV)/bin/ruff check flexarm_ros plant_node controllers tests benchmarks
	$(VENV)/bin/lint-imports --no-cache --no-logo

clean:
	rm -rf $(VENV) build *.egg-info
