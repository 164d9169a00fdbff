# One entry point.  Every target builds the virtual environment it needs first, so each
# works on a fresh clone of a machine that has only Python, pip and apt.  Three of them:
# the vehicle's (fcd alone and its kernels compiled ahead of time, `.venv/.installed-daemon`,
# what docs/daemon.md installs), the
# desk's (fcd with the ground station, figures and campaigns) and the tests'.  The versions
# installed are the ones the suite was run against: constraints/daemon.txt (fcd and its
# gcs, plot, campaign and jit extras) and constraints/test.txt (the same, plus the test tools);
# `make constraints` re-resolves both to the newest releases the package index serves.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
DAEMON_ENV = $(VENV)/.installed-daemon
DESK_ENV   = $(VENV)/.installed-desk
TEST_ENV   = $(VENV)/.installed-test
TOOLS_VENV = .venv-tools

.PHONY: demo square test test-fast bench thesis-comparison constraints wheels-check clean

$(DAEMON_ENV): pyproject.toml constraints/daemon.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet --constraint constraints/daemon.txt -e .
	PIP_CONSTRAINT=$(CURDIR)/constraints/daemon.txt $(BIN)/python -m fcd.kernels build || { \
	    echo "fcd: kernels not built ahead of time (gcc, python3-dev): installing numba, whose JIT flies them"; \
	    $(BIN)/pip install --quiet --constraint constraints/daemon.txt -e '.[jit]'; }
	touch $@

$(DESK_ENV): pyproject.toml constraints/daemon.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet --constraint constraints/daemon.txt -e '.[gcs,plot,campaign,jit]'
	touch $@

$(TEST_ENV): pyproject.toml constraints/test.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet --constraint constraints/test.txt -e '.[test]'
	touch $@

## demo: set up, start `fcd run --sitl` in the background and open gcs-tui on it (quitting stops both)
demo: $(DESK_ENV)
	$(BIN)/gcs-tui --sitl

## square: set up, then fly the thesis's GNSS square in SITL (Kalman filter, tuned LQI, gusts);
## prints its table and writes out/gnss-square.png
square: $(DESK_ENV)
	$(BIN)/fcd sim gnss-square --plot out/gnss-square.png

## test: set up, then run the whole test suite (needs root on a fresh machine, for apt-get), a test file
## per worker, one worker per core and at most TEST_WORKERS
TEST_WORKERS ?= 4
test: $(TEST_ENV) toolchain
	$(MAKE) firmware
	$(BIN)/python -m fcd.kernels build
	$(BIN)/python -m pytest -q -n auto --maxprocesses $(TEST_WORKERS) --dist loadfile

## test-fast: set up, then run the fast layer for everyday work: the unit tests but the slow ones (README,
## "Tests"), a test per worker as it frees
test-fast: $(TEST_ENV) toolchain
	$(BIN)/python -m fcd.kernels build
	$(BIN)/python -m pytest -q -m "unit and not slow" -n auto --maxprocesses $(TEST_WORKERS) --dist worksteal

## bench: every benchmark, as a table
bench: $(TEST_ENV) toolchain
	$(MAKE) firmware
	$(BIN)/python -m fcd.kernels build
	$(BIN)/fcd bench --all

## thesis-comparison: regenerate docs/thesis-comparison.md and its plots
thesis-comparison: $(DESK_ENV)
	$(BIN)/fcd compare --out docs/thesis-comparison.md --images docs/img

## constraints: re-resolve constraints/test.txt, then constraints/daemon.txt within it, to the
## newest releases the index serves (pip-tools' pip-compile); then `make test` before committing them
constraints:
	$(PYTHON) -m venv $(TOOLS_VENV)
	$(TOOLS_VENV)/bin/pip install --quiet --upgrade pip pip-tools
	CUSTOM_COMPILE_COMMAND="make constraints" $(TOOLS_VENV)/bin/pip-compile --quiet --upgrade --extra test \
	    --strip-extras --no-emit-index-url --no-emit-find-links --output-file constraints/test.txt pyproject.toml
	CUSTOM_COMPILE_COMMAND="make constraints" $(TOOLS_VENV)/bin/pip-compile --quiet --upgrade \
	    --constraint constraints/test.txt --extra gcs --extra plot --extra campaign --extra jit \
	    --strip-extras --no-emit-index-url --no-emit-find-links \
	    --output-file constraints/daemon.txt pyproject.toml

## wheels-check: does every core dependency (and theirs, and numba, which the kernels' build fetches) have a
## wheel for a vehicle's platform?  pip resolves and downloads them for WHEEL_ARCH (default aarch64) and
## glibc 2.17..2.36 (Debian 9..12), or WHEEL_PLATFORMS as pip's --platform tags (e.g.
## "musllinux_1_2_aarch64"); needs the package index
WHEEL_ARCH ?= aarch64
WHEEL_PLATFORMS ?= $(foreach g,36 35 34 33 32 31 30 29 28 27 26 24 17,manylinux_2_$(g)_$(WHEEL_ARCH)) manylinux2014_$(WHEEL_ARCH)
wheels-check:
	mkdir -p build
	$(PYTHON) -c 'import tomllib; p = tomllib.load(open("pyproject.toml", "rb"))["project"]; \
	    print("\n".join(p["dependencies"] + p["optional-dependencies"]["jit"]))' \
	    > build/core-requirements.txt
	$(PYTHON) -m pip download --quiet --dest build/wheels-$(WHEEL_ARCH) --only-binary=:all: --python-version 3.11 \
	    $(foreach p,$(WHEEL_PLATFORMS),--platform $(p)) --constraint constraints/daemon.txt -r build/core-requirements.txt
	@echo "every core dependency has a wheel for this platform: build/wheels-$(WHEEL_ARCH)"

clean:
	rm -rf $(VENV) $(TOOLS_VENV) out build *.egg-info

# Debian packages the tests need besides the AVR toolchain: gpsd and gpsfake
# (tests/test_gnss_gpsd.py runs a real gpsd through gpsfake), a C compiler and Python's
# headers (the ahead-of-time kernels, python -m fcd.kernels build).
TEST_PACKAGES := gpsd gpsd-clients gcc python3-dev

# toolchain (apt-get, only what is missing) and firmware (the sketch, the simavr
# harness and the host C tests, into build/)
include firmware/arduino/firmware.mk
