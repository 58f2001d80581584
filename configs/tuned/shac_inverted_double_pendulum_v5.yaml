# @package _global_
# SHAC on inverted_double_pendulum_v5 (Gymnasium's InvertedDoublePendulum-v5; solved: a mean
# return of 9,100 of the 9,360 possible with 99% of the episodes lasting 1,000 steps): 64
# envs, 32-step windows, 4 critic passes, constant step sizes, actor step size 1.5e-3, and a
# small initial action noise (log-std -3: with -1, noise of the 500 N motor's size ends most
# episodes within 4 steps). The training episodes are cut at 100 steps (5 s; the critic
# bootstraps the cut): in 0.5 M env steps each env starts about 78 episodes instead of 8
# with the evaluation's 1,000, and the policy learns the first seconds after a start, where
# its failures are. An evaluation of 2,048 episodes every 20 updates (41k env steps); the
# run ends at the first that is solved with at most 0.2% of its episodes ended early
# (stop_success 0.998): policies stopped at the bar's 99% lost 3 of MuJoCo's 100 episodes
# on 3 of 10 held-out seeds, and a mean of 9,100 allows about 2. docs/world.md has the
# per-seed figures. With 1,000-step training episodes seeds 3 and 7 needed 0.74 M and
# 0.53 M env steps; 256 envs, or step size 3e-3, solved fewer seeds within 0.5 M.
num_envs: 64
total_steps: 1_000_000
log_every: 20
eval_envs: 2048
stop_when_solved: true
stop_success: 0.998
env:
  train_overrides:
    max_steps: 100
agent:
  critic_iterations: 4
  anneal_lr: false
  actor_learning_rate: 1.5e-3
  init_log_std: -3.0
