# @package _global_
# SHAC's task settings, the paper's agent: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 10_000_000
log_every: 50
stop_when_solved: true
