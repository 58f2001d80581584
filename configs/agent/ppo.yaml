# PPO (agents/ppo.py); defaults are CleanRL's / PureJaxRL's for CartPole-v1.
name: ppo
num_steps: 128        # rollout length per env per update
learning_rate: 2.5e-4 # initial Adam step size
anneal_lr: true       # linear decay to 0 over the run
update_epochs: 4      # passes over each rollout
num_minibatches: 4    # minibatches per pass
gamma: 0.99
gae_lambda: 0.95
clip_eps: 0.2
ent_coef: 0.01
vf_coef: 0.5
max_grad_norm: 0.5
hidden: [64, 64]      # actor and critic MLP widths
reward_scale: 1.0     # rewards are multiplied by this for learning (not for logs)
normalize_obs: false  # standardise observations with running statistics
