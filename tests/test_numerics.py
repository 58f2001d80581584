"""Integrator convergence orders, energy behaviour and the optional physics terms (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rlcart
from rlcart.systems.cartpole import energy
from rlcart.systems.cartpole import step as physics_step


def _integrate(params, state, steps, force=0.0):
    def body(s, _):
        s = physics_step(params, s, force)
        return s, energy(params, s)

    return jax.lax.scan(body, state, None, length=steps)


def _vec(s):
    return np.array([s.x, s.x_dot, s.theta, s.theta_dot])


def _state(*values):
    return rlcart.CartPoleState(*(jnp.asarray(v, jnp.float64) for v in values))


@pytest.mark.parametrize(
    "integrator, steps, order",
    [
        ("euler", (32, 64, 128), 1.0),
        ("semi_implicit", (32, 64, 128), 1.0),
        ("rk4", (64, 128, 256), 4.0),
    ],
)
def test_convergence_order(integrator, steps, order, x64):
    """Error at t = 1 s from a large swing (theta = 0.6) against RK4 with 4096 steps."""
    _, base = rlcart.make("cartpole_v1")
    s0 = _state(0.0, 0.2, 0.6, 0.0)

    def final(integ, n):
        return _vec(_integrate(base.replace(integrator=integ, dt=1.0 / n), s0, n)[0])

    ref = final("rk4", 4096)
    errors = [np.abs(final(integrator, n) - ref).max() for n in steps]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Measured: euler 1.01, 1.01; semi_implicit 1.00, 1.00; rk4 3.78, 3.90.
    assert abs(orders[-1] - order) < 0.15 * order, (errors, orders)


def test_energy(x64):
    """No force, no friction, dt = 0.01, a swing from theta = 2.5 rad (E0 = -0.393 J).

    Bounds from measurement: RK4 drifts 4.8e-9 J in 10 s; semi-implicit Euler oscillates
    within 0.003 J in 10 s and 0.011 J in 100 s (bounded, symplectic); explicit Euler gains
    0.27 J in 10 s and 3.8 J in 100 s.
    """
    _, base = rlcart.make("cartpole_v1")
    s0 = _state(0.0, 0.0, 2.5, 0.0)
    e0 = float(energy(base, s0))

    def drift(integ, seconds):
        _, e = _integrate(base.replace(integrator=integ, dt=0.01), s0, int(seconds * 100))
        return float(np.abs(np.asarray(e) - e0).max())

    assert drift("rk4", 10) < 1e-8
    assert drift("semi_implicit", 10) < 0.005
    assert drift("semi_implicit", 100) < 0.02
    assert drift("euler", 100) > 1.0  # the contrast that makes the bound above meaningful


def test_zero_coefficients_reduce_to_gymnasium(x64):
    """Friction, damping, tilt and wall terms with coefficients 0, and the uniform rod's
    inertia given explicitly, give the same steps as the default (Gymnasium's) model."""
    _, base = rlcart.make("cartpole_v1")
    rod = base.pole_mass * base.pole_half_length**2 / 3.0
    explicit = base.replace(
        cart_friction=0.0,
        cart_damping=0.0,
        pole_friction=0.0,
        pole_tilt=0.0,
        pole_inertia=rod,
        track_stiffness=0.0,
        track_damping=0.0,
    )
    s0 = _state(0.3, -0.4, 0.1, 0.7)
    for integ in rlcart.INTEGRATORS:
        a = _vec(_integrate(base.replace(integrator=integ), s0, 50, 3.0)[0])
        b = _vec(_integrate(explicit.replace(integrator=integ), s0, 50, 3.0)[0])
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13, err_msg=integ)


def test_cart_friction_decelerates_at_mu_g(x64):
    """A sliding cart with a negligible pole decelerates at mu * g (Coulomb friction)."""
    _, params = rlcart.make(
        "cartpole_v1",
        pole_mass=1e-9,
        cart_friction=0.2,
        dt=0.001,
        friction_smoothing=1e-4,
        integrator="rk4",
    )
    x_ddot, _ = rlcart.accelerations(params, _state(0.0, 1.0, 0.0, 0.0), 0.0)
    np.testing.assert_allclose(x_ddot, -0.2 * params.gravity, rtol=1e-6)
    x_ddot, _ = rlcart.accelerations(params, _state(0.0, -1.0, 0.0, 0.0), 0.0)
    np.testing.assert_allclose(x_ddot, 0.2 * params.gravity, rtol=1e-6)


@pytest.mark.parametrize(
    "term", [{"pole_friction": 0.01}, {"cart_friction": 0.1}, {"cart_damping": 0.5}]
)
def test_friction_dissipates_energy(term, x64):
    _, params = rlcart.make(
        "cartpole_v1", integrator="rk4", dt=0.005, friction_smoothing=0.02, **term
    )
    s0 = _state(0.0, 0.5, 2.5, 0.0)
    _, e = _integrate(params, s0, 2000)
    e = np.asarray(e)
    assert e[-1] < float(energy(params, s0)) - 0.01
    # Non-increasing up to RK4's error where the cart's velocity reverses inside one step
    # (the smooth sign turns over there): measured at most 1.9e-7 J, against 0.1 J lost.
    assert np.diff(e).max() < 1e-6, "friction must not add energy"


def test_soft_wall_pushes_back(x64):
    _, params = rlcart.make("swingup")
    x_ddot, _ = rlcart.accelerations(params, _state(4.1, 0.0, 0.0, 0.0), 0.0)
    assert x_ddot < -100.0
    x_ddot_inside, _ = rlcart.accelerations(params, _state(3.9, 0.0, 0.0, 0.0), 0.0)
    assert abs(x_ddot_inside) < 1e-9


def test_fast_sincos_accuracy():
    """The float32 polynomial sin/cos against float64 NumPy, |theta| <= 100."""
    theta = np.linspace(-100, 100, 2_000_001, dtype=np.float32)
    sin, cos = jax.jit(rlcart.sincos)(theta)
    exact = theta.astype(np.float64)
    assert np.abs(np.asarray(sin) - np.sin(exact)).max() < 2e-7
    assert np.abs(np.asarray(cos) - np.cos(exact)).max() < 2e-7
    d_sin = jax.vmap(jax.grad(lambda t: rlcart.sincos(t)[0]))(theta[:1000])
    np.testing.assert_allclose(d_sin, np.cos(exact[:1000]), atol=2e-7)


def test_a_tilted_pole_balances_at_minus_its_tilt(x64):
    """pole_tilt turns the centre of mass off the pole's axis: at rest the pole is balanced
    at theta = -tilt, and at theta = 0 gravity tips it towards +theta."""
    _, params = rlcart.make("inverted_pendulum_v5")
    tilt = float(params.pole_tilt)
    x_ddot, theta_ddot = rlcart.accelerations(params, _state(0.0, 0.0, -tilt, 0.0), 0.0)
    np.testing.assert_allclose([x_ddot, theta_ddot], [0.0, 0.0], atol=1e-15)
    _, theta_ddot = rlcart.accelerations(params, _state(0.0, 0.0, 0.0, 0.0), 0.0)
    assert theta_ddot > 0.04  # MuJoCo's: 0.0498 rad/s^2


def test_cart_damping_is_a_viscous_force(x64):
    """With a negligible pole, the cart decelerates at b v / M."""
    _, params = rlcart.make("cartpole_v1", pole_mass=1e-9, cart_damping=2.0)
    x_ddot, _ = rlcart.accelerations(params, _state(0.0, 1.5, 0.0, 0.0), 0.0)
    np.testing.assert_allclose(x_ddot, -2.0 * 1.5 / params.cart_mass, rtol=1e-6)
