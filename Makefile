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

## test: lint, then the whole test suite (exit code 5, "no tests collected", fails too)
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check .

## bench: the simulator's setpoint-stream benchmark
bench: $(STAMP)
	$(BIN)/python scripts/bench_setpoint_stream.py

clean:
	rm -rf $(VENV) build *.egg-info
