"""Run by tests/test_gymnax_interface.py in the anchors' environment (.venv-anchors, gymnax
1.1.0, which the project's environment does not hold), with the repository on sys.path:
rlcart's envs under gymnax's own wrappers, unchanged. Prints one JSON line."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import seeding  # noqa: E402
from gymnax.environments import spaces  # noqa: E402
from gymnax.wrappers import (  # noqa: E402
    FlattenObservationWrapper,
    GymnaxToGymWrapper,
    LogWrapper,
)

import rlcart  # noqa: E402

out = {}
NUM_ENVS, STEPS = 8, 300
for name in ("cartpole_v1", "balance"):
    env, params = rlcart.make(name)
    space = env.action_space(params)
    out[f"{name}_space"] = type(space).__module__ + "." + type(space).__name__
    assert isinstance(space, spaces.Discrete | spaces.Box)
    assert isinstance(env.observation_space(params), spaces.Box)
    # PureJaxRL's wrapping: LogWrapper(FlattenObservationWrapper(env)), vmapped over envs,
    # params left to the env's defaults as its ppo.py passes them.
    wrapped = LogWrapper(FlattenObservationWrapper(env))

    @jax.jit
    def rollout(key, wrapped=wrapped, space=space):
        keys = jax.random.split(key, NUM_ENVS)
        obs, state = jax.vmap(wrapped.reset, in_axes=(0, None))(keys, None)

        def body(carry, _):
            key, obs, state = carry
            key, k_act, k_step = jax.random.split(key, 3)
            action = jax.vmap(space.sample)(jax.random.split(k_act, NUM_ENVS))
            obs, state, reward, term, trunc, info = jax.vmap(wrapped.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_step, NUM_ENVS), state, action, None
            )
            return (key, obs, state), (info["returned_episode"], info["returned_episode_returns"])

        return jax.lax.scan(body, (key, obs, state), None, length=STEPS)[1]

    ended, returns = jax.device_get(rollout(seeding.key(0)))
    finished = np.asarray(returns)[np.asarray(ended)]
    out[f"{name}_episodes"] = int(finished.size)
    out[f"{name}_mean_return"] = float(finished.mean())
    # gymnax's Gymnasium bridge: a gymnasium.Env over the rlcart env.
    gym_env = GymnaxToGymWrapper(env, params, seed=seeding.seed(0))
    obs, _ = gym_env.reset(seed=seeding.seed(0))
    total = 0.0
    for _ in range(50):
        obs, reward, term, trunc, _ = gym_env.step(gym_env.action_space.sample())
        total += float(reward)
        if term or trunc:
            break
    out[f"{name}_gym_obs_shape"] = list(np.shape(obs))
    out[f"{name}_gym_return"] = total
out["jnp"] = float(jnp.ones(()))
print(json.dumps(out))
