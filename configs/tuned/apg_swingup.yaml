# @package _global_
# Chosen on seeds 200-219 with train.py: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 1024
total_steps: 20_480_000
stop_when_solved: true
agent:
  horizon: 50
  lr_decay: 0.995
