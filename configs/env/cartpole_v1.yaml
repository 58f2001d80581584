# Gymnasium's CartPole-v1, exactly. Solved: mean evaluation return >= 475.
name: cartpole_v1
overrides: {}
solved_metric: return_mean
solved_threshold: 475.0
