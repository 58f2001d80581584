# @package _global_
# SHAC on inverted_pendulum_v5: 256 envs, 32-step windows, 4 critic passes, constant step
# sizes, actor step size 3e-3; the run ends at the first evaluation where 99% of 1,024
# episodes last 1,000 steps. Measured (3 seeds, identified constants): all three met the
# bar at 0.49 M env steps; trained on to 1.15 M, one of them fell back to 0 success, so
# stop_when_solved matters here. With 64 envs and step size 1e-2 (shac_balance's) one
# seed solved at 0.86 M steps and the next did not in 2 M. The budget is 5 M: with MuJoCo's
# soft slider limit in the task, held-out seed 1008 reached a return of 708 at 0.5 M, fell
# back to 10-140, and met the bar at 2.3 M (then held it to 6 M); at 2 M it was cut off
# unsolved. Seeds 0-9 and the other held-out seeds all solve within 1 M, unchanged.
num_envs: 256
total_steps: 5_000_000
log_every: 20
stop_when_solved: true
agent:
  critic_iterations: 4
  anneal_lr: false
  actor_learning_rate: 3e-3
