# @package _global_
# SHAC on inverted_double_pendulum_v5 (Gymnasium's InvertedDoublePendulum-v5; solved: a mean
# return of 9,100 of the 9,360 possible with 99% of the episodes lasting 1,000 steps): 64
# envs, 32-step windows, 4 critic passes, constant step sizes, actor step size 1.5e-3, and a
# small initial action noise (log-std -3: with -1, noise of the 500 N motor's size ends most
# episodes within 4 steps). An evaluation of 512 episodes every 20 updates (41k env steps);
# the run ends at the first that is solved. Measured (seeds 0-5, docs/world.md): solved at
# 0.16-0.49 M env steps on five seeds and 0.78 M on the sixth; the return is not monotone on
# the way (drops from 8,000 to below 1,000 and back). 256 envs, or step size 3e-3, solved
# fewer seeds within 0.5 M.
num_envs: 64
total_steps: 1_000_000
log_every: 20
eval_envs: 512
stop_when_solved: true
agent:
  critic_iterations: 4
  anneal_lr: false
  actor_learning_rate: 1.5e-3
  init_log_std: -3.0
