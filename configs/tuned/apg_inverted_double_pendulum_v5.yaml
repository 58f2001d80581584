# @package _global_
# Chosen on seeds 0-4 with train.py: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 1_000_000
log_every: 20
eval_envs: 512
stop_when_solved: true
agent:
  horizon: 32
  learning_rate: 1e-3
