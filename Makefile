# The two commands of the README. Each one makes its own virtual environment.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,cluster]'
	touch $(STAMP)

## demo: start the simulator and fly a short demo flight against it over MAVLink
demo: $(STAMP)
	$(BIN)/offboard-lander demo

## test: lint, then the whole test suite (pytest-xdist): the lockstep and unit tests on two workers,
## then the real-time ones on three, as many at once as the machine keeps up with
## (tests/machine_share.py). Both phases run; either failing fails, and so does exit code 5 ("no
## tests collected").
PYTEST := $(BIN)/python -m pytest -q
test: $(STAMP)
	$(BIN)/ruff check .
	$(PYTEST) -n 2 -m "not realtime and not install"; a=$$?; \
	  $(PYTEST) -n 3 --dist worksteal -m "realtime or install"; b=$$?; \
	  for rc in $$a $$b; do if [ $$rc -eq 5 ]; then echo "pytest collected no tests in a phase: failing"; exit 1; fi; done; \
	  if [ $$a -ne 0 ]; then exit $$a; fi; exit $$b

lint: $(STAMP)
	$(BIN)/ruff check .

## bench: the simulator's setpoint-stream benchmark
bench: $(STAMP)
	$(BIN)/python scripts/bench_setpoint_stream.py

clean:
	rm -rf $(VENV) build *.egg-info
