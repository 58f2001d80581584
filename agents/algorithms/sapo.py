"""SAPO (soft analytic policy optimisation; Xing et al., "Stabilizing Reinforcement Learning
in Differentiable Multiphysics Simulation", ICLR 2025): SHAC made maximum-entropy.

As SHAC (agents.algorithms.shac), each update backpropagates through the simulator one
short window's return that ends in the critic's value of the window's last state
(agents.short_horizon). What SAPO changes, aimed at SHAC's convergence to local optima:

- The actor is a squashed Gaussian, tanh(u) with u ~ N(mean(s), std(s)): the std is the
  network's second output, its log clipped to [min_log_std, max_log_std].
- The return gains each step's entropy, alpha * H'(s_t): H is a one-sample estimate,
  -log pi(a'|s_t) of a fresh reparameterised draw a' (not the action stepped with), so its
  gradient reaches the mean and the std; H' = (H + |H*|) / (2 |H*|) rescales it by the
  target entropy H* = -target_entropy_scale * action size.
- The temperature alpha = exp(log_alpha) is learned once per window, after the actor: its
  loss alpha |H*| (mean H - H*) lowers it while the policy's entropy is above the target.
- `num_critics` critics and no target critic: the actor bootstraps from their mean, the
  TD(lambda) targets (soft: each reward plus the new alpha times H') from their minimum,
  both taken during the window, before the critics are fitted.
- Layer-normalised SiLU networks, AdamW (weight decay on every parameter).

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
from agents.networks import MLP
from agents.parts import (
    ACTION_SIZE,
    EpisodeStats,
    ObsNorm,
    check_log_std_bounds,
    check_minibatches,
    desynchronise_clocks,
    learning_rate,
    make_optimizer,
    require_continuous,
    skipped_updates,
)
from agents.short_horizon import critic_fit, step_sizes, td_lambda_targets, window_return


@dataclasses.dataclass(frozen=True)
class SAPOConfig:
    """SAPO hyperparameters; defaults are the paper's (etaoxing/mineral's SAPO config)."""

    horizon: int = hp(32, ge=1)  # steps per window (one actor update)
    gamma: float = hp(0.99, gt=0, le=1)  # discount
    td_lambda: float = hp(0.95, ge=0, le=1)  # lambda of the critics' TD(lambda) targets
    actor_learning_rate: float = hp(2e-3, gt=0)  # actor's initial AdamW step size
    critic_learning_rate: float = hp(5e-4, gt=0)  # critics' initial AdamW step size
    alpha_learning_rate: float = hp(5e-3, gt=0)  # the temperature's step size (constant)
    anneal_lr: bool = True  # actor and critic step sizes fall linearly to 0 over the run
    b1: float = hp(0.7, ge=0, lt=1)  # AdamW's first-moment decay (every optimiser)
    b2: float = hp(0.95, ge=0, lt=1)  # AdamW's second-moment decay
    weight_decay: float = hp(0.01, ge=0)  # AdamW's weight decay (every optimiser)
    max_grad_norm: float = hp(0.5, gt=0)  # global-norm clip (actor, critics, temperature)
    critic_iterations: int = hp(16, ge=1)  # passes over each window's data
    num_minibatches: int = hp(4, ge=1)  # critic minibatches per pass
    num_critics: int = hp(2, ge=1)  # targets from their minimum, bootstraps from their mean
    init_alpha: float = hp(1.0, gt=0)  # the temperature's initial value
    target_entropy_scale: float = hp(0.5, gt=0)  # target entropy: -this * action size
    init_log_std: float = 0.0  # the log-std head's initial bias (pre-tanh; 0 as the paper's)
    min_log_std: float = -5.0  # the actor's log-std (pre-tanh) is clipped to these bounds
    max_log_std: float = 2.0
    actor_hidden: tuple[int, ...] = hp((128, 64, 32), ge=1, nonempty=True)  # actor widths
    critic_hidden: tuple[int, ...] = hp((64, 64), ge=1, nonempty=True)  # each critic's widths
    activation: str = hp("silu", choices=("silu", "elu", "tanh", "relu"))  # hidden activation
    layer_norm: bool = True  # normalise each hidden layer before its activation
    normalize_obs: bool = True  # standardise actor and critic inputs (running statistics)

    def validate(self, where: str) -> None:
        check_log_std_bounds(self, where)


@struct.dataclass
class SAPOState:
    """What SAPO carries from update to update."""

    actor: dict  # MLP params: [..., 2] outputs, the mean and the log-std (pre-tanh)
    critics: dict  # num_critics MLPs' params, stacked on a leading axis
    log_alpha: jax.Array  # [] log of the temperature
    obs_norm: ObsNorm
    actor_opt: optax.OptState
    critic_opt: optax.OptState  # stacked as the critics
    alpha_opt: optax.OptState
    env_state: rlcart.VecState
    obs: jax.Array
    stats: EpisodeStats
    key: jax.Array


def make_networks(config: SAPOConfig):
    """(actor network, critic network, distribution, act, values).

    distribution(actor, obs_norm, obs [N, obs_size]) -> the policy's distrax distribution
    over the action in [-1, 1]: a diagonal Normal over the pre-tanh value, through a tanh;
    act((actor, obs_norm), obs, key, deterministic) -> action [N, 1]; values(critics,
    obs_norm, obs) -> [num_critics, N]."""
    # distrax is imported at the first trace (agents.networks.action_distribution says why).
    import distrax

    kinds = dict(activation=config.activation, layer_norm=config.layer_norm)
    actor_net = MLP(config.actor_hidden, 2 * ACTION_SIZE, **kinds)
    critic_net = MLP(config.critic_hidden, 1, **kinds)

    def heads(actor, obs_norm, obs):
        out = actor_net.apply(actor, obs_norm.apply(obs))
        mean, log_std = out[..., :ACTION_SIZE], out[..., ACTION_SIZE:]
        return mean, jnp.clip(log_std, config.min_log_std, config.max_log_std)

    def distribution(actor, obs_norm, obs):
        mean, log_std = heads(actor, obs_norm, obs)
        normal = distrax.MultivariateNormalDiag(mean, jnp.exp(log_std))
        return distrax.Transformed(normal, distrax.Block(distrax.Tanh(), 1))

    def act(policy_params, obs, key, deterministic):
        actor, obs_norm = policy_params
        if deterministic:
            return jnp.tanh(heads(actor, obs_norm, obs)[0])
        return distribution(actor, obs_norm, obs).sample(seed=key)  # reparameterised

    def values(critics, obs_norm, obs):
        normed = obs_norm.apply(obs)
        return jax.vmap(lambda c: critic_net.apply(c, normed)[..., 0])(critics)

    return actor_net, critic_net, distribution, act, values


def with_log_std_bias(actor, value):
    """The actor's parameters with the log-std head's bias set to `value`."""
    params = dict(actor["params"])
    last = sorted((k for k in params if k.startswith("Dense")), key=lambda k: int(k[6:]))[-1]
    bias = params[last]["bias"].at[ACTION_SIZE:].set(value)
    params[last] = {**params[last], "bias": bias}
    return {**actor, "params": params}


def scaled_entropy(entropy, config: SAPOConfig):
    """H' = (H + |H*|) / (2 |H*|) of an entropy estimate H, with H* the target entropy."""
    scale = config.target_entropy_scale * ACTION_SIZE
    return (entropy + scale) / (2.0 * scale)


def actor_loss(networks, venv: rlcart.VecEnv, env_params, config: SAPOConfig, actor, state):
    """Minus the mean over envs and steps of one window's soft return (each reward plus
    alpha H'), differentiable in `actor` through the simulator, the entropy's draws and the
    critics' mean bootstrap values; aux: the carried (env_state, obs, stats), the Window
    (next values: the critics' minimum), the raw observations and H' [T, N]."""
    _, _, distribution, act, values = networks
    obs_norm = state.obs_norm

    def policy(obs, key):
        key_act, key_entropy = jax.random.split(key)
        action = act((actor, obs_norm), obs, key_act, False)
        _, log_prob = distribution(actor, obs_norm, obs).sample_and_log_prob(seed=key_entropy)
        return action, scaled_entropy(-log_prob, config)

    def critic_values(obs):
        vs = values(state.critics, obs_norm, obs)
        return vs.mean(0), vs.min(0)

    carry = (state.env_state, state.obs, state.stats)
    total, (carry, window, raw_obs, entropy) = window_return(
        policy,
        critic_values,
        venv,
        env_params,
        config.horizon,
        config.gamma,
        jnp.exp(state.log_alpha),
        obs_norm,
        carry,
        state.key,
    )
    loss = -total.sum() / (total.shape[0] * config.horizon)
    return loss, (*carry, window, raw_obs, entropy)


@register_agent("sapo", SAPOConfig)
def make_sapo(config: SAPOConfig, venv: rlcart.VecEnv, env_params, total_steps: int) -> Agent:
    """SAPO for a continuous-action task."""
    require_continuous("sapo", venv)
    num_envs = venv.num_envs
    batch_size = check_minibatches(num_envs, "horizon", config.horizon, config.num_minibatches)
    num_updates = max(1, math.ceil(total_steps / batch_size))  # as the trainer counts them
    actor_lr, critic_lr = step_sizes(config, num_updates)
    optimizer = lambda lr: make_optimizer(
        lr, config.max_grad_norm, config.b1, config.b2, config.weight_decay
    )
    actor_opt, critic_opt = optimizer(actor_lr), optimizer(critic_lr)
    alpha_opt = optimizer(config.alpha_learning_rate)
    networks = make_networks(config)
    actor_net, critic_net, distribution, act, _ = networks
    target_entropy = -config.target_entropy_scale * ACTION_SIZE
    fit = critic_fit(
        lambda critic, obs: critic_net.apply(critic, obs)[..., 0],
        critic_opt,
        config.critic_iterations,
        config.num_minibatches,
    )

    def init(key):
        key_actor, key_critic, key_env, key_clock, key = jax.random.split(key, 5)
        obs, env_state = venv.reset(key_env, env_params)
        env_state = desynchronise_clocks(key_clock, env_state, env_params.max_steps)
        actor = with_log_std_bias(actor_net.init(key_actor, obs[:1]), config.init_log_std)
        critic_keys = jax.random.split(key_critic, config.num_critics)
        critics = jax.vmap(lambda k: critic_net.init(k, obs[:1]))(critic_keys)
        log_alpha = jnp.log(jnp.asarray(config.init_alpha, obs.dtype))
        obs_norm = ObsNorm.identity(obs.shape[-1])
        if config.normalize_obs:
            obs_norm = obs_norm.updated(obs)
        return SAPOState(
            actor=actor,
            critics=critics,
            log_alpha=log_alpha,
            obs_norm=obs_norm,
            actor_opt=actor_opt.init(actor),
            critic_opt=jax.vmap(critic_opt.init)(critics),
            alpha_opt=alpha_opt.init(log_alpha),
            env_state=env_state,
            obs=obs,
            stats=EpisodeStats.zeros(num_envs),
            key=key,
        )

    def update(state: SAPOState):
        key, key_window, key_critic = jax.random.split(state.key, 3)
        loss_fn = lambda actor: actor_loss(
            networks, venv, env_params, config, actor, state.replace(key=key_window)
        )
        (loss, (env_state, obs, stats, window, raw_obs, entropy)), grads = jax.value_and_grad(
            loss_fn, has_aux=True
        )(state.actor)
        updates, actor_opt_state = actor_opt.update(grads, state.actor_opt, state.actor)
        actor = optax.apply_updates(state.actor, updates)

        # The temperature, from the window's entropies (H, recovered from H').
        mean_entropy = (entropy * 2.0 * abs(target_entropy) + target_entropy).mean()
        alpha_loss = lambda log_alpha: (
            jnp.exp(log_alpha) * abs(target_entropy) * (mean_entropy - target_entropy)
        )
        alpha_grad = jax.grad(alpha_loss)(state.log_alpha)
        alpha_updates, alpha_opt_state = alpha_opt.update(
            alpha_grad, state.alpha_opt, state.log_alpha
        )
        log_alpha = optax.apply_updates(state.log_alpha, alpha_updates)

        # Soft targets with the new temperature, one fit per critic (its own minibatches).
        soft = window.replace(reward=window.reward + jnp.exp(log_alpha) * entropy)
        targets = td_lambda_targets(soft, config.gamma, config.td_lambda)
        critics, critic_opt_state, critic_losses, critic_norms = jax.vmap(
            fit, in_axes=(0, 0, None, None, 0)
        )(
            state.critics,
            state.critic_opt,
            window.obs.reshape(batch_size, -1),
            targets.reshape(batch_size),
            jax.random.split(key_critic, config.num_critics),
        )

        obs_norm = state.obs_norm
        if config.normalize_obs:  # the statistics are data for the next window, not learned
            obs_norm = obs_norm.updated(raw_obs.reshape(batch_size, -1))
        stats, episode_metrics = stats.summary()
        first = lambda tree: jax.tree.map(lambda x: x[0], tree)
        log_std = actor_net.apply(state.actor, window.obs)[..., ACTION_SIZE:]
        log_std = jnp.clip(log_std, config.min_log_std, config.max_log_std)
        metrics = {
            "loss/actor": loss,
            "loss/total": loss,
            "loss/critic": critic_losses.mean(),
            "loss/alpha": alpha_loss(state.log_alpha),
            "train/learning_rate": learning_rate(actor_lr, state.actor_opt),
            "train/critic_learning_rate": learning_rate(critic_lr, first(state.critic_opt)),
            "train/alpha": jnp.exp(log_alpha),
            "train/entropy": mean_entropy,
            "train/target_entropy": jnp.asarray(target_entropy, mean_entropy.dtype),
            "train/grad_norm": optax.tree.norm(grads),
            "train/critic_grad_norm": critic_norms.mean(),
            "train/params_norm": optax.tree.norm(actor),
            "train/action_std": jnp.exp(log_std).mean(),
            "train/value_mean": window.next_value.mean(),
            "train/skipped_updates": skipped_updates(actor_opt_state),
            **{f"train/{k}": v for k, v in episode_metrics.items()},
        }
        new = SAPOState(
            actor=actor,
            critics=critics,
            log_alpha=log_alpha,
            obs_norm=obs_norm,
            actor_opt=actor_opt_state,
            critic_opt=critic_opt_state,
            alpha_opt=alpha_opt_state,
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
