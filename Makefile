# The two commands a fresh clone needs:  `make main-job`  and  `make test`.
# Everything is installed into ./.venv from PyPI; nothing has to be installed by hand.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed

.PHONY: main-job test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

main-job: $(STAMP)
	$(BIN)/python -m gpdmp.worker.main_job

# mypy checks the package under its import names: a tree of symlinks mirroring the package-dir
# mapping of pyproject.toml (see [tool.mypy] there), laid anew on each run.
MYPY_TREE = build/mypy/gpdmp

lint: $(STAMP)
	$(BIN)/ruff check .
	rm -rf $(MYPY_TREE) && mkdir -p $(MYPY_TREE)
	ln -s $(CURDIR)/gpdmp/*.py $(CURDIR)/gpdmp/py.typed $(MYPY_TREE)/
	for d in service worker migrations assets; do ln -s $(CURDIR)/$$d $(MYPY_TREE)/$$d; done
	$(BIN)/mypy

test: lint
	$(BIN)/pytest

# The service benchmark also measures PostgreSQL when this server answers (as on this machine kind).
BENCH_POSTGRES ?= postgresql+psycopg://postgres@127.0.0.1:5432/test

bench: $(STAMP)
	GPDMP_BENCH_POSTGRES_URL="$${GPDMP_BENCH_POSTGRES_URL:-$(BENCH_POSTGRES)}" $(BIN)/python -m benchmarks $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache build/mypy
