# Two commands on a fresh machine:  `make run` (main job) and `make test` (whole suite).
# Both create .venv in the repo root and install the project into it first (`make setup`, idempotent).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.silc_ros-installed
SOURCES := $(shell find silc_ros msg_tools -name '*.py' -o -name '*.xml' 2>/dev/null) setup.py setup.cfg package.xml requirements.txt
OUT ?= out

.PHONY: setup run sim test test-fast bench soak soak-kills clean

setup: $(STAMP)

# requirements.txt pins the `afm` extra too (AFM file readers, scikit-image): make setup = pip install '.[afm]'
$(VENV)/.deps-installed: requirements.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

# compiles every numba kernel of the silc_ros that python imports here, or loads it from its on-disk cache
WARM_UP := from silc_ros.model import deposition; from silc_ros.laws import admm_kernels, spectral_kernels; \
	from silc_ros.loop import update_kernels; deposition.warm_up(); admm_kernels.warm_up(); \
	spectral_kernels.warm_up(); update_kernels.warm_up()

# the last step compiles the numba kernels of the installed package once, into its cache (nodes only load them)
$(STAMP): $(VENV)/.deps-installed $(SOURCES)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --force-reinstall .
	rm -rf build *.egg-info
	cd / && $(CURDIR)/$(PY) -c "$(WARM_UP)"
	touch $@

## main job: the 25-layer cell job (SILC-MPC test 4), bag + PNG report in $(OUT)/
run: setup
	$(VENV)/bin/silc-cell --test 4 --layers 25 --seed 0 --bag $(OUT)/cell_test4 --force

## headless 25-layer comparison of tests 1-6 (plot + table in $(OUT)/)
sim: setup
	$(VENV)/bin/silc-sim --compare 1,2,3,4,5,6 --layers 25 --seed 0 --plot $(OUT)/compare.png --json $(OUT)/compare.json

# TEST_WORKERS pytest workers, a test file per worker (its module fixtures stay together), the files in the order
# of tests/conftest.py (long DDS files first; --no-loadscope-reorder: else xdist hands out the files with the
# most tests first, which left the long cell files, of a few tests each, for the end); every DDS graph
# takes a ROS_DOMAIN_ID of its own (tests/conftest.py locks them), so workers never see each other.
# Four on 2 cores: a DDS test spends much of its time waiting for its nodes, another worker fills the CPU.
TEST_WORKERS ?= 4
# The tests run from the repo root, so they and the processes they start import the source tree, whose numba
# cache a fresh clone lacks: it is filled once here (about 7 s, 1 s when filled), not by every process that
# starts before the first one has written it (each compiling for several seconds of CPU). So is its bytecode:
# where the environment sets PYTHONDONTWRITEBYTECODE (this machine's does), no process writes a .pyc, and each
# of the suite's ~500 processes compiled the package's sources again (about 0.1 s of CPU each).
define TEST_PREPARE
	$(PY) -m compileall -q silc_ros msg_tools
	$(PY) -c "$(WARM_UP)"
endef

test: setup
	$(TEST_PREPARE)
	$(PY) -m pytest -q -p no:cacheprovider -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder --durations=15 -r fER --rerun-show-tracebacks tests

## the tests that start no process and no DDS graph (markers `dds` / `process`, pytest.ini), in under a minute
test-fast: setup
	$(TEST_PREPARE)
	$(PY) -m pytest -q -p no:cacheprovider -n auto --dist loadfile -m "not dds and not process" tests

## speed and memory benchmarks (tables + ratios; not tests)
bench: setup
	$(PY) benchmarks/bench_update_laws.py
	$(PY) benchmarks/bench_plant.py
	$(PY) benchmarks/bench_constrained.py
	$(PY) benchmarks/bench_rmc.py
	$(PY) benchmarks/bench_cell.py
	$(PY) benchmarks/bench_report.py
	$(PY) benchmarks/bench_foxglove.py
	$(PY) benchmarks/bench_b2b.py
	$(PY) benchmarks/bench_afm.py
	$(PY) benchmarks/bench_idle_nodes.py

## 50 consecutive cell jobs: no hang, no leaked process, flat fds and memory
soak: setup
	$(PY) benchmarks/soak_cell.py

## 50 printer SIGKILLs at random layers (10 jobs): 0 messages missing from the bags
soak-kills: setup
	$(PY) benchmarks/soak_printer_kills.py

clean:
	rm -rf $(VENV) build *.egg-info $(OUT)
