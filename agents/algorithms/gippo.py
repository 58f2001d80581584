"""GI-PPO (gradient-informed PPO; Son et al., "Gradient Informed Proximal Policy
Optimization", NeurIPS 2023): PPO whose update first moves the policy along the simulator's
gradient of the advantage with respect to each action, by a step alpha it shrinks where
that gradient proves unreliable, so it falls back towards PPO where gradients are noise.

Each update rolls a window of `horizon` steps on from where the last one ended (as SHAC
does), differentiable through the simulator. The policy is a Gaussian over the pre-tanh
action u = mean(s) + std(s) eps (state-dependent std), the env steps with tanh(u), and the
target critic values every state. From the window:

1. The advantages A_t (GAE) and their gradients dA_t/du_t: the derivative through the
   dynamics, the later rewards, the later actions of the policy (its noise held) and the
   target critic's values, inside the step's episode and window. One backward pass gives
   them all: the gradient of sum_k w_k delta_k with respect to perturbations of the actions
   is w_t dA_t/du_t, where w_k = (gamma lambda)^(k - start of k's episode).
2. The alpha-policy: the policy is fitted (`fit_steps` Adam steps, full batch) so that its
   reparameterised sample with the window's noise reaches u_t + alpha dA_t/du_t, each
   step clipped to +- `max_shift` (rlcart's trust region: without it, a spike of the
   gradient's size can send a swing-up seed off the track). A fit whose loss did not fall
   is undone.
3. alpha for the next update (`alpha_factor` up or down, at most `max_alpha`): down when the
   fit did not keep the policy's std ratio (the paper's det(I + alpha d2A/du2) estimate,
   std_new / std_old) within 1 +- `alpha_interval` at every state, when more than
   `max_oorr` of the ratios new / old policy fall outside PPO's clip range, or when the
   fitted policy's estimated gain sum A_t (ratio - 1) is negative and unusual against its
   running statistics; unchanged by the first test where the fit was undone; up
   otherwise.
4. The critic regresses to A_t + V(s_t) (agents.short_horizon.critic_fit); the target critic
   follows by Polyak averaging.
5. PPO from the fitted policy on the window's actions, the ratio taken against the mixture
   of the rollout's and the fitted policy's densities (or the fitted one's alone where the
   two differ by more than e^4 in a minibatch).

Evaluation acts with tanh(mean).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import optax
from flax import struct

import rlcart
from agents.base import Agent, register_agent
from agents.hparams import hp
from agents.networks import MLP, action_distribution
from agents.parts import (
    ACTION_SIZE,
    EpisodeStats,
    ObsNorm,
    check_log_std_bounds,
    check_minibatches,
    clipped_surrogate,
    desynchronise_clocks,
    learning_rate,
    make_optimizer,
    require_continuous,
    skipped_updates,
)
from agents.short_horizon import critic_fit

# A minibatch whose rollout and fitted log-densities differ by more than this anywhere
# takes its ratio against the fitted policy alone (the paper's fallback).
MIXTURE_GAP = 4.0


@dataclasses.dataclass(frozen=True)
class GIPPOConfig:
    """GI-PPO hyperparameters; defaults are the paper's for DiffRL's cart-pole swing-up."""

    horizon: int = hp(32, ge=1)  # steps per window (one update)
    gamma: float = hp(0.99, gt=0, le=1)  # discount
    gae_lambda: float = hp(0.95, ge=0, le=1)  # GAE's lambda
    learning_rate: float = hp(3e-4, gt=0)  # PPO's Adam step size
    fit_learning_rate: float = hp(1e-2, gt=0)  # the alpha-policy fit's Adam step size
    critic_learning_rate: float = hp(1e-3, gt=0)  # critic's initial Adam step size
    anneal_lr: bool = True  # the critic's step size falls linearly to 0 over the run
    b1: float = hp(0.7, ge=0, lt=1)  # Adam's first-moment decay (fit and critic)
    b2: float = hp(0.95, ge=0, lt=1)  # Adam's second-moment decay (fit and critic)
    max_grad_norm: float = hp(1.0, gt=0)  # global-norm clip (every optimiser)
    fit_steps: int = hp(16, ge=1)  # Adam steps of the alpha-policy fit per update
    init_alpha: float = hp(0.5, gt=0)  # alpha of the first update
    max_alpha: float = hp(1.0, gt=0)  # alpha's ceiling
    alpha_factor: float = hp(1.02, gt=1)  # alpha is multiplied or divided by this
    alpha_interval: float = hp(0.4, gt=0, lt=1)  # std ratios kept within 1 +- this
    max_oorr: float = hp(0.75, gt=0, le=1)  # largest fraction of ratios outside the clip
    # Each action's alpha-step alpha dA/du is clipped to +- this (pre-tanh units): a trust
    # region for the gradient's first-order step, which a chaotic window's gradient leaves
    max_shift: float = hp(0.5, gt=0)
    update_epochs: int = hp(5, ge=1)  # PPO's passes over each window
    num_minibatches: int = hp(1, ge=1)  # PPO's minibatches per pass
    clip_eps: float = hp(0.2, gt=0)  # PPO's clip range
    critic_iterations: int = hp(16, ge=1)  # critic passes over each window's data
    critic_minibatches: int = hp(4, ge=1)  # critic minibatches per pass
    target_keep: float = hp(0.2, ge=0, lt=1)  # target <- keep target + (1 - keep) critic
    # Rewards are multiplied by this for learning only: alpha's step is in the advantage's
    # units (the paper's tasks' rewards are of order 1 per step)
    reward_scale: float = hp(1.0, gt=0)
    # The policy's log-std (pre-tanh) is clipped to these bounds: a std far above 1 only
    # saturates the tanh, where the actions' gradients vanish
    min_log_std: float = -5.0
    max_log_std: float = 0.5
    hidden: tuple[int, ...] = hp((64, 64), ge=1, nonempty=True)  # actor and critic widths
    activation: str = hp("elu", choices=("elu", "silu", "tanh", "relu"))  # hidden activation
    layer_norm: bool = True  # normalise each hidden layer before its activation
    normalize_obs: bool = True  # standardise actor and critic inputs (running statistics)

    def validate(self, where: str) -> None:
        check_log_std_bounds(self, where)


@struct.dataclass
class GIPPOState:
    """What GI-PPO carries from update to update."""

    actor: dict  # MLP params: [..., 2] outputs, the mean and the log-std (pre-tanh)
    critic: dict
    target: dict  # the target critic (Polyak average of `critic`)
    alpha: jax.Array  # [] the alpha-policy's step
    gain_stats: jax.Array  # [3] running mean, variance and count of the fitted gain
    obs_norm: ObsNorm
    actor_opt: optax.OptState  # PPO's
    fit_opt: optax.OptState
    critic_opt: optax.OptState
    env_state: rlcart.VecState
    obs: jax.Array
    stats: EpisodeStats
    key: jax.Array


class Batch(struct.PyTreeNode):
    """One window's samples, flattened to [B] (obs [B, obs_size], actions and noise [B, 1])."""

    obs: jax.Array  # normalised
    action: jax.Array  # u, pre-tanh
    noise: jax.Array  # eps of u = mean + std eps
    log_prob: jax.Array  # of u under the rollout's policy
    advantage: jax.Array
    action_grad: jax.Array  # dA/du


def make_networks(config: GIPPOConfig):
    """(actor network, critic network, heads, act): heads(actor, obs (normalised)) ->
    (mean, log_std) [..., 1]; act((actor, obs_norm), obs, key, deterministic) -> [N, 1]."""
    kinds = dict(activation=config.activation, layer_norm=config.layer_norm)
    actor_net = MLP(config.hidden, 2 * ACTION_SIZE, out_scale=0.01, **kinds)
    critic_net = MLP(config.hidden, 1, **kinds)

    def heads(actor, normed):
        out = actor_net.apply(actor, normed)
        log_std = jnp.clip(out[..., ACTION_SIZE:], config.min_log_std, config.max_log_std)
        return out[..., :ACTION_SIZE], log_std

    def act(policy_params, obs, key, deterministic):
        actor, obs_norm = policy_params
        mean, log_std = heads(actor, obs_norm.apply(obs))
        if deterministic:
            return jnp.tanh(mean)
        return jnp.tanh(mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype))

    return actor_net, critic_net, heads, act


def rollout(networks, venv, env_params, config: GIPPOConfig, state: GIPPOState, noise, shift):
    """(sum_k w_k delta_k, (carry, per-step outputs)) of one window from state.env_state with
    the policy's noise [T, N, 1] and `shift` [T, N, 1] added to its actions u_t: the
    objective whose gradient in `shift` is w_t dA_t/du_t. The outputs, each [T, N, ...]:
    delta, w, done, normalised obs, u, mean, log_std, raw obs."""
    _, critic_net, heads, _ = networks
    obs_norm = state.obs_norm
    gl = config.gamma * config.gae_lambda
    value = lambda obs: critic_net.apply(state.target, obs_norm.apply(obs))[..., 0]

    def env_step(carry, xs):
        env_state, obs, stats, weight = carry
        eps, du = xs
        normed = obs_norm.apply(obs)
        mean, log_std = heads(state.actor, normed)
        u = mean + jnp.exp(log_std) * eps + du
        next_obs, env_state, reward, term, trunc, info = venv.step(
            state.key, env_state, jnp.tanh(u), env_params
        )
        done = term | trunc
        after = jnp.where(trunc[:, None], info["final_obs"], next_obs)
        scaled = reward * config.reward_scale
        delta = scaled + config.gamma * jnp.where(term, 0.0, value(after)) - value(obs)
        stats = stats.record(reward, done)
        out = (delta, weight, done, normed, u, mean, log_std, obs)
        return (env_state, next_obs, stats, jnp.where(done, 1.0, weight * gl)), out

    ones = jnp.ones(state.obs.shape[0], state.obs.dtype)
    carry = (state.env_state, state.obs, state.stats, ones)
    carry, out = jax.lax.scan(env_step, carry, (noise, shift))
    delta, weight = out[0], out[1]
    return jnp.sum(weight * delta), (carry, out)


def gae(delta: jax.Array, done: jax.Array, gl) -> jax.Array:
    """Advantages [T, N]: A_t = delta_t + gamma lambda A_{t+1}, the sum restarting at each
    episode's end and at the window's."""

    def backward(advantage, xs):
        delta_t, done_t = xs
        advantage = delta_t + gl * jnp.where(done_t, 0.0, advantage)
        return advantage, advantage

    start = jnp.zeros(delta.shape[1:], delta.dtype)
    return jax.lax.scan(backward, start, (delta, done), reverse=True)[1]


def window_advantages(networks, venv, env_params, config: GIPPOConfig, state: GIPPOState):
    """(Batch, critic targets [B], (env_state, obs, stats), raw observations [T, N, ...]):
    one window from state.env_state, its GAE advantages and their gradients dA_t/du_t
    through the simulator (see the module's docstring)."""
    _, critic_net, _, _ = networks
    num_envs = state.obs.shape[0]
    noise = jax.random.normal(state.key, (config.horizon, num_envs, ACTION_SIZE), state.obs.dtype)
    objective = lambda shift: rollout(networks, venv, env_params, config, state, noise, shift)
    grad, (carry, out) = jax.grad(objective, has_aux=True)(jnp.zeros_like(noise))
    delta, weight, done, normed, u, mean, log_std, raw_obs = out
    advantage = gae(delta, done, config.gamma * config.gae_lambda)
    values = critic_net.apply(state.target, normed)[..., 0]
    log_prob = action_distribution(mean, log_std, 0).log_prob(u)
    flat = lambda x: x.reshape((-1,) + x.shape[2:])
    batch = Batch(
        obs=flat(normed),
        action=flat(u),
        noise=flat(noise),
        log_prob=flat(log_prob),
        advantage=flat(advantage),
        action_grad=flat(grad / weight[..., None]),
    )
    return batch, flat(advantage + values), carry[:3], raw_obs


@register_agent("gippo", GIPPOConfig)
def make_gippo(config: GIPPOConfig, venv: rlcart.VecEnv, env_params, total_steps: int) -> Agent:
    """GI-PPO for a continuous-action task."""
    require_continuous("gippo", venv)
    num_envs = venv.num_envs
    batch_size = check_minibatches(num_envs, "horizon", config.horizon, config.num_minibatches)
    check_minibatches(num_envs, "horizon", config.horizon, config.critic_minibatches)
    num_updates = max(1, math.ceil(total_steps / batch_size))  # as the trainer counts them
    critic_lr = config.critic_learning_rate
    if config.anneal_lr:
        steps = num_updates * config.critic_iterations * config.critic_minibatches
        critic_lr = optax.linear_schedule(config.critic_learning_rate, 0.0, steps)
    actor_opt = make_optimizer(config.learning_rate, config.max_grad_norm)
    fit_opt = make_optimizer(config.fit_learning_rate, config.max_grad_norm, config.b1, config.b2)
    critic_opt = make_optimizer(critic_lr, config.max_grad_norm, config.b1, config.b2)
    networks = make_networks(config)
    actor_net, critic_net, heads, act = networks
    fit_critic = critic_fit(
        lambda critic, obs: critic_net.apply(critic, obs)[..., 0],
        critic_opt,
        config.critic_iterations,
        config.critic_minibatches,
    )

    def init(key):
        key_actor, key_critic, key_env, key_clock, key = jax.random.split(key, 5)
        obs, env_state = venv.reset(key_env, env_params)
        env_state = desynchronise_clocks(key_clock, env_state, env_params.max_steps)
        actor = actor_net.init(key_actor, obs[:1])
        critic = critic_net.init(key_critic, obs[:1])
        obs_norm = ObsNorm.identity(obs.shape[-1])
        if config.normalize_obs:
            obs_norm = obs_norm.updated(obs)
        return GIPPOState(
            actor=actor,
            critic=critic,
            target=critic,
            alpha=jnp.asarray(config.init_alpha, obs.dtype),
            gain_stats=jnp.array([0.0, 1.0, 1e-4], obs.dtype),
            obs_norm=obs_norm,
            actor_opt=actor_opt.init(actor),
            fit_opt=fit_opt.init(actor),
            critic_opt=critic_opt.init(critic),
            env_state=env_state,
            obs=obs,
            stats=EpisodeStats.zeros(num_envs),
            key=key,
        )

    def log_prob(actor, obs, action):
        mean, log_std = heads(actor, obs)
        return action_distribution(mean, log_std, 0).log_prob(action)

    def fit(actor, opt_state, batch: Batch, alpha):
        """The alpha-policy fit: (actor, opt_state, loss before, loss after)."""
        shift = jnp.clip(alpha * batch.action_grad, -config.max_shift, config.max_shift)
        goal = batch.action + shift

        def loss(actor):
            mean, log_std = heads(actor, batch.obs)
            return jnp.mean(jnp.sum((mean + jnp.exp(log_std) * batch.noise - goal) ** 2, -1))

        def step(carry, _):
            actor, opt_state = carry
            grads = jax.grad(loss)(actor)
            updates, opt_state = fit_opt.update(grads, opt_state, actor)
            return (optax.apply_updates(actor, updates), opt_state), None

        (fitted, opt_state), _ = jax.lax.scan(step, (actor, opt_state), None, config.fit_steps)
        return fitted, opt_state, loss(actor), loss(fitted)

    def next_alpha(state, batch, fitted, converged):
        """alpha for the next update, the running gain statistics and the checks' figures."""
        old_log_std, new_log_std = heads(state.actor, batch.obs)[1], heads(fitted, batch.obs)[1]
        std_ratio = jnp.exp(jnp.sum(new_log_std - old_log_std, -1))
        kept = (std_ratio.min() >= 1 - config.alpha_interval) & (
            std_ratio.max() <= 1 + config.alpha_interval
        )
        log_ratio = jnp.clip(log_prob(fitted, batch.obs, batch.action) - batch.log_prob, -16, 16)
        ratio = jnp.exp(log_ratio)
        oorr = jnp.mean(jnp.abs(ratio - 1.0) > config.clip_eps)
        gain = jnp.sum(batch.advantage * (ratio - 1.0))
        mean, var, count = state.gain_stats
        unusual = (gain < 0) & ((gain - mean) / jnp.sqrt(var + 1e-8) < -1.0)
        factor = config.alpha_factor
        alpha = jnp.where(converged, jnp.where(kept, state.alpha * factor, state.alpha / factor),
                          state.alpha)  # fmt: skip
        alpha = jnp.where((oorr > config.max_oorr) | unusual, state.alpha / factor, alpha)
        alpha = jnp.minimum(alpha, config.max_alpha)
        # The gain's running mean and variance (one sample merged: Chan et al.'s update).
        total = count + 1.0
        delta = gain - mean
        stats = jnp.stack(
            [mean + delta / total, (var * count + delta**2 * count / total) / total, total]
        )
        figures = {
            "train/std_ratio_min": std_ratio.min(),
            "train/std_ratio_max": std_ratio.max(),
            "train/out_of_clip": oorr,
            "train/fitted_gain": gain,
        }
        return alpha, stats, figures

    def ppo_epoch(carry, key):
        actor, opt_state, batch, fitted_log_prob = carry
        order = jax.random.permutation(key, batch_size)
        split = lambda x: x[order].reshape((config.num_minibatches, -1) + x.shape[1:])
        parts = jax.tree.map(split, (batch, fitted_log_prob))

        def minibatch_step(carry, part):
            actor, opt_state = carry
            mb, fitted_lp = part
            mixture = jnp.logaddexp(mb.log_prob, fitted_lp) - jnp.log(2.0)
            apart = jnp.any(jnp.abs(mb.log_prob - fitted_lp) > MIXTURE_GAP)
            reference = jnp.where(apart, fitted_lp, mixture)

            def loss(actor):
                log_ratio = jnp.clip(log_prob(actor, mb.obs, mb.action) - reference, -16, 16)
                adv = (mb.advantage - mb.advantage.mean()) / (mb.advantage.std() + 1e-8)
                return clipped_surrogate(jnp.exp(log_ratio), adv, config.clip_eps)

            value, grads = jax.value_and_grad(loss)(actor)
            updates, opt_state = actor_opt.update(grads, opt_state, actor)
            return (optax.apply_updates(actor, updates), opt_state), (value, apart)

        (actor, opt_state), out = jax.lax.scan(minibatch_step, (actor, opt_state), parts)
        return (actor, opt_state, batch, fitted_log_prob), out

    def update(state: GIPPOState):
        key, key_window, key_critic, key_ppo = jax.random.split(state.key, 4)
        batch, targets, (env_state, obs, stats), raw_obs = window_advantages(
            networks, venv, env_params, config, state.replace(key=key_window)
        )
        fitted, fit_opt_state, fit_before, fit_after = fit(
            state.actor, state.fit_opt, batch, state.alpha
        )
        converged = fit_after < fit_before
        fitted = jax.tree.map(lambda f, a: jnp.where(converged, f, a), fitted, state.actor)
        alpha, gain_stats, figures = next_alpha(state, batch, fitted, converged)

        critic, critic_opt_state, critic_losses, critic_norm = fit_critic(
            state.critic, state.critic_opt, batch.obs, targets, key_critic
        )
        keep = config.target_keep
        target = jax.tree.map(lambda t, c: keep * t + (1.0 - keep) * c, state.target, critic)

        fitted_log_prob = log_prob(fitted, batch.obs, batch.action)
        (actor, actor_opt_state, _, _), (ppo_losses, apart) = jax.lax.scan(
            ppo_epoch,
            (fitted, state.actor_opt, batch, fitted_log_prob),
            jax.random.split(key_ppo, config.update_epochs),
        )

        obs_norm = state.obs_norm
        if config.normalize_obs:  # the statistics are data for the next window, not learned
            obs_norm = obs_norm.updated(raw_obs.reshape(batch_size, -1))
        stats, episode_metrics = stats.summary()
        metrics = {
            "loss/policy": ppo_losses.mean(),
            "loss/total": ppo_losses.mean(),
            "loss/fit_before": fit_before,
            "loss/fit_after": fit_after,
            "loss/critic": critic_losses.mean(),
            "train/alpha": state.alpha,
            "train/fit_converged": converged.astype(batch.advantage.dtype),
            "train/action_grad_norm": jnp.sqrt(jnp.mean(batch.action_grad**2)),
            "train/advantage_std": batch.advantage.std(),
            "train/mixture_fallback": apart.mean(),
            "train/learning_rate": learning_rate(config.learning_rate, state.actor_opt),
            "train/critic_learning_rate": learning_rate(critic_lr, state.critic_opt),
            "train/critic_grad_norm": critic_norm,
            "train/params_norm": optax.tree.norm(actor),
            "train/action_std": jnp.exp(heads(actor, batch.obs)[1]).mean(),
            "train/skipped_updates": skipped_updates(actor_opt_state),
            **figures,
            **{f"train/{k}": v for k, v in episode_metrics.items()},
        }
        new = GIPPOState(
            actor=actor,
            critic=critic,
            target=target,
            alpha=alpha,
            gain_stats=gain_stats,
            obs_norm=obs_norm,
            actor_opt=actor_opt_state,
            fit_opt=fit_opt_state,
            critic_opt=critic_opt_state,
            env_state=env_state,
            obs=obs,
            stats=stats,
            key=key,
        )
        return new, metrics

    return Agent(
        init=init,
        update=update,
        act=act,
        policy_params=lambda state: (state.actor, state.obs_norm),
        steps_per_update=batch_size,
    )
