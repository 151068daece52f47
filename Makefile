PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast lint typecheck docs bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

run: $(STAMP)
	MPLBACKEND=Agg $(BIN)/ilc-opt run problems/opl_inspection.py --out results/opl_inspection

test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest
	$(BIN)/ruff check .
	$(BIN)/python -m mypy

# the unit tier: everything not marked slow (< 60 s)
test-fast: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -m "not slow"

typecheck: $(STAMP)
	$(BIN)/python -m mypy

docs: $(STAMP)
	$(BIN)/python -m sphinx -W -b html docs build/docs

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/ilc-opt bench

clean:
	rm -rf $(VENV) results build
