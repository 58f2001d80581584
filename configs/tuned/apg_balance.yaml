# @package _global_
# APG on balance: 4096 envs, 100-step windows.
total_steps: 20_480_000
log_every: 5
