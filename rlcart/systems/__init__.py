"""Mechanical systems beside the cart-pole (whose model is `rlcart.physics`).

Each system is one module: its state, its parameters (a pytree whose float fields are
differentiable leaves and whose integrator and substeps are static), its accelerations and
`step` with Euler, semi-implicit Euler and RK4 (`rlcart.systems.integrators`).

- `rlcart.systems.double_pendulum`: two poles on a cart, the model of MuJoCo's
  InvertedDoublePendulum-v5 (Gymnasium).
"""
