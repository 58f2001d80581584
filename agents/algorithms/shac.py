"""SHAC (short-horizon actor-critic; Xu et al., ICLR 2022, NVlabs/DiffRL).

Each update rolls a short window (`horizon` steps, 32 in the paper) on from where the last
one ended, as APG does, and backpropagates through the simulator a return that ends in
the discounted value of the window's last state, taken from a target critic: the critic
stands in for everything past the window, so windows stay short (well-conditioned
gradients) without the policy going myopic. At a termination the value after it is 0; at
a truncation it is the target critic's value of the state the time limit cut
(`info["final_obs"]`). The critic is then regressed to TD(lambda) targets of the window
(minibatches, several passes) and the target critic follows it by Polyak averaging.

The actor is a Gaussian over the pre-tanh action with a learned log-std; its samples are
reparameterised, so the return is differentiable in the mean and the std. Evaluation acts
with tanh(mean).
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
from agents.networks import MLP
from agents.parts import (
    EpisodeStats,
    ObsNorm,
    check_minibatches,
    desynchronise_clocks,
    learning_rate,
    make_optimizer,
    require_continuous,
    skipped_updates,
)
from agents.short_horizon import critic_fit, step_sizes, td_lambda_targets, window_return


@dataclasses.dataclass(frozen=True)
class SHACConfig:
    """SHAC hyperparameters; defaults are DiffRL's for its cart-pole swing-up."""

    horizon: int = hp(32, ge=1)  # steps per window (one actor update)
    gamma: float = hp(0.99, gt=0, le=1)  # discount
    td_lambda: float = hp(0.95, ge=0, le=1)  # lambda of the critic's TD(lambda) targets
    actor_learning_rate: float = hp(1e-2, gt=0)  # actor's initial Adam step size
    critic_learning_rate: float = hp(1e-3, gt=0)  # critic's initial Adam step size
    anneal_lr: bool = True  # both step sizes fall linearly to 0 over the run (DiffRL's)
    b1: float = hp(0.7, ge=0, lt=1)  # Adam's first-moment decay (both optimisers)
    b2: float = hp(0.95, ge=0, lt=1)  # Adam's second-moment decay
    max_grad_norm: float = hp(1.0, gt=0)  # global-norm clip (actor and critic)
    critic_iterations: int = hp(16, ge=1)  # passes over each window's data
    num_minibatches: int = hp(4, ge=1)  # critic minibatches per pass
    target_alpha: float = hp(0.2, ge=0, lt=1)  # target <- alpha target + (1 - alpha) critic
    actor_hidden: tuple[int, ...] = hp((64, 64), ge=1, nonempty=True)  # actor MLP widths
    critic_hidden: tuple[int, ...] = hp((64, 64), ge=1, nonempty=True)  # critic MLP widths
    activation: str = hp("elu", choices=("elu", "tanh", "relu"))  # hidden activation
    init_log_std: float = -1.0  # the actor's initial log-std (pre-tanh)
    # The actor's gradient: "analytic", backpropagated through the simulator (SHAC's), or
    # "mixed": the analytic and the likelihood-ratio gradients of the same window return,
    # each averaged over the envs, weighted by the inverse of their measured variances
    # (Parmas et al., PIPPS, ICML 2019), the analytic one's weight scaled down where the
    # two means differ by more than bias_tolerance standard errors (Suh et al.'s
    # alpha-order estimator, ICML 2022)
    gradient: str = hp("analytic", choices=("analytic", "mixed"))
    bias_tolerance: float = hp(3.0, gt=0)  # standard errors the two means may differ by
    normalize_obs: bool = True  # standardise actor and critic inputs (running statistics)


@struct.dataclass
class SHACState:
    """What SHAC carries from update to update."""

    actor: dict  # {"net": MLP params, "log_std": [1]}
    critic: dict
    target: dict  # the target critic (Polyak average of `critic`)
    obs_norm: ObsNorm
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    env_state: rlcart.VecState
    obs: jax.Array
    stats: EpisodeStats
    key: jax.Array


def make_networks(config: SHACConfig):
    """(actor network, critic network, act, value): act((actor, obs_norm), obs [N, obs_size],
    key, deterministic) -> action [N, 1] in [-1, 1]; value(critic, obs_norm, obs) -> [N]."""
    actor_net = MLP(config.actor_hidden, 1, activation=config.activation)
    critic_net = MLP(config.critic_hidden, 1, activation=config.activation)

    def act(policy_params, obs, key, deterministic):
        actor, obs_norm = policy_params
        mean = actor_net.apply(actor["net"], obs_norm.apply(obs))
        if deterministic:
            return jnp.tanh(mean)
        # Reparameterised: the return is differentiable in the mean and in the std.
        noise = jax.random.normal(key, mean.shape, mean.dtype)
        return jnp.tanh(mean + jnp.exp(actor["log_std"]) * noise)

    def value(critic, obs_norm, obs):
        return critic_net.apply(critic, obs_norm.apply(obs))[..., 0]

    return actor_net, critic_net, act, value


def actor_loss(act, value, venv: rlcart.VecEnv, env_params, config: SHACConfig, actor, state):
    """Minus the mean over envs and steps of one window's SHAC return
    (agents.short_horizon.window_return, no entropy term), differentiable in `actor`
    through the simulator and the target critic's bootstrap values; aux: the carried
    (env_state, obs, stats), the Window for the critic and the raw observations. Divided by
    N * horizon as in DiffRL."""
    obs_norm = state.obs_norm

    def policy(obs, key):
        return act((actor, obs_norm), obs, key, False), jnp.zeros(obs.shape[0], obs.dtype)

    def values(obs):
        target_value = value(state.target, obs_norm, obs)
        return target_value, target_value

    carry = (state.env_state, state.obs, state.stats)
    total, (carry, window, raw_obs, _) = window_return(
        policy,
        values,
        venv,
        env_params,
        config.horizon,
        config.gamma,
        0.0,
        obs_norm,
        carry,
        state.key,
    )
    return -total.sum() / (total.shape[0] * config.horizon), (*carry, window, raw_obs)


def per_env_gradients(actor_net, value, venv, env_params, config: SHACConfig, state):
    """(analytic, likelihood, loss, aux as actor_loss's): each env's two estimates of the
    gradient of its window return over the horizon (trees of the actor's shape with a
    leading axis of envs; their means over the envs estimate minus the gradient of
    actor_loss).

    Every env acts with its own copy of the actor, so one backward pass gives each env's
    analytic gradient. The likelihood-ratio gradient of the same return, per env:
    sum_t d_t (G_t - V(s_t)) grad log pi(u_t | s_t) / horizon, with u_t, s_t and the
    return-to-go G_t (bootstrapped as the return is, lambda = 1) held, d_t the step's
    discount from its episode's start in the window and V the target critic."""
    num_envs, obs_norm = state.obs.shape[0], state.obs_norm
    each = lambda tree: jax.tree.map(lambda x: jnp.broadcast_to(x, (num_envs, *x.shape)), tree)
    actors = each(state.actor)

    def mean_and_log_std(actors, obs):
        one = lambda a, o: actor_net.apply(a["net"], obs_norm.apply(o[None]))[0]
        return jax.vmap(one)(actors, obs), actors["log_std"]

    def noise_at(t):
        key_act = jax.random.split(jax.random.fold_in(state.key, t))[0]
        return jax.random.normal(key_act, (num_envs, 1), state.obs.dtype)

    def returns(actors):
        def policy(obs, key):
            mean, log_std = mean_and_log_std(actors, obs)
            noise = jax.random.normal(key, mean.shape, mean.dtype)  # = noise_at(t)
            return jnp.tanh(mean + jnp.exp(log_std) * noise), jnp.zeros(num_envs, obs.dtype)

        def values(obs):
            target_value = value(state.target, obs_norm, obs)
            return target_value, target_value

        carry = (state.env_state, state.obs, state.stats)
        total, aux = window_return(
            policy, values, venv, env_params, config.horizon, config.gamma, 0.0, obs_norm,
            carry, state.key,
        )  # fmt: skip
        return total.sum() / config.horizon, (total, aux)

    analytic, (total, (carry, window, raw_obs, _)) = jax.grad(returns, has_aux=True)(actors)
    to_go = td_lambda_targets(window, config.gamma, 1.0)
    baseline = jax.vmap(lambda obs: value(state.target, obs_norm, obs))(raw_obs)

    def restart(d, done):  # the step's discount from its episode's start in the window
        return jnp.where(done, 1.0, d * config.gamma), d

    _, discount = jax.lax.scan(restart, jnp.ones_like(to_go[0]), window.done)
    weight = discount * (to_go - baseline)  # [T, N], held
    noise = jax.vmap(noise_at)(jnp.arange(config.horizon))
    steps = lambda actors: jax.vmap(lambda obs: mean_and_log_std(actors, obs))(raw_obs)
    held_mean, held_log_std = steps(actors)
    u = held_mean + jnp.exp(held_log_std) * noise  # the actions the window took, held

    def surrogate(actors):
        mean, log_std = steps(actors)
        log_prob = -0.5 * ((u - mean) / jnp.exp(log_std)) ** 2 - log_std
        return jnp.sum(log_prob[..., 0] * weight) / config.horizon

    likelihood = jax.grad(surrogate)(actors)
    loss = -total.sum() / (num_envs * config.horizon)
    return analytic, likelihood, loss, (*carry, window, raw_obs)


def mixed_gradient(actor_net, value, venv, env_params, config: SHACConfig, state):
    """(loss, aux as actor_loss's, gradient, figures): the "mixed" gradient of SHAC's loss
    (SHACConfig.gradient), from each env's two gradients (`per_env_gradients`). Over the
    envs, their means g_a, g_lr and the variances of the means v_a, v_lr (traces); the
    analytic weight is v_lr / (v_a + v_lr), times min(1, k se / |g_a - g_lr|) with se =
    sqrt(v_a + v_lr) and k = bias_tolerance; 0 where the analytic gradient is not finite."""
    analytic, likelihood, loss, aux = per_env_gradients(
        actor_net, value, venv, env_params, config, state
    )
    num_envs = state.obs.shape[0]

    def moments(grads):
        mean = jax.tree.map(lambda g: g.mean(0), grads)
        var = sum(jnp.sum(g.var(0)) for g in jax.tree.leaves(grads)) / num_envs
        return mean, var

    (g_a, v_a), (g_lr, v_lr) = moments(analytic), moments(likelihood)
    gap = optax.tree.norm(jax.tree.map(jnp.subtract, g_a, g_lr))
    se = jnp.sqrt(v_a + v_lr)
    weight_a = v_lr / (v_a + v_lr) * jnp.minimum(1.0, config.bias_tolerance * se / gap)
    finite = jnp.isfinite(v_a) & jnp.isfinite(gap)
    weight_a = jnp.where(finite, weight_a, 0.0)
    # Minus: the loss is minus the mean window return per step.
    grad = jax.tree.map(
        lambda a, lr: -(weight_a * jnp.where(finite, a, 0.0) + (1.0 - weight_a) * lr), g_a, g_lr
    )
    figures = {
        "train/analytic_weight": weight_a,
        "train/analytic_variance": v_a,
        "train/likelihood_variance": v_lr,
        "train/analytic_likelihood_gap": gap,
    }
    return loss, aux, grad, figures


@register_agent("shac", SHACConfig)
def make_shac(config: SHACConfig, venv: rlcart.VecEnv, env_params, total_steps: int) -> Agent:
    """SHAC for a continuous-action task (`balance`, `swingup`)."""
    require_continuous("shac", venv)
    num_envs = venv.num_envs
    batch_size = check_minibatches(num_envs, "horizon", config.horizon, config.num_minibatches)
    num_updates = max(1, math.ceil(total_steps / batch_size))  # as the trainer counts them
    actor_lr, critic_lr = step_sizes(config, num_updates)
    actor_opt = make_optimizer(actor_lr, config.max_grad_norm, config.b1, config.b2)
    critic_opt = make_optimizer(critic_lr, config.max_grad_norm, config.b1, config.b2)
    actor_net, critic_net, act, value = make_networks(config)

    def init(key):
        key_actor, key_critic, key_env, key_clock, key = jax.random.split(key, 5)
        obs, env_state = venv.reset(key_env, env_params)
        env_state = desynchronise_clocks(key_clock, env_state, env_params.max_steps)
        log_std = jnp.full((1,), config.init_log_std, obs.dtype)
        actor = {"net": actor_net.init(key_actor, obs[:1]), "log_std": log_std}
        critic = critic_net.init(key_critic, obs[:1])
        obs_norm = ObsNorm.identity(obs.shape[-1])
        if config.normalize_obs:
            obs_norm = obs_norm.updated(obs)
        return SHACState(
            actor=actor,
            critic=critic,
            target=critic,
            obs_norm=obs_norm,
            actor_opt=actor_opt.init(actor),
            critic_opt=critic_opt.init(critic),
            env_state=env_state,
            obs=obs,
            stats=EpisodeStats.zeros(num_envs),
            key=key,
        )

    fit = critic_fit(
        lambda critic, obs: critic_net.apply(critic, obs)[..., 0],
        critic_opt,
        config.critic_iterations,
        config.num_minibatches,
    )

    def update(state: SHACState):
        key, key_window, key_critic = jax.random.split(state.key, 3)
        figures = {}
        if config.gradient == "mixed":
            loss, aux, grads, figures = mixed_gradient(
                actor_net, value, venv, env_params, config, state.replace(key=key_window)
            )
        else:
            loss_fn = lambda actor: actor_loss(
                act, value, venv, env_params, config, actor, state.replace(key=key_window)
            )
            (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.actor)
        env_state, obs, stats, window, raw_obs = aux
        updates, actor_opt_state = actor_opt.update(grads, state.actor_opt, state.actor)
        actor = optax.apply_updates(state.actor, updates)

        targets = td_lambda_targets(window, config.gamma, config.td_lambda)
        critic, critic_opt_state, critic_losses, critic_norm = fit(
            state.critic,
            state.critic_opt,
            window.obs.reshape(batch_size, -1),
            targets.reshape(batch_size),
            key_critic,
        )
        alpha = config.target_alpha
        target = jax.tree.map(lambda t, c: alpha * t + (1.0 - alpha) * c, state.target, critic)

        obs_norm = state.obs_norm
        if config.normalize_obs:  # the statistics are data for the next window, not learned
            obs_norm = obs_norm.updated(raw_obs.reshape(batch_size, -1))
        stats, episode_metrics = stats.summary()
        metrics = {
            "loss/actor": loss,
            "loss/total": loss,
            "train/learning_rate": learning_rate(actor_lr, state.actor_opt),
            "train/critic_learning_rate": learning_rate(critic_lr, state.critic_opt),
            "loss/critic": critic_losses.mean(),
            "train/grad_norm": optax.tree.norm(grads),
            "train/critic_grad_norm": critic_norm,
            "train/params_norm": optax.tree.norm(actor),
            "train/action_std": jnp.exp(actor["log_std"]).mean(),
            "train/value_mean": window.next_value.mean(),
            "train/skipped_updates": skipped_updates(actor_opt_state),
            **figures,
            **{f"train/{k}": v for k, v in episode_metrics.items()},
        }
        new = SHACState(
            actor=actor,
            critic=critic,
            target=target,
            obs_norm=obs_norm,
            actor_opt=actor_opt_state,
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
