# The two commands of the README. Each one makes its own virtual environment.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

## demo: start the simulator and fly a short demo flight against it over MAVLink
demo: $(STAMP)
	$(BIN)/offboard-lander demo

## test: lint, then the whole test suite (pytest-xdist): the lockstep and unit tests on two workers,
## then the real-time ones on three, as many at once as the machine keeps up with
## (tests/machine_share.py). Exit code 5, "no tests collected", fails too.
PYTEST := $(BIN)/python -m pytest -q
test: $(STAMP)
	$(BIN)/ruff check .
	$(PYTEST) -n 2 -m "not realtime and not install"; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; [ $$rc -eq 0 ] || exit $$rc; \
	  $(PYTEST) -n 3 --dist worksteal -m "realtime or install"; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest collected no real-time tests: failing"; exit 1; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check .

## bench: the simulator's setpoint-stream benchmark
bench: $(STAMP)
	$(BIN)/python scripts/bench_setpoint_stream.py

clean:
	rm -rf $(VENV) build *.egg-info
