"""Sensitivity Jacobians and trajectory optimisation / MPC (issue 4, first parts)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from jax.test_util import check_grads

import rlcart
from rlcart.toolbox.sensitivity import rollout, rollout_sensitivity, step_sensitivity
from rlcart.toolbox.trajopt import MPC, article_cost, optimize_forces, plan_cost

ARTICLE_STATE = (0.0, 0.0, 0.1, 0.0)  # the article's start


def _state(values=ARTICLE_STATE):
    return rlcart.CartPoleState(*(jnp.asarray(v) for v in values))


def _vec(s):
    return np.array([s.x, s.x_dot, s.theta, s.theta_dot])


def test_step_sensitivity_is_the_article_figure():
    _, params = rlcart.make("balance")
    sens = step_sensitivity(params, _state(), 18.0)
    np.testing.assert_allclose(
        _vec(sens.force), [0.00019021, 0.01902054, -7.0970666e-05, -0.00709707], rtol=3e-5
    )
    # Pushing right moves the cart right and tips the pole left (theta decreases).
    assert sens.force.x > 0 and sens.force.theta < 0


def test_sensitivities_match_finite_differences(x64):
    _, params = rlcart.make("balance", cart_friction=0.05, friction_smoothing=0.1)
    state = _state((0.1, 0.3, 0.05, -0.2))
    forces = jnp.linspace(-3.0, 4.0, 20)
    sens = rollout_sensitivity(params, state, forces)
    final = lambda p, s, f: _vec(rollout(p, s, f)[0])
    eps = 1e-6
    for i in (0, 7, 19):
        bump = jnp.zeros(20).at[i].set(eps)
        fd = (final(params, state, forces + bump) - final(params, state, forces - bump)) / (2 * eps)
        np.testing.assert_allclose(_vec(sens.force)[:, i], fd, rtol=1e-5, atol=1e-9)
    for field in ("x_dot", "theta"):
        plus = state.replace(**{field: getattr(state, field) + eps})
        minus = state.replace(**{field: getattr(state, field) - eps})
        fd = (final(params, plus, forces) - final(params, minus, forces)) / (2 * eps)
        got = np.array(
            [
                getattr(getattr(sens.state, out), field)
                for out in ("x", "x_dot", "theta", "theta_dot")
            ]
        )
        np.testing.assert_allclose(got, fd, rtol=1e-5, atol=1e-9)
    for name in ("pole_mass", "pole_half_length", "cart_friction", "gravity"):
        value = getattr(params, name)
        fd = (
            final(params.replace(**{name: value + eps}), state, forces)
            - final(params.replace(**{name: value - eps}), state, forces)
        ) / (2 * eps)
        got = np.array(
            [
                getattr(getattr(sens.params, out), name)
                for out in ("x", "x_dot", "theta", "theta_dot")
            ]
        )
        np.testing.assert_allclose(got, fd, rtol=1e-5, atol=1e-9)


def test_plan_cost_gradient(x64):
    _, params = rlcart.make("balance")
    z = 0.3 * jnp.sin(jnp.arange(30.0))
    check_grads(
        lambda z: plan_cost(params, _state(), z, article_cost),
        (z,),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-7,
        rtol=1e-6,
        eps=1e-6,
    )


def test_open_loop_optimisation_respects_limits():
    """The article's problem (theta0 = 0.1, 100 steps, mean(theta^2 + 0.1 x^2)), 18 N limit:
    from the zero-force start's 0.0430 to 0.0083 in 300 steps (measured; 1,000 steps or a
    50 N limit reach 0.0076 and 0.0071, so about 82% is this cost's optimum here)."""
    _, params = rlcart.make("balance")
    forces, history = jax.jit(lambda s: optimize_forces(params, s, iterations=300))(_state())
    assert float(history[-1]) < 0.22 * float(history[0])
    assert float(jnp.abs(forces).max()) <= params.force_max + 1e-6
    assert forces.shape == (100,)


def test_mpc_balances_from_the_reset_distribution():
    venv, params = rlcart.make_vec("balance", 8)
    mpc = MPC()
    _, vstate = venv.reset(seeding.key(0), params)

    @jax.jit
    def run(env_state):
        plans = jnp.zeros((8, mpc.horizon))

        def body(carry, _):
            env_state, plans, alive = carry
            force, plans = jax.vmap(lambda s, pl: mpc.act(params, s, pl))(env_state, plans)
            nxt, _, term, _ = venv.transition(env_state, force / params.force_max, params)
            return (nxt, plans, alive & ~term), None

        return jax.lax.scan(body, (env_state, plans, jnp.ones(8, bool)), None, length=500)[0]

    final, _, alive = run(vstate.env)
    assert bool(alive.all())
    assert float(jnp.abs(final.theta).max()) < 0.05


def test_bad_input():
    _, params = rlcart.make("balance")
    with pytest.raises(ValueError, match=r"forces has shape \(0,\)"):
        rollout_sensitivity(params, _state(), jnp.zeros(0))
    with pytest.raises(ValueError, match=r"horizon=0 is invalid"):
        optimize_forces(params, _state(), horizon=0)
    with pytest.raises(ValueError, match=r"iterations=0 is invalid"):
        MPC(iterations=0)


def test_ilqr_finds_the_article_problems_optimum(x64):
    """iLQR on the article's problem (theta0 = 0.1, 100 steps, mean(theta^2 + 0.1 x^2), 18
    N): within 30 iterations it gets at least as low as 1,000 iterations of projected Adam
    on the forces (the cost's optimum), its history never rises,
    and tracking the plan through the env reproduces its cost."""
    from rlcart.toolbox import trajopt as il

    env, params = rlcart.make("balance")
    horizon = 100
    step = il.vector_step(env, params)

    def cost(x, u):
        del u
        return (x[2] ** 2 + 0.1 * x[0] ** 2) / horizon

    plan = il.ilqr(step, cost, jnp.asarray(ARTICLE_STATE), jnp.zeros(horizon), iterations=30)
    _, adam = optimize_forces(params, _state(), horizon, article_cost, 1000)
    assert plan.costs[0] == pytest.approx(float(adam[0]), rel=1e-9)  # both from zero force
    assert float(plan.costs[-1]) <= float(adam[-1]) + 1e-6, (plan.costs[-1], adam[-1])
    assert float(plan.costs[-1]) < 0.0077
    assert np.all(np.diff(np.asarray(plan.costs)) <= 0)
    assert np.all(np.abs(plan.actions) <= 1)
    states, _ = il.track_plan(env, params, plan, _state())
    assert float(article_cost(states, None)) == pytest.approx(float(plan.costs[-1]), rel=1e-9)


def test_ilqr_on_a_linear_quadratic_problem_is_lqr(x64):
    """On the linearised balance step with a quadratic cost and actions far from their
    bounds, one iLQR iteration lands on the optimum: its feedback gains are the
    finite-horizon LQR gains of the same weights, computed here by the Riccati recursion."""
    from rlcart.toolbox import trajopt as il
    from rlcart.toolbox.control import linearize

    _, params = rlcart.make("balance")
    a, b = linearize(params)
    b = b[:, 0] * params.force_max  # per unit action
    q, r, horizon = jnp.diag(jnp.asarray([1.0, 0.1, 10.0, 0.1])), 0.01, 40

    def step(x, u):
        return a @ x + b * u

    def cost(x, u):
        return x @ q @ x + r * u**2

    x0 = jnp.asarray([0.0, 0.0, 1e-4, 0.0])
    plan = il.ilqr(step, cost, x0, jnp.zeros(horizon), iterations=3, mu=0.0)
    p, gains = jnp.zeros((4, 4)), []  # the Riccati recursion from the end, the cost on x'
    for _ in range(horizon):
        w = p + q
        curvature = r + b @ w @ b
        gains.append(-(b @ w @ a) / curvature)
        p = a.T @ w @ a - jnp.outer(a.T @ w @ b, b @ w @ a) / curvature
    expected = jnp.stack(gains[::-1])
    np.testing.assert_allclose(plan.gains, expected, rtol=1e-6, atol=1e-9)
    # The first iteration already reached the optimum: the later ones change nothing.
    assert float(plan.costs[1]) == pytest.approx(float(plan.costs[-1]), rel=1e-9)
    assert float(plan.costs[1]) < float(plan.costs[0])
    assert np.abs(plan.actions).max() < 0.1  # never at a bound
