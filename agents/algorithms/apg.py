"""Analytic policy gradient: backpropagate the return of a rollout through the simulator.

Each update rolls `horizon` steps on from where the last window ended (Brax APG / SHAC
practice); the carried env state enters the next window as data, so no gradient crosses
windows. Inside a window, termination auto-resets an env with a `jnp.where`, so no
gradient crosses a reset and rewards after it belong to the next episode. `horizon =
max_steps` with `carry_state = False` gives a full episode from fresh starts.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax

import rlcart
from agents.base import Agent, register_agent
from agents.hparams import hp
from agents.networks import MLP
from agents.parts import (
    EpisodeStats,
    ObsNorm,
    TrainState,
    desynchronise_clocks,
    learning_rate,
    make_optimizer,
    require_continuous,
    skipped_updates,
)


@dataclasses.dataclass(frozen=True)
class APGConfig:
    """APG hyperparameters. The float fields are data (`agents.hparams`): a run that
    changes only them reuses the compiled programs."""

    horizon: int = hp(100, ge=1)  # steps per window (one update)
    learning_rate: float = hp(1e-2, gt=0)  # Adam's initial step size
    lr_decay: float = hp(1.0, gt=0, le=1)  # step size multiplier per update (Brax: 0.997)
    b1: float = hp(0.7, ge=0, lt=1)  # Adam's first-moment decay (Brax APG's)
    b2: float = hp(0.95, ge=0, lt=1)  # Adam's second-moment decay (Brax APG's)
    max_grad_norm: float = hp(1.0, gt=0)  # global-norm clip of the policy gradient
    discount: float = hp(1.0, gt=0, le=1)  # per-step discount of rewards inside a window
    hidden: tuple[int, ...] = hp((32, 32), ge=1, nonempty=True)  # policy MLP widths
    action_noise: float = hp(0.0, ge=0)  # std of Gaussian exploration noise before the tanh
    carry_state: bool = True  # continue from the last window (False: fresh starts)
    normalize_obs: bool = True  # standardise policy inputs with running statistics


def make_actor(config: APGConfig):
    """(network, act): a deterministic tanh-MLP policy on standardised observations,
    act((params, obs_norm), obs [N, obs_size], key, deterministic) -> action [N, 1] in
    [-1, 1], with optional Gaussian exploration noise before the tanh."""
    network = MLP(config.hidden, 1)

    def act(policy_params, obs, key, deterministic):
        params, obs_norm = policy_params
        # The normalisation is differentiable in obs: the gradient still reaches the state.
        u = network.apply(params, obs_norm.apply(obs))
        if not deterministic:  # the draw only where the scale, a runtime value, is > 0
            noise = config.action_noise
            u = jax.lax.cond(
                noise > 0, lambda u: u + noise * jax.random.normal(key, u.shape), lambda u: u, u
            )
        return jnp.tanh(u)

    return network, act


def window_loss(
    act,
    venv: rlcart.VecEnv,
    env_params,
    config: APGConfig,
    params,
    env_state: rlcart.VecState,
    obs,
    stats: EpisodeStats,
    key,
):
    """Minus the mean over envs of one window's discounted return, and the carried
    (env_state, obs, stats) as aux. Differentiable in `params` through the simulator.

    obs: [N, obs_size]; the window is `config.horizon` steps of `venv.step`.
    """

    def env_step(carry, t):
        env_state, obs, stats = carry
        key_act = jax.random.fold_in(key, t)
        action = act(params, obs, key_act, False)
        # No stop_gradient: APG needs d reward / d action and d next state / d action.
        obs, env_state, reward, term, trunc, _ = venv.step(key_act, env_state, action, env_params)
        stats = stats.record(reward, term | trunc)
        return (env_state, obs, stats), (reward * config.discount**t, obs)

    (env_state, obs, stats), (rewards, seen) = jax.lax.scan(
        env_step, (env_state, obs, stats), jnp.arange(config.horizon)
    )
    return -rewards.sum(0).mean(), (env_state, obs, stats, seen)


@register_agent("apg", APGConfig)
def make_apg(config: APGConfig, venv: rlcart.VecEnv, env_params, total_steps: int) -> Agent:
    """APG for a continuous-action task (`balance`, `swingup`)."""
    del total_steps  # the step size decays per update (lr_decay), not over a fixed run
    require_continuous("apg", venv)
    network, act = make_actor(config)
    # learning_rate * lr_decay**count, optax.exponential_decay's schedule with one transition
    # per update, written out: optax's asks `decay_rate == 0` in Python, which a runtime
    # value cannot answer.
    schedule = lambda count: (
        config.learning_rate * jnp.power(config.lr_decay, jnp.asarray(count, jnp.float32))
    )
    optimizer = make_optimizer(schedule, config.max_grad_norm, config.b1, config.b2)

    def init(key):
        key_net, key_env, key_clock, key = jax.random.split(key, 4)
        obs, env_state = venv.reset(key_env, env_params)
        env_state = desynchronise_clocks(key_clock, env_state, env_params.max_steps)
        params = network.init(key_net, obs[:1])
        stats = EpisodeStats.zeros(venv.num_envs)
        obs_norm = ObsNorm.identity(obs.shape[-1])
        if config.normalize_obs:
            obs_norm = obs_norm.updated(obs)
        return TrainState(params, obs_norm, optimizer.init(params), env_state, obs, stats, key)

    def update(state: TrainState):
        key, key_window, key_fresh = jax.random.split(state.key, 3)
        if not config.carry_state:
            obs, env_state = venv.reset(key_fresh, env_params)
            state = state.replace(env_state=env_state, obs=obs)

        def loss(params):
            return window_loss(
                act,
                venv,
                env_params,
                config,
                (params, state.obs_norm),
                state.env_state,
                state.obs,
                state.stats,
                key_window,
            )

        (loss_value, (env_state, obs, stats, seen)), grads = jax.value_and_grad(loss, has_aux=True)(
            state.params
        )
        obs_norm = state.obs_norm
        if config.normalize_obs:  # the statistics are data for the next window, not learned
            obs_norm = obs_norm.updated(seen.reshape(-1, seen.shape[-1]))
        updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        stats, episode_metrics = stats.summary()
        metrics = {
            # APG's loss is minus the window's mean return: its own tag, not loss/policy
            # (PPO's surrogate), so that a tag means one thing whatever the agent.
            "loss/apg_window": loss_value,
            "loss/total": loss_value,
            "train/learning_rate": learning_rate(schedule, state.opt_state),
            "train/grad_norm": optax.tree.norm(grads),
            "train/params_norm": optax.tree.norm(params),
            "train/skipped_updates": skipped_updates(opt_state),
            **{f"train/{k}": v for k, v in episode_metrics.items()},
        }
        new = TrainState(params, obs_norm, opt_state, env_state, obs, stats, key)
        return new, metrics

    return Agent(
        init=init,
        update=update,
        act=act,
        policy_params=lambda state: (state.params, state.obs_norm),
        steps_per_update=venv.num_envs * config.horizon,
    )
