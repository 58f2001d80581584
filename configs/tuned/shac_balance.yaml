# @package _global_
# SHAC on balance: 64 envs, 32-step windows carried from update to update, 4 critic passes
# per window, constant step sizes (annealing them over this short budget stalled two of
# three seeds); the run ends at the first evaluation where 99% of 1,024 episodes last 500
# steps (measured, 3 seeds: after 0.16-0.29 M env steps, and all stay solved to 1 M).
num_envs: 64
total_steps: 1_000_000
log_every: 20
stop_when_solved: true
agent:
  critic_iterations: 4
  anneal_lr: false
