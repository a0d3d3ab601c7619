# The two commands of the README's quickstart.  Each creates .venv as needed.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test test-fast lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,view-test,rl,dask,dev]"
	touch $(STAMP)

# the `train` extra (torch CPU) for the tests of `swarmsearch train`: a local CPU wheel of torch
# when the machine keeps one in /opt/wheels (PyPI's Linux torch is the CUDA build, ~3 GB)
TRAIN_STAMP := $(VENV)/.installed-train
$(TRAIN_STAMP): $(STAMP)
	@w=$$(ls /opt/wheels/torch-*+cpu-*.whl 2>/dev/null | head -1); \
	if [ -n "$$w" ]; then $(BIN)/python -m pip install --quiet "$$w"; fi
	$(BIN)/python -m pip install --quiet -e ".[train]"
	touch $(TRAIN_STAMP)

## run: set up and run the main job
run: $(STAMP)
	$(BIN)/swarmsearch reproduce --quick --out runs/reproduce

## test: set up, type-check (mypy) and run the whole test suite (slow statistical checks included)
test: $(STAMP) $(TRAIN_STAMP)
	$(BIN)/python -m mypy src/swarmsearch
	$(BIN)/python -m pytest -n 2 -q

## test-fast: the suite without the slow statistical checks
test-fast: $(STAMP) $(TRAIN_STAMP)
	$(BIN)/python -m pytest -n 2 -q -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check src tests

clean:
	rm -rf $(VENV) runs .pytest_cache
