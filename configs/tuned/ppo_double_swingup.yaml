# @package _global_
# PPO on double_swingup (MuJoCo's double pendulum from hanging; solved: both poles held
# within 0.1 rad of upright through the last second in 90% of the episodes): 64 envs x
# 128-step rollouts, CleanRL's MuJoCo settings (10 epochs x 32 minibatches, step size 3e-4
# annealed over the 20 M env steps, no entropy bonus), observations normalised, rewards
# scaled by 0.1, initial log-std -1. Evaluations of 1,024 episodes every 10 updates (82k
# env steps); the run ends at the first that is solved. These are the settings that had
# just solved inverted_double_pendulum_v5 (there with log-std -1.5 and training episodes
# cut at 100 steps, which are this task's whole episode). Seeds 0-9 (one num_seeds=10
# process, 2026-12-24): 7 solved, within 3.0-16.5 M env steps, and 4 of held-out seeds
# 1000-1004; with the step size annealed over 10 M instead, 4 of seeds 0-9 by 10 M.
# PPO's CartPole-v1 defaults with 64 envs: success 0 at 50 M (poles 0.5 rad from
# upright). docs/world.md has every agent's result.
num_envs: 64
total_steps: 20_000_000
log_every: 10
stop_when_solved: true
agent:
  num_steps: 128
  update_epochs: 10
  num_minibatches: 32
  learning_rate: 3.0e-4
  anneal_lr: true
  ent_coef: 0.0
  reward_scale: 0.1
  normalize_obs: true
  init_log_std: -1.0
