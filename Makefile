# rlcart: set-up, tests, benchmarks. Everything depends on `setup`, which builds .venv once
# and re-installs only when pyproject.toml changes.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test bench lint format train clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,mujoco]"
	touch $(STAMP)

# The benchmark's anchors (gymnax) get their own environment: gymnax 1.1.0 needs
# Gymnasium < 1.4, and the project's .venv (Gymnasium 1.4, what the tests run with) is
# never downgraded. The anchors get the same jax as .venv; the bench JSON records both
# environments' versions.
ANCHORS := .venv-anchors
ANCHORS_STAMP := $(ANCHORS)/.installed

$(ANCHORS_STAMP): $(STAMP)
	test -x $(ANCHORS)/bin/python || $(PYTHON) -m venv $(ANCHORS)
	$(ANCHORS)/bin/python -m pip install --quiet --upgrade pip
	$(ANCHORS)/bin/python -m pip install --quiet "gymnax==1.1.0" distrax \
		"jax==$$($(BIN)/python -c 'import jax; print(jax.__version__)')"
	touch $(ANCHORS_STAMP)

# The tests run gymnax's own wrappers on rlcart's envs in the anchors' environment.
test: setup $(ANCHORS_STAMP)
	$(BIN)/python -m pytest

bench: $(ANCHORS_STAMP)
	$(BIN)/python bench/sim_throughput.py --anchor-python $(ANCHORS)/bin/python \
		--out bench/results/sim_throughput.json
	$(BIN)/python bench/train_bench.py --anchor-python $(ANCHORS)/bin/python \
		--out bench/results/train_bench.json
	$(BIN)/python bench/sweep_cost.py --jobs ppo_cartpole_v1 --repeats 1 \
		--out bench/results/sweep_cost.json
	$(BIN)/python bench/mujoco_parity.py --out bench/results/mujoco_parity.json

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
	rm -rf $(VENV) $(ANCHORS) .pytest_cache build *.egg-info
