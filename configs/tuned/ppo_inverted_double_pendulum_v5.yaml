# @package _global_
# PPO on inverted_double_pendulum_v5 (Gymnasium's InvertedDoublePendulum-v5; solved: a mean
# return of 9,100 of the 9,360 possible with 99% of the episodes lasting 1,000 steps): 64
# envs x 128-step rollouts, CleanRL's MuJoCo settings (10 epochs x 32 minibatches, step size
# 3e-4 annealed, no entropy bonus), observations normalised, rewards scaled by 0.1, a small
# initial action noise (log-std -1.5: with 0, noise of the 500 N motor's size ends most
# episodes within a few steps) and training episodes cut at 100 steps (as SHAC's, so the
# policy sees ten times the starts). An evaluation of 512 episodes every 10 updates (82k
# env steps); the run ends at the first that is solved. Chosen on seeds 0-4, evaluating
# every 205k env steps: solved at 0.41-0.61 M on all five; without the cut episodes at
# 0.61-2.05 M; with the CartPole-v1 defaults (log-std 0, 4 x 4 minibatches, step size
# 2.5e-4, entropy 0.01) a return of 324 after 2 M.
num_envs: 64
total_steps: 3_000_000
log_every: 10
eval_envs: 512
stop_when_solved: true
env:
  train_overrides:
    max_steps: 100
agent:
  num_steps: 128
  update_epochs: 10
  num_minibatches: 32
  learning_rate: 3.0e-4
  anneal_lr: true
  ent_coef: 0.0
  reward_scale: 0.1
  normalize_obs: true
  init_log_std: -1.5
