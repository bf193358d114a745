# Two entry points, both self-installing on a fresh Debian/Ubuntu machine:
#   make demo   venv + install + in-process demo (SITL and autopilot on python-can's virtual bus)
#   make test   venv + test deps (+ user-mode-linux when root) + lint + unit tests + SITL tests over vcan0
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out/demo

.PHONY: venv demo test unit sitl-test lint bench bench-deps deb-deps clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

venv: $(BIN)/python
	$(BIN)/pip install -q -e '.[test]'

demo: venv
	$(BIN)/ukwial demo --out $(OUT)

# Debian packages for the vcan0 harness: user-mode Linux carries the CAN modules this kernel lacks.
deb-deps:
	@if [ "$$(id -u)" = 0 ] && ! command -v linux.uml >/dev/null 2>&1; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq user-mode-linux kmod iproute2 gcc libc6-dev >/dev/null; \
	fi

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

unit: venv
	$(BIN)/pytest -q -n 2 -m "not sitl"

sitl-test: venv deb-deps
	UKWIAL_SITL_SERIAL=1 deploy/sitl-tests $(BIN)/pytest -q --durations=10

test: venv deb-deps lint unit sitl-test

# Stone Soup and CasADi: the tracking bench's comparison and the avoidance bench's optimum.
bench-deps: venv
	$(BIN)/pip install -q -e '.[test,bench]'

bench: bench-deps deb-deps
	$(BIN)/ukwial bench loop --out out/bench
	deploy/with-vcan -- $(BIN)/ukwial bench loop --can socketcan:vcan0 --out out/bench-vcan0

clean:
	rm -rf $(VENV) out
