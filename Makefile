# One virtualenv for everything; re-installed whenever pyproject.toml changes.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

## make demo: the main job on the embedded default configuration
demo: $(STAMP)
	$(BIN)/gcs demo

## make test: the whole test suite
test: $(STAMP)
	$(BIN)/python -m pytest -q

## make bench: speed measurements (not part of the test suite)
bench: $(STAMP)
	$(BIN)/python bench/bench_step.py
	$(BIN)/python bench/bench_serve.py
	$(BIN)/python bench/bench_experiments.py --only all

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
