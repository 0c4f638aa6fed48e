# KVRes: `make demo` runs the main job, `make test` runs every check. Both create or reuse
# a virtualenv in .venv of this folder, so a fresh clone needs only Python 3.11+, pip and make.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
SHARED ?= ../shared

.PHONY: demo inspect test lint typecheck architecture browser postgres unit wheel-test clean

# The API tests that run a second time against PostgreSQL (a throw-away server, tests/pg_server.py).
PG_TESTS := $(addsuffix .py,$(addprefix tests/api/test_,database datasets detections export jobs \
  reviews runner queue queue_paging queue_count pipeline demo curation carry_over demo_curation \
  sessions capacity throttle summary_versions))

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || { \
	  echo "python3 -m venv failed; trying virtualenv"; \
	  $(PYTHON) -m pip install --user --quiet virtualenv 2>/dev/null || \
	  $(PYTHON) -m pip install --user --quiet --break-system-packages virtualenv; \
	  $(PYTHON) -m virtualenv $(VENV); }
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

# The review web app with a simulated mission for both rovers, ingested and detected.
demo: $(STAMP)
	$(BIN)/kvres demo

# What KVRes reads from the real MER products: camera models, joints, arm vs flight software.
inspect: $(STAMP)
	$(BIN)/kvres inspect $(SHARED)/reference/mer_edr $(SHARED)/reference/labels

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

# The import contracts in pyproject.toml: kvres_core never imports app, no science module imports
# the simulator, the subsystems stay in their layers.
architecture: $(STAMP)
	$(BIN)/lint-imports

unit: $(STAMP)
	$(BIN)/pytest
	KVRES_TEST_DATABASE=postgresql $(BIN)/pytest -q $(PG_TESTS)

# The wheel alone: built, installed into a fresh virtualenv in a temporary folder, migrated
# (`kvres db upgrade`) and served (`kvres serve`), then asked for a page, a vendored static
# file and the health check. `unit` runs it too, with every other test.
wheel-test: $(STAMP)
	$(BIN)/pytest -q tests/test_wheel.py

# The browser tests drive Debian's chromium; as root on a fresh machine it is installed here.
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } || true

# Debian's PostgreSQL server for the PostgreSQL run of the API tests, installed here as root.
postgres:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null || { \
	  [ "$$(id -u)" = 0 ] && apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null; } || true

test: lint typecheck architecture browser postgres unit

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache .import_linter_cache
