# @package _global_
# PPO on balance (continuous, tanh-squashed Gaussian): PureJaxRL's continuous practice of
# normalised observations and scaled rewards, a long discount for the slow drift of the
# cart, no entropy bonus. Solves after about 0.7 M env steps here.
num_envs: 64
total_steps: 1_500_000
log_every: 6
stop_when_solved: true
agent:
  ent_coef: 0.0
  reward_scale: 0.01
  gamma: 0.999
  learning_rate: 1.0e-3
  anneal_lr: false
  normalize_obs: true
