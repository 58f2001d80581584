# DiffRL's cart-pole swing-up: start hanging, 240 steps of 1/60 s, no early termination.
name: swingup
overrides: {}         # EnvParams keyword overrides, e.g. {pole_mass: 0.2}
randomize:            # domain randomisation: per training env U(low, high), e.g. [0.05, 0.3]
  gravity: null
  cart_mass: null
  pole_mass: null
  pole_half_length: null
  pole_inertia: null
  cart_friction: null
  pole_friction: null
  force_max: null
solved_metric: ""
solved_threshold: 0.0
