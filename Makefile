# Two commands do all setup on a fresh machine:
#   make reproduce   -> creates .venv, runs the paper reproduction into results/reproduce
#   make test        -> creates .venv, runs ruff and the test suite
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv reproduce test test-slow lint bench bench-peer clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e ".[dev,rl,fast,ray,render]"
	touch $(STAMP)

venv: $(STAMP)

reproduce: $(STAMP)
	$(BIN)/ehagym reproduce --out results/reproduce

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 -m slow

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

# `ehagym bench` against its speed peer (the bench extra: gym-electric-motor, pinned)
bench-peer: $(STAMP)
	$(BIN)/python -m pip install -q -e ".[bench]"
	$(BIN)/ehagym bench --out benchmarks/results/bench.json --readme benchmarks/README.md

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
