"""LQR and linearisation: against SciPy's Riccati solver and Gymnasium's equations, float64
finite differences, and closed-loop rollouts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from jax.test_util import check_grads

import rlcart
from rlcart.toolbox.control import linearize, lqr, solve_dare


def test_gain_for_gymnasium_model(x64):
    """Discrete LQR (Q = I, R = 1) on Gymnasium's model (its 20 ms Euler step, linearised
    about upright) gives K = [-0.91, -2.13, -30.6, -7.84], as SciPy's
    solve_discrete_are on the same linearisation does."""
    import scipy.linalg

    _, params = rlcart.make("cartpole_v1")
    controller = lqr(params)
    np.testing.assert_allclose(controller.gain[0], [-0.91, -2.13, -30.6, -7.84], rtol=6e-3)
    a, b = linearize(params)
    a64, b64 = np.asarray(a, np.float64), np.asarray(b, np.float64)
    p_scipy = scipy.linalg.solve_discrete_are(a64, b64, np.eye(4), np.eye(1))
    gain = np.linalg.solve(1 + b64.T @ p_scipy @ b64, b64.T @ p_scipy @ a64)
    np.testing.assert_allclose(controller.gain, gain, rtol=1e-8, atol=1e-10)
    p = controller.cost_matrix
    residual = a.T @ p @ a - a.T @ p @ b @ jnp.linalg.solve(1 + b.T @ p @ b, b.T @ p @ a)
    np.testing.assert_allclose(residual + jnp.eye(4), p, atol=1e-9)  # the Riccati equation
    assert np.all(np.abs(np.linalg.eigvals(a - b @ controller.gain)) < 1)


def test_unstable_eigenvalue_of_upright(x64):
    """Gymnasium's equations linearised about upright: theta_acc = g theta / (l (4/3 - m_p /
    M)) at no force, a rate of sqrt(9.8 / (0.5 (4/3 - 0.1 / 1.1))) = 3.97 1/s (the
    continuous-time rate: measured through an RK4 step of 0.1 ms; Gymnasium's own Euler step
    of 20 ms has log|lambda| / dt = log(1 + 0.02 * 3.97) / 0.02 = 3.82)."""
    _, params = rlcart.make("cartpole_v1")
    total = params.cart_mass + params.pole_mass
    expected = np.sqrt(
        params.gravity / (params.pole_half_length * (4 / 3 - params.pole_mass / total))
    )
    assert abs(expected - 3.97) < 0.005, expected
    fine = params.replace(dt=1e-4, integrator="rk4")
    rate = np.log(np.abs(np.linalg.eigvals(linearize(fine)[0]))).max() / fine.dt
    assert abs(rate - expected) < 0.01, (rate, expected)
    euler = np.log(np.abs(np.linalg.eigvals(linearize(params)[0]))).max() / params.dt
    np.testing.assert_allclose(euler, np.log(1 + 0.02 * rate) / 0.02, rtol=1e-3)


def test_linearisation_matches_finite_differences(x64):
    _, params = rlcart.make("balance", integrator="rk4", cart_friction=0.05, friction_smoothing=0.1)
    state = rlcart.CartPoleState(*(jnp.asarray(v) for v in (0.1, 0.2, 0.05, -0.3)))
    a, b = linearize(params, state, 1.5)

    def step(x, u):
        s = rlcart.physics_step(params, rlcart.CartPoleState(*x), u)
        return np.array([s.x, s.x_dot, s.theta, s.theta_dot])

    x0, eps = np.array([0.1, 0.2, 0.05, -0.3]), 1e-6
    fd_a = np.stack(
        [(step(x0 + eps * e, 1.5) - step(x0 - eps * e, 1.5)) / (2 * eps) for e in np.eye(4)], axis=1
    )
    fd_b = (step(x0, 1.5 + eps) - step(x0, 1.5 - eps)) / (2 * eps)
    np.testing.assert_allclose(a, fd_a, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(b[:, 0], fd_b, rtol=1e-6, atol=1e-9)


def test_lqr_cost_is_differentiable_in_physics(x64):
    """d(optimal cost)/d(pole mass, half length) through linearisation and the Riccati
    solve, against float64 finite differences."""
    _, params = rlcart.make("cartpole_v1")
    x0 = rlcart.CartPoleState(*(jnp.asarray(v) for v in (0.1, 0.0, 0.05, 0.0)))

    def cost(pole_mass, length):
        return lqr(params.replace(pole_mass=pole_mass, pole_half_length=length)).cost(x0)

    check_grads(
        cost,
        (jnp.asarray(0.1), jnp.asarray(0.5)),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-5,
        rtol=1e-5,
        eps=1e-6,
    )


@pytest.mark.parametrize("name", ["cartpole_v1", "balance"])
def test_lqr_balances_every_start(name):
    """Even CartPole-v1's bang-bang force, sign(-K x) * 10 N, keeps every start up for all
    500 steps; the continuous LQR force (clipped to force_max) keeps balance up too."""
    venv, params = rlcart.make_vec(name, 256)
    controller = lqr(params)
    _, state = venv.reset(seeding.key(0), params)

    def policy(env_state):
        u = jax.vmap(controller.force)(env_state)
        if venv.env.discrete:
            return (u > 0).astype(jnp.int32)
        return u / params.force_max

    @jax.jit
    def run(env_state):
        def body(carry, _):
            env_state, alive = carry
            nxt, _, term, _ = venv.transition(env_state, policy(env_state), params)
            return (nxt, alive & ~term), None

        return jax.lax.scan(body, (env_state, jnp.ones(256, bool)), None, length=500)[0][1]

    assert bool(run(state.env).all())


def test_dare_rejects_bad_shapes():
    a, b = jnp.eye(4), jnp.ones((4, 1))
    with pytest.raises(ValueError, match=r"q has shape \(3, 3\); expected \(4, 4\)"):
        solve_dare(a, b, jnp.eye(3), jnp.eye(1))


def test_evaluations_compare_against_the_systems_lqr():
    """evaluate.py's LQR comparison (agents.training.evaluation.lqr_act, from the system's
    step linearised about upright) acts as LQR does: on balance's starts its quadratic cost
    is below that of the same controller with the gain scaled by 0.7 or 1.4 (LQR minimises
    that cost for the linear model, which is the system's about upright), and it keeps the
    pole up; its gain is rlcart.lqr's, in actions."""
    from agents.training.evaluation import balance_cost, evaluate, lqr_act

    env, params = rlcart.make("balance")
    assert env.task.compare_lqr
    venv = rlcart.VecEnv(env, 64)
    act, gain = lqr_act(env, params)
    np.testing.assert_allclose(gain * params.force_max, lqr(params).gain, rtol=1e-4)
    key = jax.random.key(seeding.seed(3))
    cost = balance_cost(venv, params, act, gain, key)
    for scale in (0.7, 1.4):
        assert cost < balance_cost(venv, params, act, scale * gain, key), scale
    assert float(evaluate(venv, params, act, gain, key)["success"]) == 1.0
