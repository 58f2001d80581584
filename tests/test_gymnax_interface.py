"""gymnax's interface on rlcart's envs: `default_params`, `action_space(params)`,
`observation_space(params)` (gymnax-style spaces) and a PureJaxRL-style loop written
against gymnax's documented calls, with no gymnax installed; and gymnax's own wrappers in
the anchors' environment, where gymnax is."""

import json
import subprocess
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding

import rlcart
from rlcart.spaces import _classes

Discrete, Box = _classes()  # gymnax's own where it is installed (the bench extra)


@pytest.mark.parametrize(
    "name", ["cartpole_v1", "balance", "swingup", "inverted_double_pendulum_v5"]
)
def test_spaces_and_default_params(name):
    env, params = rlcart.make(name)
    assert env.default_params == env.task.default_params
    space = env.action_space(env.default_params)
    if env.discrete:
        assert isinstance(space, Discrete) and space.n == 2 and space.shape == ()
    else:
        assert isinstance(space, Box) and space.shape == (1,)
        np.testing.assert_array_equal([space.low, space.high], [-1.0, 1.0])
    actions = jax.vmap(space.sample)(jax.random.split(seeding.key(0), 256))
    assert bool(jax.vmap(space.contains)(actions).all())
    if env.discrete:
        assert set(np.unique(actions).tolist()) == {0, 1}
        assert not bool(space.contains(2)) and not bool(space.contains(-1))
    else:
        assert not bool(space.contains(jnp.array([1.5])))
    obs_space = env.observation_space(params)
    assert obs_space.shape == (env.obs_size,)
    obs, _ = env.reset(seeding.key(1), params)
    assert bool(obs_space.contains(obs))


def test_a_purejaxrl_style_loop_runs_unchanged():
    """The calls PureJaxRL's ppo.py makes: the action count and observation shape from the
    spaces, `jax.vmap(env.reset, in_axes=(0, None))`, `jax.vmap(env.step, in_axes=(0, 0, 0,
    None))` with gymnax 1.0's six values, inside one jitted `lax.scan`; returns logged as
    its LogWrapper does."""
    env, env_params = rlcart.make("cartpole_v1")
    num_envs, steps = 4, 200
    n_actions = env.action_space(env_params).n
    assert env.observation_space(env_params).shape == (4,)

    @jax.jit
    def rollout(key):
        key, sub = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(
            jax.random.split(sub, num_envs), env_params
        )

        def body(carry, _):
            key, obs, state, ret = carry
            key, k_act, k_step = jax.random.split(key, 3)
            action = jax.random.randint(k_act, (num_envs,), 0, n_actions)
            obs, state, reward, term, trunc, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_step, num_envs), state, action, env_params
            )
            done = term | trunc
            ret = ret + reward
            return (key, obs, state, jnp.where(done, 0.0, ret)), (done, ret)

        carry = (key, obs, state, jnp.zeros(num_envs))
        return jax.lax.scan(body, carry, None, length=steps)[1]

    done, ret = rollout(seeding.key(0))
    finished = np.asarray(ret)[np.asarray(done)]
    assert len(finished) > 20  # random actions: episodes of about 20 steps
    assert 8 <= finished.mean() <= 40


ANCHORS_PYTHON = Path(__file__).resolve().parents[1] / ".venv-anchors" / "bin" / "python"


def test_gymnax_own_wrappers_run_rlcart_envs_unchanged():
    """In the anchors' environment (gymnax 1.1.0; `make test` builds it): PureJaxRL's
    wrapping LogWrapper(FlattenObservationWrapper(env)) vmapped in a jitted scan, with
    params left to the env's defaults, and gymnax's Gymnasium bridge GymnaxToGymWrapper,
    on rlcart's cartpole_v1 (discrete) and balance (continuous)."""
    assert ANCHORS_PYTHON.exists(), (
        f"{ANCHORS_PYTHON} is missing: `make test` builds it (the anchors' environment)"
    )
    script = Path(__file__).with_name("gymnax_wrappers_check.py")
    result = subprocess.run(
        [str(ANCHORS_PYTHON), str(script)], capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["cartpole_v1_space"] == "gymnax.environments.spaces.Discrete"
    assert out["balance_space"] == "gymnax.environments.spaces.Box"
    # Random actions on CartPole-v1: episodes of about 22 steps, logged by LogWrapper.
    assert out["cartpole_v1_episodes"] > 50 and 10 < out["cartpole_v1_mean_return"] < 40
    assert out["balance_episodes"] > 5
    assert out["cartpole_v1_gym_obs_shape"] == [4] and out["cartpole_v1_gym_return"] >= 8
