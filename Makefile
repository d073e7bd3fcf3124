# The two commands a fresh clone needs:  `make main-job`  and  `make test`.
# Everything is installed into ./.venv from PyPI; nothing has to be installed by hand.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
CREATED = $(VENV)/.created
# What the main job needs (`.[all]`: service, PostgreSQL driver, worker), and the development
# install (`.[dev]`: all, tests, lint, benchmarks) that every other target uses.
RUNTIME = $(VENV)/.installed-runtime
STAMP   = $(VENV)/.installed
# setuptools reports on every editable install of this flat layout that folders named like the
# package take precedence over it (an InformationOnly warning, which pip shows as a
# BuildBackendWarning): true by design here (gpdmp/ is the package, docs/decisions/0001), so
# it is filtered by its text; every other warning of the build still shows.
EDITABLE = PYTHONWARNINGS="ignore:Editable installation:UserWarning" $(BIN)/pip install --quiet -e

.PHONY: main-job test test-fast lint bench clean

$(CREATED):
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	touch $(CREATED)

$(RUNTIME): pyproject.toml | $(CREATED)
	$(EDITABLE) '.[all]'
	touch $(RUNTIME)

# dev includes all: the runtime stamp is satisfied too.
$(STAMP): pyproject.toml | $(CREATED)
	$(EDITABLE) '.[dev]'
	touch $(STAMP) $(RUNTIME)

main-job: $(RUNTIME)
	$(BIN)/python -m gpdmp.worker.main_job

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# The PostgreSQL tests use this machine kind's server by default (skipped where none answers;
# .ci/run makes them required).
TEST_POSTGRES ?= postgresql+psycopg://postgres@127.0.0.1:5432/test

test: lint
	GPDMP_TEST_POSTGRES_URL="$${GPDMP_TEST_POSTGRES_URL:-$(TEST_POSTGRES)}" $(BIN)/pytest

# The inner loop: the unit tests (no process, server, database or long learning; markers in
# tests/conftest.py), no lint. `pytest -m "not slow"` adds the service's API tests on SQLite.
test-fast: $(STAMP)
	$(BIN)/pytest -m "not slow and not db" -q

# The service benchmark also measures PostgreSQL when this server answers (as on this machine kind).
BENCH_POSTGRES ?= postgresql+psycopg://postgres@127.0.0.1:5432/test

bench: $(STAMP)
	GPDMP_BENCH_POSTGRES_URL="$${GPDMP_BENCH_POSTGRES_URL:-$(BENCH_POSTGRES)}" $(BIN)/python -m benchmarks $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache
