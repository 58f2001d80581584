"""Gradient diagnostics: which APG horizon can a policy's gradient survive?

For a deterministic policy and each horizon H: the norm of the mean policy gradient of the
H-step return, its signal-to-noise ratio across envs, and the norm of the closed-loop
state Jacobian d x_H / d x_0. With a policy that does not stabilise the pole these grow
like the linearised model's unstable eigenvalue, e^(lambda t); under a stabilising one
(LQR) they stay bounded. `studies/gradient_horizons.py` measures them on the single and the
double pendulum.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from rlcart.closed_loop import policy_rollout
from rlcart.linalg import unbatched
from rlcart.vec import VecEnv, params_axes

# The largest singular value of one [n, n] matrix: an SVD, one matrix per call under vmap
# (rlcart.linalg: a batched SVD can hang jaxlib's CPU backend).
_spectral_norm = unbatched(lambda m: jnp.linalg.norm(m, ord=2))


def _returns(venv: VecEnv, params, policy: Callable, state, horizons: Sequence[int]):
    """[len(horizons)]: one env's sum of rewards over the first H steps, for each H, of one
    rollout of max(horizons) steps from its env state `state` (unbatched) with no reset
    (terminations ignored: the diagnostics follow the dynamics, not the episode rules)."""
    batch = jax.tree.map(lambda leaf: leaf[None], state)
    _, trajectory = policy_rollout(VecEnv(venv.env, 1), params, policy, batch, max(horizons))
    return jnp.cumsum(trajectory.reward[:, 0])[jnp.asarray(horizons) - 1]


def _states(venv: VecEnv, params, policy: Callable, x0, horizons: Sequence[int]):
    """[len(horizons), n]: the state vector after H closed-loop steps from the state vector
    x0 [n], for each H, as a batch of one env of `venv`'s system."""
    system = venv.env.system
    state = system.state_cls.from_physics(system.from_vector(x0[None]))
    _, trajectory = policy_rollout(VecEnv(venv.env, 1), params, policy, state, max(horizons))
    return system.vector(trajectory.state)[jnp.asarray(horizons) - 1, 0]


def gradient_diagnostics(
    venv: VecEnv,
    params,
    policy: Callable,
    policy_params,
    key: jax.Array,
    horizons: Sequence[int] = (8, 16, 32, 64, 128, 256, 512),
) -> dict[int, dict[str, jax.Array]]:
    """{H: {"grad_norm", "snr", "jacobian_norm"}} from `venv.num_envs` reset starts, for
    any system's env (`params` its parameters; the Jacobian is of its state vector,
    `System.vector`).

    policy(policy_params, obs [N, obs_size]) -> actions for `venv`. grad_norm is
    |mean_i g_i| for the per-env return gradients g_i; snr is that over the root mean
    square deviation of the g_i; jacobian_norm is the mean spectral norm of d x_H / d x_0.
    """
    if not horizons or min(horizons) < 1:
        raise ValueError(f"horizons={tuple(horizons)!r} is invalid; expected integers >= 1")
    _, vstate = venv.reset(key, params)
    env_state = vstate.env
    x0 = venv.env.system.vector(env_state)
    act = functools.partial(policy, policy_params)
    # Env by env (each env's return depends on its own start only), and one rollout of the
    # longest horizon serves every horizon: one program to compile.
    axes = params_axes(params)

    def env_gradient(state, env_params):
        return jax.jacrev(
            lambda p: _returns(venv, env_params, functools.partial(policy, p), state, horizons)
        )(policy_params)

    per_env = jax.vmap(env_gradient, in_axes=(0, axes))(env_state, params)
    count, n = len(horizons), venv.num_envs
    flat = jnp.concatenate([g.reshape(n, count, -1) for g in jax.tree.leaves(per_env)], axis=2)
    flat = jnp.swapaxes(flat, 0, 1)  # [horizons, envs, parameters]
    mean = flat.mean(1)
    noise = jnp.sqrt(jnp.mean(jnp.sum((flat - mean[:, None]) ** 2, axis=2), axis=1))
    jac = jax.vmap(
        lambda x, env_params: jax.jacfwd(lambda x: _states(venv, env_params, act, x, horizons))(x),
        in_axes=(0, axes),
    )(x0, params)
    size = jac.shape[-1]
    norms = jax.vmap(_spectral_norm)(jac.reshape(-1, size, size)).reshape(n, count).mean(0)
    grad_norm = jnp.linalg.norm(mean, axis=1)
    out = {}
    for i, horizon in enumerate(horizons):
        out[horizon] = {
            "grad_norm": grad_norm[i],
            "snr": grad_norm[i] / (noise[i] + 1e-30),
            "jacobian_norm": norms[i],
        }
    return out
