# @package _global_
# APG on inverted_pendulum_v5: 4,096 envs (the default), 50-step windows (2 s), the step
# size decaying by 0.98 per update; the run ends at the first evaluation where 99% of 1,024
# episodes last 1,000 steps. Tuned on seeds 100-119 (bench/seeds.py reports seeds 0-9):
# with these, 15 of 15 runs trained on to 10 M env steps ended with every episode lasting
# 1,000 steps, all solved by 8.2 M. With APG's defaults (100-step windows, a constant step
# size) 1 of 5 ended at success 0 (return 56) after solving; with 32-step windows all five
# solved by 2.6 M and then 2 of 5 collapsed (returns 9-13), as 1 of 5 did with 32 steps
# and step size 3e-3.
total_steps: 20_480_000
log_every: 5
stop_when_solved: true
agent:
  horizon: 50
  lr_decay: 0.98
