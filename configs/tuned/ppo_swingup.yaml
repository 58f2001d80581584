# @package _global_
# Chosen on seed 0 by studies/ppo_swingup_sweep.py: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 5_000_000
log_every: 30
stop_when_solved: true
agent:
  num_steps: 128
  learning_rate: 1.0e-3
  reward_scale: 0.1
  gamma: 0.99
  ent_coef: 0.0
  normalize_obs: true
  anneal_lr: true
