"""Gradient diagnostics: which APG horizon can a policy's gradient survive?

For a deterministic policy and each horizon H: the norm of the mean policy gradient of the
H-step return, its signal-to-noise ratio across envs, and the norm of the closed-loop
state Jacobian d x_H / d x_0. With a policy that does not stabilise the pole these grow
like the linearised model's unstable eigenvalue, e^(lambda t); under a stabilising one
(LQR) they stay bounded.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from rlcart.closed_loop import policy_rollout
from rlcart.linalg import unbatched
from rlcart.params import EnvParams
from rlcart.physics import state_vector
from rlcart.vec import VecEnv

# The largest singular value of one [n, n] matrix: an SVD, one matrix per call under vmap
# (rlcart.linalg: a batched SVD can hang jaxlib's CPU backend).
_spectral_norm = unbatched(lambda m: jnp.linalg.norm(m, ord=2))


def _returns(venv: VecEnv, params: EnvParams, policy: Callable, env_state, horizon: int):
    """Per-env sum of rewards [N] over `horizon` steps with no reset (terminations ignored:
    the diagnostics follow the dynamics, not the episode rules)."""
    _, trajectory = policy_rollout(venv, params, policy, env_state, horizon)
    return trajectory.reward.sum(0)


def _final_state(venv: VecEnv, params: EnvParams, policy: Callable, x0, template, horizon: int):
    """The state vector [4] after `horizon` closed-loop steps from x0 [4], as a batch of one
    env (`template`: an env state [1] whose physical fields are replaced)."""
    state = template.replace(x=x0[:1], x_dot=x0[1:2], theta=x0[2:3], theta_dot=x0[3:4])
    final, _ = policy_rollout(VecEnv(venv.env, 1), params, policy, state, horizon)
    return state_vector(final)[0]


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
    template = jax.tree.map(lambda leaf: leaf[:1], env_state)
    act = functools.partial(policy, policy_params)
    out = {}
    for horizon in horizons:
        per_env = jax.jacrev(
            lambda p, h=horizon: _returns(venv, params, functools.partial(policy, p), env_state, h)
        )(policy_params)
        flat = jnp.concatenate(
            [g.reshape(venv.num_envs, -1) for g in jax.tree.leaves(per_env)], axis=1
        )
        mean = flat.mean(0)
        noise = jnp.sqrt(jnp.mean(jnp.sum((flat - mean) ** 2, axis=1)))
        jac = jax.vmap(
            jax.jacfwd(lambda x, h=horizon: _final_state(venv, params, act, x, template, h))
        )(x0)
        out[horizon] = {
            "grad_norm": jnp.linalg.norm(mean),
            "snr": jnp.linalg.norm(mean) / (noise + 1e-30),
            "jacobian_norm": jax.vmap(_spectral_norm)(jac).mean(),
        }
    return out
