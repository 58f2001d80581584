# @package _global_
# SHAC on double_swingup: the settings of docs/world.md's runs, 64 envs and 4 critic passes
# per window (its other settings its own defaults: 32-step windows, step sizes annealed).
# They do not solve it: at 10 M and 30 M env steps (seed 0) the policy holds the cart
# against the slider's end with the poles part way up, success 0 (a local optimum whose
# 32-step gradients are small and mostly noise; docs/world.md has the diagnostics). PPO
# solves this task on 11 of 15 seeds (configs/tuned/ppo_double_swingup.yaml).
num_envs: 64
total_steps: 10_000_000
log_every: 50
stop_when_solved: true
agent:
  critic_iterations: 4
