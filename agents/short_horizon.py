"""What the short-horizon actor-critics (SHAC, SAPO) share: one window's return,
differentiable through the simulator and the critic's bootstrap values, the window's data
for the critic, its TD(lambda) targets and the critic's regression to them.

A window rolls `horizon` steps on from where the last one ended. Each env's return restarts
at its episode's end: sum_k gamma^k (r_k + temperature * entropy_k), plus gamma^K times the
value after the last step (0 after a termination, V(final_obs) after a truncation, V(s_T) at
the window's end). SHAC has no entropy term (temperature 0); SAPO's is its policy's.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

import rlcart
from agents.parts import ObsNorm


class Window(struct.PyTreeNode):
    """One window's data for the critic; each field [T, N] (obs [T, N, obs_size])."""

    obs: jax.Array  # the observation each step acted on (normalised)
    reward: jax.Array
    done: jax.Array  # the episode ended at this step (terminated or truncated)
    next_value: jax.Array  # target value after the step: 0 if terminated, V(final_obs) if truncated


def td_lambda_targets(window: Window, gamma: float, lam: float) -> jax.Array:
    """TD(lambda) targets [T, N]: G_t = r_t + gamma ((1 - lam) v_t + lam G_{t+1}), with
    v_t = `next_value` (the value after step t), and G_t = r_t + gamma v_t where the episode
    ended at t or the window ends."""

    def backward(g_next, xs):
        reward, done, value = xs
        g = reward + gamma * jnp.where(done, value, (1.0 - lam) * value + lam * g_next)
        return g, g

    last = window.reward[-1] + gamma * window.next_value[-1]
    xs = (window.reward[:-1], window.done[:-1], window.next_value[:-1])
    _, targets = jax.lax.scan(backward, last, xs, reverse=True)
    return jnp.concatenate([targets, last[None]], axis=0)


def window_return(
    policy: Callable,
    values: Callable,
    venv: rlcart.VecEnv,
    env_params,
    horizon: int,
    gamma,
    temperature,
    obs_norm: ObsNorm,
    carry,
    key: jax.Array,
):
    """(total [N], (carry, window, raw_obs [T, N, obs_size], entropy [T, N])): each env's
    sum over the window of its episodes' returns (see the module's docstring).

    policy(obs [N, obs_size], key) -> (action [N, 1], entropy [N]): the action to step
    with and the step's entropy term (zeros for none). values(obs) -> (bootstrap [N],
    next_value [N]): the value the return bootstraps from, and the one the critic's targets
    take (`Window.next_value`). carry: (env_state, obs, stats), returned as the window left
    it."""
    env_state, obs, stats = carry

    def env_step(carry, t):
        env_state, obs, stats, discount, total = carry
        key_act, key_env = jax.random.split(jax.random.fold_in(key, t))
        action, entropy = policy(obs, key_act)
        next_obs, env_state, reward, term, trunc, info = venv.step(
            key_env, env_state, action, env_params
        )
        done = term | trunc
        # After a truncation the env has reset: info["final_obs"] is the state it cut.
        after = jnp.where(trunc[:, None], info["final_obs"], next_obs)
        bootstrap_value, next_value = (jnp.where(term, 0.0, v) for v in values(after))
        bootstrap = done | (t == horizon - 1)
        step = reward + temperature * entropy + jnp.where(bootstrap, gamma * bootstrap_value, 0.0)
        total = total + discount * step
        discount = jnp.where(done, 1.0, discount * gamma)
        stats = stats.record(reward, done)
        data = Window(obs_norm.apply(obs), reward, done, next_value)
        return (env_state, next_obs, stats, discount, total), (data, obs, entropy)

    ones = jnp.ones(obs.shape[0], obs.dtype)
    start = (env_state, obs, stats, ones, jnp.zeros_like(ones))
    (env_state, obs, stats, _, total), (window, raw_obs, entropy) = jax.lax.scan(
        env_step, start, jnp.arange(horizon)
    )
    return total, ((env_state, obs, stats), window, raw_obs, entropy)


def step_sizes(config, num_updates: int):
    """(actor, critic) step sizes of a short-horizon actor-critic's config: with
    `anneal_lr`, each falls linearly to 0 over the run (the actor once per update, the
    critic once per minibatch step: critic_iterations * num_minibatches per update), else
    the constants."""
    if not config.anneal_lr:
        return config.actor_learning_rate, config.critic_learning_rate
    critic_steps = num_updates * config.critic_iterations * config.num_minibatches
    return (
        optax.linear_schedule(config.actor_learning_rate, 0.0, num_updates),
        optax.linear_schedule(config.critic_learning_rate, 0.0, critic_steps),
    )


def critic_fit(apply: Callable, optimizer, iterations: int, num_minibatches: int):
    """fit(critic, opt_state, obs [B, obs_size], targets [B], key) -> (critic, opt_state,
    loss of the last pass's minibatches [num_minibatches], mean gradient norm): `iterations`
    passes over the batch in `num_minibatches` shuffled minibatches, each one step of
    `optimizer` on the mean squared error of apply(critic, obs) [B] to the targets."""

    def loss(critic, obs, targets):
        return jnp.mean((apply(critic, obs) - targets) ** 2)

    def step(carry, minibatch):
        critic, opt_state = carry
        value, grads = jax.value_and_grad(loss)(critic, *minibatch)
        updates, opt_state = optimizer.update(grads, opt_state, critic)
        return (optax.apply_updates(critic, updates), opt_state), (value, optax.tree.norm(grads))

    def fit(critic, opt_state, obs, targets, key):
        batch_size = targets.shape[0]

        def one_pass(carry, key):
            order = jax.random.permutation(key, batch_size)
            split = lambda x: x[order].reshape((num_minibatches, -1) + x.shape[1:])
            return jax.lax.scan(step, carry, (split(obs), split(targets)))

        (critic, opt_state), (losses, norms) = jax.lax.scan(
            one_pass, (critic, opt_state), jax.random.split(key, iterations)
        )
        return critic, opt_state, losses[-1], norms.mean()

    return fit
