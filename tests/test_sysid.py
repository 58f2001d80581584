"""System identification: the simulator's gradients (float64) and bad input. Recovery from
noisy trajectories, and the wrong-integrator bias, are checked by tests/test_examples.py
running examples/sysid.py, which reports them."""

import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import rlcart
from rlcart.toolbox.sysid import fit, simulate


def test_simulate_gradients(x64):
    _, params = rlcart.make("balance", cart_friction=0.05, friction_smoothing=0.1)
    start = jnp.array([0.1, 0.2, 2.5, -0.3])
    forces = jnp.linspace(-2.0, 2.0, 30)
    check_grads(
        lambda p, s: simulate(p, s, forces).sum(),
        (params, start),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-6,
        rtol=1e-6,
        eps=1e-6,
    )


def test_bad_input():
    _, params = rlcart.make("balance")
    obs, forces = jnp.zeros((2, 51, 4)), jnp.zeros((2, 50))
    with pytest.raises(ValueError, match=r"unknown field to fit 'mass'"):
        fit(params, obs, forces, ("mass",))
    with pytest.raises(ValueError, match=r"expected \[B, T\+1, 4\] and \[B, T\]"):
        fit(params, obs, jnp.zeros((2, 49)))
    with pytest.raises(ValueError, match=r"cart_friction=None needs a positive starting guess"):
        fit(params, obs, forces, ("cart_friction",))
    with pytest.raises(ValueError, match=r"shorter than segment=25"):
        fit(params, obs[:, :11], forces[:, :10])
    assert np.isfinite(float(fit(params, obs + 0.01, forces, iterations=2)[1][0]))
