# @package _global_
# CleanRL's and PureJaxRL's run, not searched: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 4
total_steps: 500_000
log_every: 98
stop_when_solved: true
