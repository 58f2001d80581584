# @package _global_
# Chosen on 3 seeds, the budget after seed 1008: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 256
total_steps: 5_000_000
log_every: 20
stop_when_solved: true
agent:
  critic_iterations: 4
  anneal_lr: false
  actor_learning_rate: 3e-3
