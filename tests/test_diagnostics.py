"""Gradient diagnostics: growth with the horizon follows the closed-loop unstable
eigenvalue for a weak policy and stays bounded under LQR (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding

import rlcart
from rlcart.systems import double_pendulum as dp
from rlcart.toolbox.diagnostics import gradient_diagnostics


@pytest.fixture(scope="module")
def setup():
    with jax.enable_x64(True):
        # Wide limits: the diagnostics follow the dynamics, not the episode rules. 256 starts:
        # the mean gradient's growth from 64 to 128 steps is 4.4x or more for 200 draws of
        # them (median 5.3); 32 starts' mean swung with the draw, down to 2.1x.
        venv, params = rlcart.make_vec("balance", 256, theta_limit=100.0, x_limit=1e6)
        yield venv, params


def linear_policy(w, obs):
    return jnp.tanh(obs @ w)


def test_growth_follows_the_unstable_eigenvalue(setup, x64):
    venv, params = setup
    w = jnp.array([0.0, 0.0, 0.05, 0.0])  # too weak to hold the pole up
    d = gradient_diagnostics(venv, params, linear_policy, w, seeding.key(0), (64, 128))
    a, b = rlcart.linearize(params)
    closed = a + params.force_max * b @ w[None, :]  # tanh'(0) = 1 near upright
    predicted = np.log(np.abs(np.linalg.eigvals(closed)).max()) / params.dt
    measured = np.log(d[128]["jacobian_norm"] / d[64]["jacobian_norm"]) / (64 * params.dt)
    assert abs(measured - predicted) < 0.05 * predicted, (measured, predicted)  # 1.91 1/s
    assert d[128]["grad_norm"] > 3 * d[64]["grad_norm"]


def test_bounded_under_lqr(setup, x64):
    venv, params = setup
    w = -rlcart.lqr(params).gain[0] / params.force_max
    d = gradient_diagnostics(venv, params, linear_policy, w, seeding.key(0), (16, 128, 512))
    assert max(float(m["jacobian_norm"]) for m in d.values()) < 20
    assert float(d[512]["grad_norm"]) < 5 * float(d[128]["grad_norm"])
    assert all(float(m["snr"]) > 0.5 for m in d.values())


def test_bad_horizons(setup):
    venv, params = setup
    with pytest.raises(ValueError, match=r"horizons=\(0,\) is invalid"):
        gradient_diagnostics(venv, params, linear_policy, jnp.zeros(4), seeding.key(0), (0,))


@pytest.fixture(scope="module")
def double():
    with jax.enable_x64(True):
        # Semi-implicit Euler at MuJoCo's 10 ms (its own integrator): a quicker compile than
        # RK4. Explicit Euler at 50 ms was quicker still, but it gains energy: falling, some
        # starts overflowed within 3 s, and LQR lost some others (7 of 300 draws).
        venv, params = rlcart.make_vec(
            "inverted_double_pendulum_v5", 8, integrator="semi_implicit", substeps=5
        )
        yield venv, params


def state_policy(w, obs):
    """a = tanh(w . state vector) on the double pendulum, the state read from the
    observation (x, the hinges' sines and cosines, the velocities)."""
    angles = jnp.arctan2(obs[:, 1:3], obs[:, 3:5])
    return jnp.tanh(jnp.concatenate([obs[:, :1], angles, obs[:, 5:8]], 1) @ w)[:, None]


def test_double_pendulum(double, x64):
    """Through the systems seam: one step's Jacobian with no force is the linearisation's
    A at each start; falling with no force the Jacobian grows a hundredfold in 3 s, and
    under LQR it stays bounded (measured over 300 draws: at least 530-fold, at most 2.9)."""
    venv, params = double
    # One program for both policies (compiled once; eagerly, each piece would compile).
    diagnose = jax.jit(
        lambda w: gradient_diagnostics(venv, params, state_policy, w, seeding.key(0), (1, 64))
    )
    fell = diagnose(jnp.zeros(6))
    _, vstate = venv.reset(seeding.key(0), params)
    starts = dp.DoublePendulumState.at(vstate.env.q, vstate.env.v)
    a = jax.vmap(lambda s: dp.linearize(params, s)[0])(starts)
    expected = np.mean(np.linalg.norm(np.asarray(a), ord=2, axis=(1, 2)))
    np.testing.assert_allclose(fell[1]["jacobian_norm"], expected, rtol=1e-9)
    assert fell[64]["jacobian_norm"] > 100 * fell[1]["jacobian_norm"]
    w = -dp.lqr(params)[0][0] / dp.GEAR
    held = diagnose(w)
    assert held[64]["jacobian_norm"] < 10
    assert all(np.isfinite(float(v)) for m in held.values() for v in m.values())
