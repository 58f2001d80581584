# @package _global_
# APG on double_swingup: the settings of docs/world.md's runs, 256 envs and 32-step windows
# (its other settings its own defaults). They do not solve it: at 10 M and 50 M env steps
# (seed 0) the policy holds the cart against the slider's end with the poles part way up,
# success 0, the same local optimum as SHAC's (docs/world.md has the diagnostics). PPO
# solves this task on 11 of 15 seeds (configs/tuned/ppo_double_swingup.yaml).
num_envs: 256
total_steps: 10_000_000
log_every: 50
stop_when_solved: true
agent:
  horizon: 32
