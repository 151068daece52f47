PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast lint typecheck docs bench clean thesis-figures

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

# notebooks 02 and 03 at the thesis' trial counts (table 6.1: 1000 trials); figures in
# docs/figures/thesis (a few minutes on 2 cores)
thesis-figures: $(STAMP)
	mkdir -p build && cd notebooks && for nb in 02_attitude_laws 03_point_to_point; do \
	  ILC_OPT_NOTEBOOK_SIZE=full ILC_OPT_NOTEBOOK_FIGDIR=../docs/figures/thesis \
	  MPLBACKEND=Agg ../$(BIN)/python $$nb.py > ../build/$$nb.full.txt || exit 1; done

bench: $(STAMP)
	$(BIN)/ilc-opt bench

clean:
	rm -rf $(VENV) results build
