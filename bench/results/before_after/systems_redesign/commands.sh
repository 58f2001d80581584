#!/bin/bash
# before: /tmp/before = git worktree of 2fa9799; after: /tmp/after = git worktree of f3b1f26 (AMD EPYC, 2 cores, 2026-12-24).
# A/B of the redesign: the same benchmarks on the code before (2fa9799) and after, one
# after another on this machine, with /work/main/.venv.
set -u
PY=/work/main/.venv/bin/python
OUT=/tmp/ab
SIM="--sizes 4096 --policies lqr naive --reduce acc --repeats 5 --impls"
for round in 1 2; do
  for side in before after; do
    tree=/tmp/$side
    (cd $tree && PYTHONPATH=$tree $PY bench/sim_throughput.py $SIM "rlcart VecEnv/all" "rlcart rollout/all" "rlcart VecEnv/jax" "rlcart vmap(step)" "gymnasium" --out $OUT/sim_${side}_$round.json > $OUT/sim_${side}_$round.log 2>&1)
    echo "sim $side $round done $(date +%T)"
  done
done
for side in before after; do
  tree=/tmp/$side
  (cd $tree && PYTHONPATH=$tree $PY bench/train_bench.py --runs apg_balance ppo_cartpole_v1 --seeds 0 1 2 --out $OUT/train_${side}.json > $OUT/train_${side}.log 2>&1)
  echo "train $side done $(date +%T)"
done
for side in before after; do
  tree=/tmp/$side
  (cd $tree && PYTHONPATH=$tree $PY bench/seeds.py --pairs apg:balance shac:swingup ppo:cartpole_v1 shac:inverted_double_pendulum_v5 --seeds 0 1 2 3 4 --out $OUT/seeds_${side}.json --figure $OUT/seeds_${side}.png > $OUT/seeds_${side}.log 2>&1)
  echo "seeds $side done $(date +%T)"
done
# Rounds 3-6 of the simulator (sim_*_3.json ... sim_*_6.json), after and before in turn:
for round in 3 4 5 6; do
  for side in after before; do
    tree=/tmp/$side
    (cd $tree && PYTHONPATH=$tree $PY bench/sim_throughput.py --sizes 4096 --policies lqr naive --reduce acc --repeats 9 --impls "rlcart VecEnv/all" "rlcart VecEnv/jax" "rlcart vmap(step)" "gymnasium" --out $OUT/sim_${side}_$round.json)
  done
done
# The Gymnasium adapters (adapter_*.json): before (/tmp/before, rounds 1-6), after
# (/tmp/after at f3b1f26, rounds 1-3: a step passed the parameters' pytree and brought back
# seven arrays) and fixed (the working tree of the next commit, rounds 1-3: the stacked
# parameter values in, one packed array out), in turn:
#   (cd $tree && PYTHONPATH=$tree $PY bench/adapter_throughput.py --out $OUT/adapter_${side}_$round.json)
# The trainer after the short path for a number and the Compiler (9467c83's successor, the
# same machine): the train_bench rows again, to compare with train_after.json.
(cd /work/main && $PY bench/train_bench.py --runs apg_balance ppo_cartpole_v1 --seeds 0 1 2 --out bench/results/before_after/systems_redesign/train_head.json)
