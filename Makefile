# The two quick-start targets each set up their own virtual environment, so they work on a fresh machine.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: demo test install bench

$(BIN)/rewrite: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(BIN)/rewrite

install: $(BIN)/rewrite

demo: install            ## lip-sync the bundled sample: out/demo.mp4
	$(BIN)/rewrite run -o out/demo.mp4

test: install            ## the whole test suite (what CI runs)
	$(BIN)/python -m pytest -q

bench: install
	$(BIN)/pip install --quiet -e '.[bench]'
	for b in bench/*.py; do $(BIN)/python $$b || exit 1; done
