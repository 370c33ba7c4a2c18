# Two entry points: `make run` (set up, fly the demo scenario, print the report)
# and `make test` (set up, lint, run every test).  Everything else is a helper.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: run test test-fast lint format bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# Flies over Zenoh: `aatc run` starts an embedded dev node (router + service) on a free
# loopback port and the bench's drones talk to it through the client library.
run: $(STAMP)
	$(BIN)/aatc run scenarios/demo.json --out out/demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

test: lint
	$(BIN)/python -m pytest tests -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest tests/unit -q -x

bench: $(STAMP)
	$(BIN)/aatc bench-suite scenarios/*.json

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
