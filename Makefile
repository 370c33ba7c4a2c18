# Two entry points: `make run` (set up, fly the demo scenario, print the report)
# and `make test` (set up, lint, run every test).  Everything else is a helper.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: run test test-fast lint format bench clean images compose-certs compose-up compose-fly compose-viz compose-down \
	compose-region-up compose-region-fly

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

# Two passes (tests/conftest.py says which test goes where): the suite shared out over
# TEST_WORKERS processes, then the tests that judge wall-clock deadlines under load of
# their own, alone.  The planners' numba kernels are compiled first, once, so the workers
# load them from the cache instead of each compiling them at the same time.
# Where Docker answers, the image the compose tests use is built first, while nothing
# else runs (3 minutes cold; seconds once built): built by the compose tests themselves
# it took four times as long beside the other workers and held up the whole pass.  A
# failed build here is not fatal: the compose tests build again and report what fails.
TEST_WORKERS ?= 4
test: lint
	@if docker info >/dev/null 2>&1; then $(MAKE) --no-print-directory images || true; fi
	$(BIN)/python -m aatc.planning.warmup
	$(BIN)/python -m pytest tests -q -n $(TEST_WORKERS) --dist loadgroup -m "not serial" --durations=80
	$(BIN)/python -m pytest tests -q -m serial --durations=40

test-fast: $(STAMP)
	$(BIN)/python -m pytest tests/unit -q -x -n 2

bench: $(STAMP)
	$(BIN)/aatc bench-suite scenarios/*.json

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache

# The cluster in containers (docs/deploy.md).  `images` builds the one image offline
# (a debootstrapped base, a host-downloaded wheelhouse); set BASE_IMAGE=python:3.11-slim
# where a registry can be reached.  A second run takes seconds.
COMPOSE ?= $(shell docker compose version >/dev/null 2>&1 && echo "docker compose" || echo docker-compose)
AATC_ROUTER1_PORT ?= 7711
AATC_ROUTER2_PORT ?= 7712
# Mutual TLS (docs/security.md): the host flies as the deployment's operator.
COMPOSE_CERTS ?= deploy/certs
COMPOSE_CONNECT := --connect tls/127.0.0.1:$(AATC_ROUTER1_PORT) --connect tls/127.0.0.1:$(AATC_ROUTER2_PORT) \
	--config $(COMPOSE_CERTS)/zenoh/operator.json5
COMPOSE_SCENARIO ?= scenarios/great_london_beehive.json

images: $(STAMP)
	PYTHON=$(BIN)/python deploy/build-images.sh

# The deployment's CA and identities (kept when present; a re-run adds what is new).
compose-certs: $(STAMP)
	$(BIN)/aatc certs --out $(COMPOSE_CERTS) --compose --embed

compose-up: images compose-certs
	AATC_CERTS_DIR=$(abspath $(COMPOSE_CERTS)) $(COMPOSE) up -d
	COMPOSE="$(COMPOSE)" deploy/compose-wait.sh 300

compose-fly: $(STAMP)
	$(BIN)/aatc run $(COMPOSE_SCENARIO) $(COMPOSE_CONNECT) --out out/compose

compose-viz: $(STAMP)
	$(BIN)/aatc viz out/compose

compose-down:
	$(COMPOSE) --profile bench down -v --remove-orphans

# The same containers as a region cluster (deploy/compose.region.yml laid over the main
# file): long journeys, every route that leaves an area from the planner replicas, the
# store made from the region's airspace on the first start.  `make compose-down` ends it.
COMPOSE_REGION_FILES := docker-compose.yml:deploy/compose.region.yml

compose-region-up: images compose-certs
	COMPOSE_FILE=$(COMPOSE_REGION_FILES) AATC_CERTS_DIR=$(abspath $(COMPOSE_CERTS)) $(COMPOSE) up -d
	COMPOSE_FILE=$(COMPOSE_REGION_FILES) COMPOSE="$(COMPOSE)" deploy/compose-wait.sh 300
	COMPOSE_FILE=$(COMPOSE_REGION_FILES) $(COMPOSE) logs --no-color precompute | tail -2

compose-region-fly: $(STAMP)
	$(BIN)/aatc run scenarios/region/thames_valley.json $(COMPOSE_CONNECT) --out out/compose-region
