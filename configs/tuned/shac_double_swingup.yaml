# @package _global_
# Seed 0's settings; they do not solve it: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 10_000_000
log_every: 50
stop_when_solved: true
agent:
  critic_iterations: 4
