# Bootstrap Distill: `make demo` and `make test` work on a fresh machine (they create .venv).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO ?= data/demo

.PHONY: demo test test-slow lint bench clean-demo help

help:
	@echo "make demo       generate the synthetic demo data, print its statistics, draw a contact sheet"
	@echo "make test       run the test suite (fast tests; 'make test-slow' runs the slow ones)"
	@echo "make lint       ruff"
	@echo "make bench      speed measurements (benchmarks/, ratios measured in one run)"

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/distill data synth scene=corridor frames=600 out=$(DEMO)/corridor
	$(VENV)/bin/distill data show $(DEMO)/corridor
	@echo "demo: frame store $(DEMO)/corridor, statistics $(DEMO)/corridor/stats.json, contact sheet $(DEMO)/corridor/contact_sheet.png"

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check distill tests benchmarks

bench: $(STAMP)
	$(PY) benchmarks/bench_synth.py
	$(PY) benchmarks/bench_dataset.py

clean-demo:
	rm -rf $(DEMO)
