# DiffRL's cart-pole swing-up: start hanging, 240 steps of 1/60 s, no early termination.
name: swingup
overrides: {}
solved_metric: ""
solved_threshold: 0.0
