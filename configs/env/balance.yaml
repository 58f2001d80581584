# The seed article's world: long pole, continuous force in [-18, 18] N, reward
# cos(theta) - 0.01 |force|. Solved: 99% of evaluation episodes last 500 steps.
name: balance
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
solved_metric: success
solved_threshold: 0.99
