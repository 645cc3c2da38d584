# streamosr: `make demo` runs the main job, `make test` runs lint and the fast tests
# (`make test-all` every test, `make test-kernels` the exact ones under every CPU/BLAS path).
# Both create .venv (Python 3.11) if missing and install exactly the versions
# pinned in requirements.lock (with hashes), then the project itself.
PYTHON ?= python3.11
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed
LATEST  = .venv-latest

.PHONY: demo test test-all test-kernels lint bench bench-records bench-record-live bench-record-live-ros2 bench-summary clean venv lock test-latest

$(STAMP): pyproject.toml requirements.lock
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r requirements.lock \
	    || { echo "pip install -r requirements.lock failed; trying once more (a one-off error was seen on a fresh clone)" >&2; \
	         $(BIN)/python -m pip install --quiet --require-hashes --no-deps -r requirements.lock; }
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m pip check
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m streamosr_haptics.workflows.commands.demo

lint: $(STAMP)
	$(BIN)/ruff check .

# Tests run in TEST_JOBS processes (pytest-xdist); the live tests go to one of them, one after
# another (tests/conftest.py). TEST_JOBS=0 runs everything in this process.
TEST_JOBS ?= 2

# The fast tier, for every change: unit, contract, doctests and CLI tests; no real-time zenoh
# session (marker `live`), no wheel install (marker `slow`).
test: lint
	$(BIN)/python -m pytest -n $(TEST_JOBS) --dist loadgroup -m "not live and not slow"

# Every test: the fast tier, the live tests and the install tests.
test-all: lint
	$(BIN)/python -m pytest -n $(TEST_JOBS) --dist loadgroup

# The tests marked `exact` under every CPU/BLAS arithmetic path (scripts/test_kernels.py).
test-kernels: $(STAMP)
	$(BIN)/python scripts/test_kernels.py --jobs $(TEST_JOBS)

bench: $(STAMP)
	$(BIN)/streamosr bench engine

# Benchmark records (docs/bench/): each benchmark's `--json` result with what it was measured on,
# and docs/bench/README.md, the summary table the guides link to (scripts/bench_records.py).
# `make bench-records` runs BENCH_TARGETS in full (about 2 minutes on 2 cores, most of it
# `simulate` and `source`, which generates the full simulated session once into
# ~/.cache/streamosr/); QUICK=1 runs their --quick variants (under a minute). `bench live` takes
# the machine for minutes (--quick: about 3, in full much longer) and measures latency, so it has
# its own target: run it on a machine doing nothing else (LIVE_ARGS: more options for it, e.g.
# "--nice 10 --cpu-latency-us off" on a shared machine). `make bench-summary` only re-renders
# the table from the JSON files already there (offline).
BENCH_TARGETS ?= engine source estimators recogniser ros2 baselines simulate
BENCH_NICE    ?= 10
LIVE_ARGS     ?=

bench-records: $(STAMP)
	nice -n $(BENCH_NICE) $(BIN)/python scripts/bench_records.py run $(BENCH_TARGETS) $(if $(QUICK),--quick)

bench-record-live: $(STAMP)
	$(BIN)/python scripts/bench_records.py run live $(if $(QUICK),--quick) --bench-args "$(LIVE_ARGS)"

bench-record-live-ros2: $(STAMP)
	$(BIN)/python scripts/bench_records.py run live-ros2

bench-summary:
	$(PYTHON) scripts/bench_records.py render

# Refresh requirements.lock to the newest releases the pyproject ranges allow
# (run by a developer, then `make test`; commit both files together).
lock:
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet 'uv>=0.9,<1'
	$(BIN)/uv pip compile pyproject.toml --extra dev --generate-hashes \
	    --python-version 3.11 --python-platform x86_64-manylinux_2_28 --upgrade \
	    --no-header --custom-compile-command "make lock" -o requirements.lock

# The way to test an upgrade (not run in CI): a separate venv with the newest
# versions the pyproject ranges allow, ignoring the lock, then lint and tests.
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e '.[dev]'
	$(LATEST)/bin/python -m pip list --format=freeze > $(LATEST)/versions.txt
	$(LATEST)/bin/ruff check .
	$(LATEST)/bin/python -m pytest -n $(TEST_JOBS) --dist loadgroup -m "not live and not slow"

clean:
	rm -rf build .pytest_cache
	find . -path ./.venv -prune -o -path ./.venv-latest -prune -o \( -name '*.nbi' -o -name '*.nbc' \) -print | xargs rm -f
