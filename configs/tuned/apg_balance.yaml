# @package _global_
# APG on balance: 4096 envs, 100-step windows carried from update to update; the run ends
# at the first evaluation where 99% of 1,024 episodes last 500 steps (about 10 updates).
total_steps: 20_480_000
log_every: 5
stop_when_solved: true
