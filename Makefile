# Two commands do all the set-up on a fresh machine (see README):
#   make demo   the closed loop of the real nodes over CAN with the simulated motor
#   make test   the test suite
# Both create or reuse .venv (pinned wheels) and the colcon build in install/.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
LOCK := requirements.lock
BENCH_LOCK := benchmarks/requirements.lock
STAMP := $(VENV)/.installed-$(shell sha1sum $(LOCK) | cut -c1-12)
BENCH_STAMP := $(VENV)/.bench-$(shell sha1sum $(BENCH_LOCK) 2>/dev/null | cut -c1-12)
SOURCES := $(shell find pmsm_control config launch foxglove -type f -not -name '*.pyc') setup.py setup.cfg package.xml
BUILT := install/pmsm_control/share/pmsm_control/package.xml
PYTEST_ARGS ?= -q
ARGS ?=

.PHONY: venv build test demo soak bench clean

venv: $(STAMP)

$(STAMP): $(LOCK)
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --disable-pip-version-check -q -r $(LOCK)
	@rm -f $(VENV)/.installed-* && touch $@

build: $(BUILT)

$(BUILT): $(STAMP) $(SOURCES)
	tools/colcon-build

JS_STAMP := test/js/node_modules/.package-lock.json

# The @mcap/core reader used as an independent check of our MCAP files.
$(JS_STAMP): test/js/package-lock.json
	@if command -v npm >/dev/null; then npm ci --no-audit --no-fund --prefix test/js; \
	else echo "npm not found: the @mcap/core cross-checks of make test will fail (install Node.js and npm)"; fi

# PMSM_FULL_TEST=1: everything the suite uses is installed here, so a missing part
# (Node.js, rclpy) fails its tests instead of skipping them (test/conftest.py).
test: build $(JS_STAMP)
	PMSM_FULL_TEST=1 tools/run-local $(VENV)/bin/python -m pytest test $(PYTEST_ARGS)

demo: build
	tools/run-local install/pmsm_control/lib/pmsm_control/closed_loop $(ARGS)

$(BENCH_STAMP): $(BENCH_LOCK) $(STAMP)
	$(VENV)/bin/python -m pip install --disable-pip-version-check -q -r $(BENCH_LOCK)
	@rm -f $(VENV)/.bench-* && touch $@

# the loop under a seeded schedule of faults (docs/soak.md), e.g. ARGS="--minutes 30 --seed 7"
soak: build
	tools/run-local install/pmsm_control/lib/pmsm_control/soak $(ARGS)

bench: build $(BENCH_STAMP)
	tools/run-local benchmarks/run_all

clean:
	rm -rf build install log
