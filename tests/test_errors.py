"""Bad input raises ValueError on the host, before anything is compiled, naming the key,
the value and what is accepted."""

import re

import jax
import jax.numpy as jnp
import pytest
import seeding

import rlcart


@pytest.mark.parametrize(
    "call, message",
    [
        (
            lambda: rlcart.make("cartpol"),
            r"unknown task 'cartpol'.*balance, cartpole_v1, double_swingup,"
            r" inverted_double_pendulum_v5,"
            r" inverted_pendulum_v5, swingup",
        ),
        (
            lambda: rlcart.make("balance", integrator="rk45"),
            r"integrator='rk45' is unknown.*euler, semi_implicit, rk4",
        ),
        (
            lambda: rlcart.make("balance", pole_lenght=1.0),
            r"unknown CartPoleParams field 'pole_lenght'.*pole_half_length",
        ),
        (lambda: rlcart.make("balance", cart_mass=0.0), r"cart_mass=0.0 .*expected a value > 0"),
        (lambda: rlcart.make("balance", pole_mass=-1.0), r"pole_mass=-1.0 .*> 0"),
        (lambda: rlcart.make("balance", pole_half_length=0), r"pole_half_length=0.0 .*> 0"),
        (lambda: rlcart.make("balance", dt=-0.01), r"dt=-0.01 .*> 0"),
        (lambda: rlcart.make("balance", substeps=0), r"substeps=0 .*integer >= 1"),
        (lambda: rlcart.make("balance", substeps=2.5), r"substeps=2.5 .*integer >= 1"),
        (lambda: rlcart.make("balance", gravity=float("nan")), r"gravity=nan is not finite"),
        (lambda: rlcart.make("balance", force_max=float("inf")), r"force_max=inf is not finite"),
        (lambda: rlcart.make("balance", cart_friction=-0.1), r"cart_friction=-0.1 .*>= 0"),
        (lambda: rlcart.make("balance", pole_mass="heavy"), r"pole_mass='heavy' is invalid"),
        (lambda: rlcart.make("balance", pole_mass="0.1"), r"pole_mass='0.1' is invalid"),
        (lambda: rlcart.make("balance", pole_mass=[0.1, 0.2]), r"an array of one value per env"),
        (lambda: rlcart.make_vec("balance", 0), r"num_envs=0 .*integer >= 1"),
        (
            lambda: rlcart.randomize(seeding.key(0), rlcart.CartPoleParams(), {"mass": (1, 2)}, 4),
            r"unknown randomized field 'mass'.*cart_mass",
        ),
        (
            lambda: rlcart.randomize(
                seeding.key(0), rlcart.CartPoleParams(), {"pole_mass": (0.3, 0.1)}, 4
            ),
            r"pole_mass.*low <= high",
        ),
        (
            lambda: rlcart.randomize(
                seeding.key(0), rlcart.CartPoleParams(), {"pole_mass": (-0.1, 0.1)}, 4
            ),
            r"pole_mass=-0.1 .*> 0",
        ),
        (
            lambda: rlcart.randomize(
                seeding.key(0), rlcart.CartPoleParams(), {"substeps": (1, 2)}, 4
            ),
            r"'substeps' is static",
        ),
    ],
)
def test_bad_params(call, message):
    with pytest.raises(ValueError, match=message):
        call()


@pytest.mark.parametrize(
    "name, action, message",
    [
        ("balance", jnp.zeros(2), r"balance: action has shape \(2,\); expected \(\) or \(1,\)"),
        ("cartpole_v1", jnp.zeros(1, jnp.int32), r"shape \(1,\); expected \(\) \(discrete"),
    ],
)
def test_wrong_action_shape(name, action, message):
    env, params = rlcart.make(name)
    _, state = env.reset(seeding.key(0), params)
    with pytest.raises(ValueError, match=message):
        jax.jit(env.step)(seeding.key(0), state, action, params)


def test_wrong_batched_action_shape():
    venv, params = rlcart.make_vec("balance", 8)
    _, state = venv.reset(seeding.key(0), params)
    with pytest.raises(ValueError, match=r"shape \(4,\); expected \(8,\) or \(8, 1\)"):
        venv.step(seeding.key(0), state, jnp.zeros(4), params)


def test_out_of_range_discrete_actions_clip():
    """cartpole_v1: an integer action outside {0, 1} is clipped to it; a float is the
    relaxed force (its gradient is tested in test_gradients)."""
    env, params = rlcart.make("cartpole_v1")
    _, state = env.reset(seeding.key(0), params)
    step = lambda a: float(env.step(seeding.key(1), state, a, params)[1].x_dot)
    assert step(jnp.int32(5)) == step(jnp.int32(1)) and step(jnp.int32(-7)) == step(jnp.int32(0))
    assert step(jnp.int32(1)) > step(jnp.int32(0))
    assert step(jnp.float32(0.5)) != step(jnp.int32(0))  # halfway: no force, not clipped


def test_params_of_the_wrong_shape():
    env, params = rlcart.make("balance")
    _, state = env.reset(seeding.key(0), params)
    with pytest.raises(ValueError, match=r"params.pole_mass has shape \(3,\); expected \(\)"):
        jax.jit(env.step)(
            seeding.key(0), state, jnp.zeros(()), params.replace(pole_mass=jnp.ones(3))
        )
    venv, params = rlcart.make_vec("balance", 8)
    _, vstate = venv.reset(seeding.key(0), params)
    for bad in (jnp.ones(3), jnp.ones((8, 2))):
        shape = re.escape(str(bad.shape))
        with pytest.raises(
            ValueError, match=rf"pole_mass has shape {shape}; expected \(\) or \(8,\)"
        ):
            venv.step(seeding.key(0), vstate, jnp.zeros(8), params.replace(pole_mass=bad))
    with pytest.raises(ValueError, match=r"params.gravity has shape \(4,\)"):
        venv.reset(seeding.key(0), params.replace(gravity=jnp.ones(4)))


def test_a_diverged_state_ends_its_episode():
    """A step whose next state is not finite terminates, and the auto-reset replaces it
    with a fresh start (the reward of that step is left as computed)."""
    for name in ("swingup", "balance", "cartpole_v1"):
        env, params = rlcart.make(name)
        _, state = env.reset(seeding.key(0), params)
        state = state.replace(theta_dot=jnp.float32(jnp.inf))
        obs, next_state, _, terminated, _, info = env.step(
            seeding.key(1),
            state,
            jnp.zeros((), jnp.int32 if env.discrete else jnp.float32),
            params,
        )
        assert bool(terminated) and int(next_state.time) == 0, name
        assert bool(jnp.all(jnp.isfinite(obs))), name
        assert not bool(jnp.all(jnp.isfinite(info["final_obs"]))), name


def test_rollout_checks_its_policy_and_steps():
    venv, params = rlcart.make_vec("balance", 8)
    obs, state = venv.reset(seeding.key(0), params)
    wide = lambda o: jnp.zeros((o.shape[0], 2))
    with pytest.raises(ValueError, match=r"balance: action has shape \(8, 2\); expected \(8,\)"):
        venv.rollout(wide, obs, state, params, 4)
    with pytest.raises(ValueError, match=r"steps=0 is invalid; expected an integer >= 1"):
        venv.rollout(lambda o: jnp.zeros(o.shape[0]), obs, state, params, 0)
