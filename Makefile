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

test: install            ## the whole test suite (what CI runs); starts the local Redis and PostgreSQL if installed
	bash .ci/services
	$(BIN)/python -m pytest -q

BENCHMARKS := media align face reconstruct composite service

bench: install           ## every benchmark (needs ../shared, the GRID corpus); figures in docs/BENCHMARKS.md
	$(BIN)/pip install --quiet -e '.[bench]'
	for b in $(BENCHMARKS); do OMP_NUM_THREADS=1 $(BIN)/python bench/$$b.py || exit 1; done
