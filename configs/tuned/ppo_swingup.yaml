# @package _global_
# PPO on swingup, tuned in good faith by studies/ppo_swingup_sweep.py (studies/results/
# ppo_swingup_sweep.json): a greedy staged sweep, 15 trials of 5 M env steps each (seed 0,
# about 60 s each here), scored by the mean evaluation return of the last three of about 20
# evaluations. Searched, in order, each stage around the best so far: learning rate {3e-4,
# 1e-3, 3e-3} x reward scale {0.1, 0.01}; envs x steps {16x128, 64x128, 256x32, 1024x16,
# 256x128}; gamma {0.95, 0.99, 0.995}; observation normalisation on/off, entropy bonus
# {0, 0.01}, step-size annealing on/off. The winner (score -283; -450 first reached at 1.2 M
# env steps) is below; the defaults otherwise are CleanRL's (4 epochs x 4 minibatches, GAE
# lambda 0.95, clip 0.2, two 64-unit tanh layers).
num_envs: 64
total_steps: 5_000_000
log_every: 30
stop_when_solved: true
agent:
  num_steps: 128
  learning_rate: 1.0e-3
  reward_scale: 0.1
  gamma: 0.99
  ent_coef: 0.0
  normalize_obs: true
  anneal_lr: true
