# One entry point.  Both targets build the virtual environment first, so each works
# on a fresh clone of a machine that has only Python, pip and apt.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed

.PHONY: demo test bench thesis-comparison clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

## demo: set up, then fly the thesis's GNSS square in SITL (Kalman filter, tuned LQI, gusts);
## prints its table and writes out/gnss-square.png
demo: $(STAMP)
	$(BIN)/fcd sim gnss-square --plot out/gnss-square.png

## test: set up, then run the whole test suite (needs root on a fresh machine, for apt-get)
test: $(STAMP) toolchain
	$(MAKE) firmware
	$(BIN)/python -m pytest -q

## bench: every benchmark, as a table
bench: $(STAMP) toolchain
	$(MAKE) firmware
	$(BIN)/fcd bench --all

## thesis-comparison: regenerate docs/thesis-comparison.md and its plots
thesis-comparison: $(STAMP)
	$(BIN)/fcd compare

clean:
	rm -rf $(VENV) out build *.egg-info

# Debian packages the tests need besides the AVR toolchain: gpsd and gpsfake
# (tests/test_gnss_gpsd.py runs a real gpsd through gpsfake).
TEST_PACKAGES := gpsd gpsd-clients

# toolchain (apt-get, only what is missing) and firmware (the sketch, the simavr
# harness and the host C tests, into build/)
include firmware/arduino/firmware.mk
