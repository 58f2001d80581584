# @package _global_
# SHAC on balance: 256 envs, 32-step windows carried from update to update, 4 critic passes
# per window; the run ends at the first evaluation where 99% of 1,024 episodes last 500
# steps (measured: after 25 updates, 0.2 M env steps).
num_envs: 256
total_steps: 1_000_000
log_every: 5
stop_when_solved: true
agent:
  critic_iterations: 4
