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

# The documented flags of every benchmark (docs/BENCHMARKS.md); each writes bench/results/<name>.json and
# the summary table is made from those files at the end. BASELINE: the commit bench.align_speed and bench.hd
# compare this tree with (unpacked into out/bench/baseline).
BASELINE ?= HEAD
BENCH    := OMP_NUM_THREADS=1 nice -n 10 $(BIN)/python -m

bench: install           ## every benchmark (hours; needs ../shared, the GRID corpus, or REWRITE_GRID_DIR)
	$(BIN)/pip install --quiet -e '.[bench]'
	rm -rf out/bench/baseline && mkdir -p out/bench/baseline && git archive $(BASELINE) | tar -x -C out/bench/baseline
	$(BENCH) bench.media --repeats 3
	$(BENCH) bench.face throughput --clips 8 --repeats 3
	$(BENCH) bench.face smoothing --clips 40
	$(BENCH) bench.align
	$(BENCH) bench.align --degraded --grid-limit 10
	$(BENCH) bench.vad --clips 30 --grid-clips 90 --segment-clips 30
	$(BENCH) bench.align_speed --against out/bench/baseline --grid 30 --repeats 3
	$(BENCH) bench.robust --rss
	$(BENCH) bench.reconstruct --workers 2
	$(BENCH) bench.viseme_similarity
	$(BENCH) bench.hd --baseline out/bench/baseline --clips 4
	$(BENCH) bench.composite --repeats 3
	$(BENCH) bench.composite --parts identity --corpus out/bench/wild-corpus
	$(BENCH) bench.seam_colour
	$(BENCH) bench.insert --parts fidelity
	$(BENCH) bench.insert --parts scale --minutes 3 --size 1280x720
	$(BENCH) bench.service
	$(BENCH) bench.service --jobs 20 --threads 10 --backends embedded --subject-clips 20 --json bench/results/service-1min.json
	$(BENCH) bench.service_fuzz --uploads 2000 --media 2000 --run 20
	$(BENCH) bench.service_outages --jobs 10
	$(BENCH) bench.service_warmup --rounds 3
	$(BIN)/python -m bench.tables
