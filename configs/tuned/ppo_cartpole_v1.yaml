# @package _global_
# PPO on CartPole-v1: CleanRL's / PureJaxRL's run (4 envs x 128 steps, up to 500k steps),
# ending at the first evaluation whose mean return reaches 475 (Gymnasium's threshold).
num_envs: 4
total_steps: 500_000
log_every: 98
stop_when_solved: true
