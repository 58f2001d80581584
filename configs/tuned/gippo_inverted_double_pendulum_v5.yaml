# @package _global_
# SHAC's task settings, GI-PPO's rewards scaled: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 1_000_000
log_every: 20
eval_envs: 2048
stop_when_solved: true
stop_success: 0.998
env:
  train_overrides:
    max_steps: 100
agent:
  reward_scale: 0.1
