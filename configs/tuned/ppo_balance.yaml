# @package _global_
# PureJaxRL's continuous practice, not searched: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 1_500_000
log_every: 6
stop_when_solved: true
agent:
  ent_coef: 0.0
  reward_scale: 0.01
  gamma: 0.999
  learning_rate: 1.0e-3
  anneal_lr: false
  normalize_obs: true
