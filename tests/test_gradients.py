"""Every differentiable path against float64 finite differences.

`jax.test_util.check_grads` checks forward and reverse mode along random directions;
`_fd_per_leaf` checks the gradient with respect to each physics parameter separately with
central differences (all perturbations in one vmapped, compiled call).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from jax.test_util import check_grads

import rlcart
from rlcart.systems import slider_limit

INTEGRATORS = ("euler", "semi_implicit", "rk4")
HORIZON = 50


def _params(integrator):
    """Balance physics with every optional term switched on and the wall in contact. Used
    with the swingup task, which never terminates, so no reset cuts the rollout."""
    _, params = rlcart.make(
        "balance",
        integrator=integrator,
        pole_inertia=0.15,
        cart_friction=0.05,
        cart_damping=0.3,
        pole_friction=0.01,
        pole_tilt=0.02,
        friction_smoothing=0.05,
        track_stiffness=50.0,
        track_damping=2.0,
        x_limit=0.02,
        theta_limit=10.0,
        substeps=2,
    )
    return params


def _float_leaves(params):
    return {
        f.name: getattr(params, f.name)
        for f in dataclasses.fields(params)
        if f.metadata.get("pytree_node", True) and getattr(params, f.name) is not None
    }


STATE0 = (0.1, 0.3, 0.08, -0.2)


def _state():
    return rlcart.CartPoleEnvState(*(jnp.asarray(v) for v in STATE0), jnp.asarray(0, jnp.int32))


def _rollout_return(env, params, state, actions, key):
    def body(carry, action):
        state, total = carry
        _, state, reward, _, _, _ = env.step(key, state, action, params)
        return (state, total + reward), None

    (state, total), _ = jax.lax.scan(body, (state, 0.0), actions)
    return total + state.x + state.theta  # end state counts too


def _scalar_functions(env, key):
    """The paths under test as functions of (params, physical state, actions)."""

    def step_fn(params, phys, actions):
        state = rlcart.CartPoleEnvState(*phys, jnp.asarray(0, jnp.int32))
        obs, nxt, reward, *_ = env.step(key, state, actions[0], params)
        return jnp.sum(obs) + reward + nxt.theta_dot

    def rollout_fn(params, phys, actions):
        state = rlcart.CartPoleEnvState(*phys, jnp.asarray(0, jnp.int32))
        return _rollout_return(env, params, state, actions, key)

    return {"step": step_fn, "rollout": rollout_fn}


@pytest.fixture(scope="module", params=INTEGRATORS)
def setup(request):
    with jax.enable_x64(True):
        env, _ = rlcart.make("swingup")
        params = _params(request.param)
        actions = 0.4 * jnp.sin(jnp.arange(HORIZON, dtype=jnp.float64) / 3.0 + 1.0)[:, None]
        phys = tuple(jnp.asarray(v, jnp.float64) for v in STATE0)
        yield env, params, phys, actions


@pytest.mark.parametrize("path", ["step", "rollout"])
def test_check_grads_action_state_params(setup, path, x64):
    env, params, phys, actions = setup
    fn = _scalar_functions(env, seeding.key(0))[path]
    check_grads(
        fn, (params, phys, actions), order=1, modes=("fwd", "rev"), atol=1e-5, rtol=1e-5, eps=1e-6
    )


def _fd_per_leaf(fn, params, eps=1e-6):
    leaves = _float_leaves(params)
    names = sorted(leaves)
    base = jnp.array([leaves[n] for n in names], jnp.float64)

    def f_of_vector(v):
        return fn(params.replace(**dict(zip(names, v, strict=True))))

    bumps = eps * jnp.maximum(jnp.abs(base), 1.0)
    eye = jnp.eye(len(names)) * bumps[:, None]
    plus, minus = jax.vmap(f_of_vector)(base + eye), jax.vmap(f_of_vector)(base - eye)
    fd = (plus - minus) / (2 * bumps)
    return names, np.asarray(jax.grad(f_of_vector)(base)), np.asarray(fd)


@pytest.mark.parametrize("path", ["step", "rollout"])
def test_gradient_each_parameter(setup, path, x64):
    env, params, phys, actions = setup
    fn = _scalar_functions(env, seeding.key(0))[path]
    names, grad, fd = _fd_per_leaf(jax.jit(lambda p: fn(p, phys, actions)), params)
    for name, g, f in zip(names, grad, fd, strict=True):
        assert abs(g - f) <= 1e-6 + 1e-5 * abs(f), f"d/d {name}: autodiff {g}, FD {f}"
    moved = {n for n, g in zip(names, grad, strict=True) if abs(g) > 1e-8}
    # Limits only gate resets and the wall; everything physical must matter.
    assert {
        "gravity",
        "cart_mass",
        "pole_mass",
        "pole_half_length",
        "pole_inertia",
        "cart_friction",
        "cart_damping",
        "pole_friction",
        "pole_tilt",
        "force_max",
        "dt",
        "track_stiffness",
    } <= moved


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_slider_limit_gradients_match_finite_differences(x64, integrator):
    """inverted_pendulum_v5's cart pressed into MuJoCo's soft slider limit: d(next state)/d
    (state, force) and d/d(every constant, the limit's solref, solimp and invweight0
    included), float64 central differences, with each integrator. The cart starts 3 mm
    into the limit, deeper than solimp's 1 mm width, where d0, width, midpoint and power no
    longer act (MuJoCo's limit force jumps where contact begins, by its damping term, and
    its impedance has a kink at the width: neither lies within the differences' reach
    here). Refsafe's 2 x 0.02 s time constant replaces timeconst's 0.02 s."""
    _, params = rlcart.make("inverted_pendulum_v5", integrator=integrator)
    phys = tuple(jnp.asarray(v) for v in (1.003, 0.4, 0.05, -0.3))

    def next_state(phys, force, params=params):
        s = rlcart.physics_step(params, rlcart.CartPoleState(*phys), force)
        return rlcart.state_vector(s)

    unlimited = params.replace(**{name: None for name in slider_limit.FIELDS})
    pushed = next_state(phys, 37.0) - next_state(phys, 37.0, unlimited)
    assert float(jnp.abs(pushed[1])) > 0.05, pushed  # the limit acts
    check_grads(next_state, (phys, 37.0), order=1, modes=("fwd", "rev"), eps=1e-6, rtol=1e-5)
    leaves = _float_leaves(params)

    def of_constants(leaves):
        return next_state(phys, 37.0, params.replace(**leaves))

    check_grads(of_constants, (leaves,), order=1, modes=("fwd", "rev"), eps=1e-6, rtol=1e-5)
    moved = jax.jacobian(of_constants)(leaves)
    for name in ("limit_dampratio", "limit_dwidth", "limit_invweight", "limit_margin"):
        assert float(jnp.abs(moved[name]).max()) > 1e-2, (name, moved[name])


def test_gradients_in_every_task(x64):
    """Reward and observation are differentiable in the action in each registered task."""
    for name in rlcart.registered():
        env, params = rlcart.make(name)
        _, state = env.reset(seeding.key(1), params)
        action = jnp.asarray(0.3) if not env.discrete else jnp.asarray(1.0)

        def f(a, state=state, env=env, params=params):
            obs, _, reward, *_ = env.step(seeding.key(2), state, a, params)
            return jnp.sum(obs) + reward

        check_grads(f, (action,), order=1, modes=("fwd", "rev"), atol=1e-5, rtol=1e-5)


def _quoted_tolerance(quoted: str) -> float:
    """Half a unit in the last quoted digit, but no finer than float32's rounding."""
    mantissa, _, exponent = quoted.partition("e")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    half_unit = 0.5 * 10.0 ** (int(exponent or 0) - decimals)
    return max(half_unit, 2e-6 * abs(float(quoted)))


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_article_figure(dtype):
    """The article's printed Jacobian of one step with respect to the force.

    The article prints float32 output; its theta digits past the 7th are float32 rounding
    (float64 gives -7.09706769e-05), so each figure is checked to the digits it quotes or to
    float32 accuracy, whichever is coarser, in both precisions.
    """
    with jax.enable_x64(dtype == "float64"):
        _, params = rlcart.make("balance")
        state = rlcart.CartPoleState(x=0.0, x_dot=0.0, theta=0.1, theta_dot=0.0)
        jac = jax.jacfwd(rlcart.physics_step, argnums=2)(params, state, 18.0)
        expected = {
            "x": "0.00019021",
            "x_dot": "0.01902054",
            "theta": "-7.0970666e-05",
            "theta_dot": "-0.00709707",
        }
        for field, quoted in expected.items():
            value = getattr(jac, field)
            assert value.dtype == jnp.dtype(dtype)
            assert abs(float(value) - float(quoted)) <= _quoted_tolerance(quoted), (field, value)


def test_vec_env_rollout_gradient_across_resets(x64):
    """Reverse and forward mode through `VecEnv.step` in a scan (the APG path), with envs
    that terminate and reset mid-rollout: autodiff equals float64 finite differences."""
    venv, params = rlcart.make_vec("balance", 4)
    _, vstate = venv.reset(seeding.key(0), params)
    # Env 0 starts about to fall, so it terminates and restarts inside the window.
    env0 = vstate.env.replace(
        theta=vstate.env.theta.at[0].set(0.2), theta_dot=vstate.env.theta_dot.at[0].set(1.0)
    )
    vstate = vstate.replace(env=env0)
    actions = 0.3 * jnp.cos(jnp.arange(40 * 4, dtype=jnp.float64).reshape(40, 4) / 5.0 + 0.5)

    def total_reward(actions, pole_mass):
        p = params.replace(pole_mass=pole_mass)

        def body(carry, action):
            state, total = carry
            _, state, reward, term, trunc, _ = venv.step(seeding.key(1), state, action, p)
            return (state, total + reward.sum()), term | trunc

        (_, total), done = jax.lax.scan(body, (vstate, 0.0), actions)
        return total, done

    _, done = total_reward(actions, params.pole_mass)
    assert bool(done[:, 0].any()), "env 0 should reset inside the window"
    check_grads(
        lambda a, m: total_reward(a, m)[0],
        (actions, params.pole_mass),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-6,
        rtol=1e-6,
        eps=1e-6,
    )
