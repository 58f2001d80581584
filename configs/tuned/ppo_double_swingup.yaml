# @package _global_
# Chosen on seeds 0-9 with train.py: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 20_000_000
log_every: 10
stop_when_solved: true
agent:
  num_steps: 128
  update_epochs: 10
  num_minibatches: 32
  learning_rate: 3.0e-4
  anneal_lr: true
  ent_coef: 0.0
  reward_scale: 0.1
  normalize_obs: true
  init_log_std: -1.0
