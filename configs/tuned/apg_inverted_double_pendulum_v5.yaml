# @package _global_
# APG on inverted_double_pendulum_v5 (Gymnasium's InvertedDoublePendulum-v5; solved: a mean
# return of 9,100 of the 9,360 possible with 99% of the episodes lasting 1,000 steps): 64
# envs, 32-step windows (1.6 s, SHAC's), a constant step size of 1e-3, evaluations of 512
# episodes every 20 updates (41k env steps), ending at the first that is solved. Chosen on
# seeds 0-4 (docs/benchmarks.md has seeds 5-9 too): solved at 0.41-0.70 M env steps on
# all five. APG's own defaults (100-step windows, step size 1e-2) solved seeds 0 and 3 at
# 0.90 M and left seeds 1, 2 and 4 below a return of 400 at 1 M.
num_envs: 64
total_steps: 1_000_000
log_every: 20
eval_envs: 512
stop_when_solved: true
agent:
  horizon: 32
  learning_rate: 1e-3
