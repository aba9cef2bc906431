# mpcbook: two commands on a fresh machine (Python 3.11 and make are all it needs).
#   make reproduce   set up .venv and run the main job (mpcbook reproduce)
#   make test        set up .venv and run the test suite (chapters included)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: reproduce test test-fast lint book chapters bench clean setup mutation

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,bench,book,campaign]"
	touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/mpcbook reproduce

test: $(STAMP)
	$(BIN)/ruff check mpcbook tests $(wildcard chapters)
	MPLBACKEND=Agg MPCBOOK_QUICK=1 MPCBOOK_COMPILE=0 $(BIN)/python -m pytest -q -n auto --dist loadfile --durations=25

# the fast part while editing: every test but the closed loops and the chapters (`slow`); about 2 minutes on 2 cores
test-fast: $(STAMP)
	$(BIN)/ruff check mpcbook tests $(wildcard chapters)
	MPLBACKEND=Agg MPCBOOK_QUICK=1 MPCBOOK_COMPILE=0 $(BIN)/python -m pytest -q -m "not slow" -n auto --dist loadfile --durations=10

# the chapters unshortened (no MPCBOOK_QUICK), executed in place of the tests' quick run
chapters: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m mpcbook.book --execute-only

# the HTML book (Jupyter Book, warnings as errors) in build/book/_build/html/; QUICK=1 from shortened runs
book: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m mpcbook.book --out build/book $(if $(QUICK),--quick)

bench: $(STAMP)
	$(BIN)/mpcbook bench

# mutation testing (docs/mutation.md): MODULE=mpcbook/x.py for one module, else every module
# of tools/mutation.toml; the scores go to build/mutation/report.md. Not part of `make test`.
MUTATION_STAMP := $(VENV)/.mutation-installed
$(MUTATION_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[mutation]"
	touch $(MUTATION_STAMP)

mutation: $(MUTATION_STAMP)
	$(BIN)/python tools/mutation.py $(MODULE)

lint: $(STAMP)
	$(BIN)/ruff check mpcbook tests $(wildcard chapters)

clean:
	rm -rf $(VENV) build results .pytest_cache
