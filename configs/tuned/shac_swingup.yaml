# @package _global_
# SHAC on swingup: DiffRL's recipe (32-step windows, TD(lambda) critic, Polyak target) with
# 64 envs and 4 critic passes per window instead of 16 (as good per env step here, twice as
# fast on 2 CPU cores); the run ends at the first evaluation where the mean return reaches
# the energy-pumping + LQR reference (-450) with 95% of episodes held upright for the last
# second. Measured: solved at 0.4-0.7 M env steps (the budget is 2 M).
num_envs: 64
total_steps: 2_000_000
log_every: 20
stop_when_solved: true
agent:
  critic_iterations: 4
