# Analytic policy gradient (agents/apg.py): backprop of the return through the simulator.
name: apg
horizon: 100          # steps per window (one update)
learning_rate: 1.0e-2 # Adam's initial step size
lr_decay: 1.0         # step size multiplier per update (Brax: 0.997)
b1: 0.7               # Adam first-moment decay (Brax APG's)
b2: 0.95              # Adam second-moment decay (Brax APG's)
max_grad_norm: 1.0    # global-norm clip
discount: 1.0         # per-step discount inside a window
hidden: [32, 32]      # policy MLP widths
action_noise: 0.0     # Gaussian exploration noise on the pre-tanh action
carry_state: true     # continue each window from where the last ended
normalize_obs: true   # standardise policy inputs with running statistics (Brax's option)
