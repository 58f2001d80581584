"""System identification from noisy trajectories (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import rlcart
from rlcart.sysid import excitation_data, fit, simulate

FIELDS = ("cart_mass", "pole_mass", "pole_half_length", "cart_friction", "pole_friction")


def _data(noise: float):
    """4 trajectories of 400 steps (4 s) swinging from near hanging under sums of sines,
    generated with hidden parameters by RK4, observed with Gaussian noise."""
    _, base = rlcart.make("balance", integrator="rk4", friction_smoothing=0.05)
    hidden = base.replace(
        cart_mass=0.7, pole_mass=0.15, pole_half_length=1.5, cart_friction=0.05, pole_friction=0.02
    )
    observed, forces = excitation_data(hidden, jax.random.key(0), noise=noise)
    guess = base.replace(
        cart_mass=1.0, pole_mass=0.1, pole_half_length=1.0, cart_friction=0.1, pole_friction=0.01
    )
    return hidden, guess, observed, forces


def _errors(hidden, fitted):
    return {f: abs(float(getattr(fitted, f)) / float(getattr(hidden, f)) - 1) for f in FIELDS}


def test_recovers_hidden_parameters_from_noisy_trajectories(x64):
    """Noise std 0.01 on every state component, starts treated as unknown, guesses 33-100%
    off: measured errors 0.02% (cart), 0.5% (pole mass), 0.04% (length), 0.6% and 5.1%
    (cart and pivot friction)."""
    hidden, guess, observed, forces = _data(noise=1e-2)
    fitted, history = jax.jit(lambda o, f: fit(guess, o, f, FIELDS, iterations=3000))(
        observed, forces
    )
    err = _errors(hidden, fitted)
    assert float(history[-1]) < 0.01 * float(history[0])  # down to the noise floor
    assert max(err["cart_mass"], err["pole_mass"], err["pole_half_length"]) < 0.02, err
    assert max(err["cart_friction"], err["pole_friction"]) < 0.10, err


def test_wrong_integrator_biases_the_friction(x64):
    """Fitting a semi-implicit model to RK4 data: the masses and length still come out
    within 0.2%, but the pivot friction absorbs the integrators' difference in energy
    behaviour (measured 33% off), which is how a model error shows up."""
    hidden, guess, observed, forces = _data(noise=1e-3)
    wrong = guess.replace(integrator="semi_implicit")
    fitted, _ = jax.jit(lambda o, f: fit(wrong, o, f, FIELDS, iterations=3000))(observed, forces)
    err = _errors(hidden, fitted)
    assert max(err["cart_mass"], err["pole_mass"], err["pole_half_length"]) < 0.02, err
    assert err["pole_friction"] > 0.15, err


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
