# rlcart: set-up, tests, benchmarks. Everything depends on `setup`, which builds .venv once
# and re-installs only when pyproject.toml or the lock changes.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
NATIVE_STAMP := $(VENV)/.native
# The versions the suite last passed with (uv's universal lock of pyproject.toml with every
# extra); `make lock` upgrades them.
LOCK := locks/rlcart.txt
ANCHORS_LOCK := locks/anchors.txt

# GPU=cuda12 (`make setup GPU=cuda12`, or with train/test/bench): also the CUDA 12 build of
# the locked jaxlib (locks/cuda12.txt: Linux x86-64 with an NVIDIA driver).
GPU ?=
ifneq ($(filter-out cuda12,$(GPU)),)
$(error GPU=$(GPU) is not known; expected GPU=cuda12, or no GPU)
endif
GPU_STAMP := $(if $(GPU),$(VENV)/.$(GPU))

.PHONY: setup test bench lint format train clean lock docs

setup: $(STAMP) $(NATIVE_STAMP) $(GPU_STAMP)

# Exactly the locked versions, then rlcart itself; `pip check` fails if pyproject.toml asks
# for something the lock does not hold (run `make lock`).
$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m pip check
	touch $(STAMP)

$(VENV)/.cuda12: $(STAMP) locks/cuda12.txt
	$(BIN)/python -m pip install --quiet -r locks/cuda12.txt
	$(BIN)/python -m pip check
	touch $@

# The native CartPole step's one-time C++ build (rlcart.native), here rather than inside the
# first training run; again when its source changes. Without a compiler it says why and
# runs go on with the JAX step.
$(NATIVE_STAMP): $(STAMP) rlcart/csrc/cartpole_step.cc
	$(BIN)/python -c "from rlcart import native; native.main()"
	touch $(NATIVE_STAMP)

# Resolve the newest versions that pyproject.toml allows (and the anchors', with the same
# jax and ml-dtypes) into the locks; then `make test`, and commit the locks if it passes.
lock: setup
	$(BIN)/uv pip compile --quiet --upgrade --universal --fork-strategy fewest \
		--extra mujoco --extra bench --extra dev pyproject.toml -o $(LOCK)
	grep -E '^(jax|jaxlib|ml-dtypes)==' $(LOCK) | sed 's/ *;.*//' > $(VENV)/jax-pin.txt
	$(BIN)/uv pip compile --quiet --upgrade --universal --fork-strategy fewest \
		--constraint $(VENV)/jax-pin.txt locks/anchors.in -o $(ANCHORS_LOCK)
	grep -E '^(jax|jaxlib|ml-dtypes|numpy)==' $(LOCK) | sed 's/ *;.*//' > $(VENV)/cuda-pin.txt
	$(BIN)/uv pip compile --quiet --upgrade --python-version 3.11 \
		--python-platform x86_64-manylinux_2_28 --constraint $(VENV)/cuda-pin.txt \
		locks/cuda12.in -o locks/cuda12.txt

# The benchmark's anchors (gymnax) get their own environment: gymnax 1.1.0 needs
# Gymnasium < 1.4, and the project's .venv (Gymnasium 1.4, what the tests run with) is
# never downgraded. The anchors' lock has the same jax as .venv's; the bench JSON records
# both environments' versions.
ANCHORS := .venv-anchors
ANCHORS_STAMP := $(ANCHORS)/.installed

$(ANCHORS_STAMP): $(STAMP) $(ANCHORS_LOCK)
	test -x $(ANCHORS)/bin/python || $(PYTHON) -m venv $(ANCHORS)
	$(ANCHORS)/bin/python -m pip install --quiet -r $(ANCHORS_LOCK)
	touch $(ANCHORS_STAMP)

# The tests run gymnax's own wrappers on rlcart's envs in the anchors' environment.
test: setup $(ANCHORS_STAMP)
	$(BIN)/python -m pytest

# Every benchmark in bench/, each writing its JSON to bench/results/ (gymnax_rollout.py and
# rollouts.py are sim_throughput.py's anchor side). seeds.py and compare_agents.py train
# every tuned pair on several seeds: most of the time, with the defaults the docs quote.
# The analyses in studies/ are not benchmarks: each docs page gives its command.
bench: $(ANCHORS_STAMP)
	$(BIN)/python bench/sim_throughput.py --anchor-python $(ANCHORS)/bin/python \
		--out bench/results/sim_throughput.json
	$(BIN)/python bench/adapter_throughput.py --out bench/results/adapter_throughput.json
	$(BIN)/python bench/train_bench.py --anchor-python $(ANCHORS)/bin/python \
		--out bench/results/train_bench.json
	$(BIN)/python bench/sweep_cost.py --jobs ppo_cartpole_v1 --repeats 1 \
		--out bench/results/sweep_cost.json
	$(BIN)/python bench/mujoco_parity.py --out bench/results/mujoco_parity.json
	$(BIN)/python bench/compare_agents.py --out bench/results/compare_agents.json
	$(BIN)/python bench/seeds.py --out bench/results/seeds.json
	$(BIN)/python bench/render.py

# README.md's and docs/'s tables and figures rendered again from their JSON (bench/render.py).
docs: setup
	$(BIN)/python bench/render.py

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
