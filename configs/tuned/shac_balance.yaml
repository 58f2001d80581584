# @package _global_
# Chosen on 3 seeds with train.py: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 1_000_000
log_every: 20
stop_when_solved: true
agent:
  critic_iterations: 4
  anneal_lr: false
