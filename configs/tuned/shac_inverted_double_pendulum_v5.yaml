# @package _global_
# Chosen on seeds 0-9 and 1000-1009: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 1_000_000
log_every: 20
eval_envs: 2048
stop_when_solved: true
stop_success: 0.998
env:
  train_overrides:
    max_steps: 100
agent:
  critic_iterations: 4
  anneal_lr: false
  actor_learning_rate: 1.5e-3
  init_log_std: -3.0
