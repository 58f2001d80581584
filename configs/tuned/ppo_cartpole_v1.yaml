# @package _global_
# PPO on CartPole-v1: CleanRL's / PureJaxRL's run (4 envs x 128 steps, 500k steps).
num_envs: 4
total_steps: 500_000
log_every: 98
