# @package _global_
# Chosen on seeds 100-119 with train.py: docs/benchmarks.md#how-each-default-was-chosen
total_steps: 20_480_000
log_every: 5
stop_when_solved: true
agent:
  horizon: 50
  lr_decay: 0.98
