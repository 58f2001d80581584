# The seed article's world: long pole, continuous force in [-18, 18] N, reward
# cos(theta) - 0.01 |force|. Solved: 99% of evaluation episodes last 500 steps.
name: balance
overrides: {}         # EnvParams keyword overrides, e.g. {pole_mass: 0.2}
solved_metric: success
solved_threshold: 0.99
