# @package _global_
# DiffRL's recipe, fewer critic passes: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 2_000_000
log_every: 20
stop_when_solved: true
agent:
  critic_iterations: 4
