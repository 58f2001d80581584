# @package _global_
# APG on swingup: 1,024 envs, 50-step windows, the step size x0.995 per update; the run ends
# at the first evaluation that meets the bar (success >= 0.95, return >= -450; the
# energy pumping of Astrom & Furuta (Automatica 2000) with an LQR catch scores about -450),
# within 20 M env steps.
# Tuned on seeds 200-219 (bench/seeds.py reports seeds 0-9 and 1000-1009): 20 of 20
# solved, between 4.1 M and 12.8 M env steps. With 100-step windows and a constant step
# size, 2 of the first 8 seeds (202, 205) set the pole spinning within the first 1 M env
# steps (returns -20,000 to -40,000) and never solved, and solved seeds could lose it
# later (seed 200: -311 at 12 M, -1,079 at 20 M). A step size of 3e-3, a decay of 0.99 per
# update or 4,096 envs (each with stop_when_solved) left one or two of seeds 202, 203 and
# 205 unsolved; a discount of 0.99 solved those three, at twice the env steps.
num_envs: 1024
total_steps: 20_480_000
stop_when_solved: true
agent:
  horizon: 50
  lr_decay: 0.995
