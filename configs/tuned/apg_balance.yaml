# @package _global_
# make train's job, not searched: docs/benchmarks.md#how-each-default-was-chosen
total_steps: 20_480_000
log_every: 5
stop_when_solved: true
