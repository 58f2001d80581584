# @package _global_
# PPO on balance (continuous, tanh-squashed Gaussian).
num_envs: 64
total_steps: 2_000_000
log_every: 25
