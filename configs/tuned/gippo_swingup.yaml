# @package _global_
# SHAC's task settings, GI-PPO's rewards scaled: docs/benchmarks.md#how-each-default-was-chosen
num_envs: 64
total_steps: 2_000_000
log_every: 20
stop_when_solved: true
agent:
  reward_scale: 0.01
