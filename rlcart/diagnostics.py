"""Gradient diagnostics: which APG horizon can a policy's gradient survive?

For a deterministic policy and each horizon H: the norm of the mean policy gradient of the
H-step return, its signal-to-noise ratio across envs, and the norm of the closed-loop
state Jacobian d x_H / d x_0. With a policy that does not stabilise the pole these grow
like the linearised model's unstable eigenvalue, e^(lambda t); under a stabilising one
(LQR) they stay bounded.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from rlcart.params import EnvParams
from rlcart.physics import state_vector
from rlcart.vec import VecEnv


def _returns(
    venv: VecEnv, params: EnvParams, policy: Callable, policy_params, env_state, horizon: int
) -> jax.Array:
    """Per-env sum of rewards [N] over `horizon` steps with no reset."""

    def body(state, _):
        obs = jax.vmap(venv.env.observation)(state)
        nxt, reward, _, _ = venv.transition(state, policy(policy_params, obs), params)
        return nxt, reward

    _, rewards = jax.lax.scan(body, env_state, None, length=horizon)
    return rewards.sum(0)


def _final_state(venv, params, policy, policy_params, x0: jax.Array, template, horizon):
    """The state vector [4] after `horizon` closed-loop steps from x0 [4] (one env)."""
    state = template.replace(x=x0[0], x_dot=x0[1], theta=x0[2], theta_dot=x0[3])

    def body(s, _):
        obs = venv.env.observation(s)[None]
        action = policy(policy_params, obs)[0]
        nxt, _, _, _ = venv.env.transition(s, action, params)
        return nxt, None

    s, _ = jax.lax.scan(body, state, None, length=horizon)
    return state_vector(s)


def gradient_diagnostics(
    venv: VecEnv,
    params: EnvParams,
    policy: Callable,
    policy_params,
    key: jax.Array,
    horizons: Sequence[int] = (8, 16, 32, 64, 128, 256, 512),
) -> dict[int, dict[str, jax.Array]]:
    """{H: {"grad_norm", "snr", "jacobian_norm"}} from `venv.num_envs` reset starts.

    policy(policy_params, obs [N, obs_size]) -> actions for `venv`. grad_norm is
    |mean_i g_i| for the per-env return gradients g_i; snr is that over the root mean
    square deviation of the g_i; jacobian_norm is the mean spectral norm of d x_H / d x_0.
    """
    if not horizons or min(horizons) < 1:
        raise ValueError(f"horizons={tuple(horizons)!r} is invalid; expected integers >= 1")
    _, vstate = venv.reset(key, params)
    env_state = vstate.env
    x0 = state_vector(env_state)
    template = jax.tree.map(lambda leaf: leaf[0], env_state)
    out = {}
    for horizon in horizons:
        per_env = jax.jacrev(lambda p, h=horizon: _returns(venv, params, policy, p, env_state, h))(
            policy_params
        )
        flat = jnp.concatenate(
            [g.reshape(venv.num_envs, -1) for g in jax.tree.leaves(per_env)], axis=1
        )
        mean = flat.mean(0)
        noise = jnp.sqrt(jnp.mean(jnp.sum((flat - mean) ** 2, axis=1)))
        jac = jax.vmap(
            jax.jacfwd(
                lambda x, h=horizon: _final_state(
                    venv, params, policy, policy_params, x, template, h
                )
            )
        )(x0)
        out[horizon] = {
            "grad_norm": jnp.linalg.norm(mean),
            "snr": jnp.linalg.norm(mean) / (noise + 1e-30),
            "jacobian_norm": jnp.linalg.norm(jac, ord=2, axis=(1, 2)).mean(),
        }
    return out
