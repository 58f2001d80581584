# rlcart: set-up, tests, benchmarks. Everything depends on `setup`, which builds .venv once
# and re-installs only when pyproject.toml changes.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
BENCH_STAMP := $(VENV)/.installed-bench

.PHONY: setup test bench lint format train clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

# The benchmark's anchors (gymnax) live in the `bench` extra.
$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[dev,bench]"
	touch $(BENCH_STAMP)

test: setup
	$(BIN)/python -m pytest

bench: $(BENCH_STAMP)
	$(BIN)/python bench/sim_throughput.py --out bench/results/sim_throughput.json
	$(BIN)/python bench/train_bench.py --out bench/results/train_bench.json

# The main job: APG on the article's balance task with 4096 envs (see README).
train: setup
	$(BIN)/python train.py agent=apg num_envs=4096

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
