"""PPO (clipped surrogate, GAE, value loss, entropy bonus) for discrete and continuous tasks.

The structure follows PureJaxRL's `make_train`: `_env_step` collects a rollout,
`compute_gae` turns it into advantages, `_update_epoch` / `_update_minibatch` optimise.
Unlike PureJaxRL it bootstraps truncated episodes from the value of `info["final_obs"]`
(the state the time limit cut), and not terminated ones.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

import rlcart
from agents.base import Agent, register_agent
from agents.hparams import hp
from agents.networks import ActorCritic, action_distribution
from agents.parts import (
    EpisodeStats,
    ObsNorm,
    TrainState,
    check_minibatches,
    clipped_surrogate,
    desynchronise_clocks,
    learning_rate,
    make_optimizer,
)


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters; defaults are CleanRL's / PureJaxRL's for CartPole-v1."""

    num_steps: int = hp(128, ge=1)  # rollout length per env per update
    learning_rate: float = hp(2.5e-4, gt=0)  # initial Adam step size
    anneal_lr: bool = True  # decay the step size linearly to 0 over the run
    update_epochs: int = hp(4, ge=1)  # passes over each rollout
    num_minibatches: int = hp(4, ge=1)  # minibatches per pass
    gamma: float = hp(0.99, ge=0, le=1)  # discount
    gae_lambda: float = hp(0.95, ge=0, le=1)  # GAE's lambda
    clip_eps: float = hp(0.2, gt=0)  # surrogate clip range
    ent_coef: float = hp(0.01, ge=0)  # entropy bonus weight
    vf_coef: float = hp(0.5, ge=0)  # value-loss weight
    max_grad_norm: float = hp(0.5, gt=0)  # global-norm clip
    hidden: tuple[int, ...] = hp((64, 64), ge=1, nonempty=True)  # actor and critic widths
    reward_scale: float = hp(1.0, gt=0)  # rewards are multiplied by this for learning only
    normalize_obs: bool = False  # standardise observations with running statistics
    init_log_std: float = 0.0  # a continuous action's initial log-std (pre-tanh)


class Transition(NamedTuple):
    """One step of a rollout; each field [T, N, ...]."""

    obs: jax.Array
    action: jax.Array  # the sampled action: an index, or the pre-tanh Gaussian value
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    final_value: jax.Array  # value of info["final_obs"], for truncation bootstraps


def compute_gae(traj: Transition, last_value: jax.Array, gamma: float, lam: float):
    """Advantages and value targets [T, N].

    The next state's value is bootstrapped from `final_value` where an episode was
    truncated, taken as 0 where it terminated, and the recursion stops at every episode end.
    """
    done = traj.terminated | traj.truncated
    next_values = jnp.concatenate([traj.value[1:], last_value[None]], axis=0)
    next_values = jnp.where(done, traj.final_value, next_values)
    next_values = jnp.where(traj.terminated, 0.0, next_values)
    deltas = traj.reward + gamma * next_values - traj.value

    def backward(advantage, xs):
        delta, done_t = xs
        advantage = delta + gamma * lam * (1.0 - done_t) * advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(last_value), (deltas, done), reverse=True)
    return advantages, advantages + traj.value


def ppo_loss(
    log_prob,
    value,
    entropy,
    batch: Transition,
    advantages,
    targets,
    clip_eps: float,
    vf_coef: float,
    ent_coef: float,
):
    """PPO's total loss and its parts for a minibatch; every input [B].

    Advantages are normalised over the minibatch; the value loss is 0.5 (V - target)^2,
    clipped as in CleanRL; the total is policy + vf_coef * value - ent_coef * entropy.
    """
    ratio = jnp.exp(log_prob - batch.log_prob)
    adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    policy_loss = clipped_surrogate(ratio, adv, clip_eps)
    value_clipped = batch.value + jnp.clip(value - batch.value, -clip_eps, clip_eps)
    value_loss = 0.5 * jnp.maximum((value - targets) ** 2, (value_clipped - targets) ** 2).mean()
    entropy = entropy.mean()
    total = policy_loss + vf_coef * value_loss - ent_coef * entropy
    approx_kl = ((ratio - 1) - jnp.log(ratio)).mean()
    return total, {
        "loss/total": total,
        "loss/policy": policy_loss,
        "loss/value": value_loss,
        "loss/entropy": entropy,
        "loss/approx_kl": approx_kl,
        "loss/clip_fraction": (jnp.abs(ratio - 1) > clip_eps).mean(),
    }


@register_agent("ppo", PPOConfig)
def make_ppo(config: PPOConfig, venv: rlcart.VecEnv, env_params, total_steps: int) -> Agent:
    """PPO with a Categorical head for discrete tasks and a tanh-squashed Gaussian
    (distrax) for continuous ones."""
    # distrax loads at the first trace of the policy (agents.networks.action_distribution),
    # not here: a run whose programs all come from the program store never imports it (it
    # takes about 1 s, TensorFlow Probability's JAX substrate).
    num_envs, num_actions = venv.num_envs, venv.env.num_actions
    batch_size = check_minibatches(num_envs, "num_steps", config.num_steps, config.num_minibatches)
    num_updates = max(1, math.ceil(total_steps / batch_size))  # as the trainer counts them
    network = ActorCritic(config.hidden, num_actions)
    minibatch_updates = config.update_epochs * config.num_minibatches
    if config.anneal_lr:  # linear to 0 over the run, constant within an update (PureJaxRL)
        # and 0 after it: the trainer runs whole chunks of log_every updates, so the last
        # chunk can go past num_updates (then 1 - k / num_updates would turn negative).
        schedule = optax.linear_schedule(config.learning_rate, 0.0, num_updates)
        lr = lambda count: schedule(count // minibatch_updates)
    else:
        lr = config.learning_rate
    optimizer = make_optimizer(lr, config.max_grad_norm)

    def policy(params, obs):
        """The action distribution and value for (already normalised) observations."""
        out, value, log_std = network.apply(params, obs)
        return action_distribution(out, log_std, num_actions), value

    def to_env_action(sample):
        return sample if num_actions > 0 else jnp.tanh(sample)

    def act(policy_params, obs, key, deterministic):
        params, obs_norm = policy_params
        dist, _ = policy(params, obs_norm.apply(obs))
        sample = dist.mode() if deterministic else dist.sample(seed=key)
        return to_env_action(sample)

    def init(key):
        key_net, key_env, key_clock, key = jax.random.split(key, 4)
        obs, env_state = venv.reset(key_env, env_params)
        env_state = desynchronise_clocks(key_clock, env_state, env_params.max_steps)
        params = network.init(key_net, obs[:1])
        log_std = params["params"]["log_std"]
        params["params"]["log_std"] = jnp.full_like(log_std, config.init_log_std)
        stats = EpisodeStats.zeros(num_envs)
        obs_norm = ObsNorm.identity(obs.shape[-1])
        return TrainState(params, obs_norm, optimizer.init(params), env_state, obs, stats, key)

    def _env_step(carry, key):
        params, obs_norm, env_state, obs, stats = carry
        normed = obs_norm.apply(obs)
        dist, value = policy(params, normed)
        sample = dist.sample(seed=key)
        obs_next, env_state, reward, term, trunc, info = venv.step(
            key, env_state, to_env_action(sample), env_params
        )
        _, final_value = policy(params, obs_norm.apply(info["final_obs"]))
        stats = stats.record(reward, term | trunc)
        scaled = reward * config.reward_scale
        transition = Transition(
            normed, sample, dist.log_prob(sample), value, scaled, term, trunc, final_value
        )
        return (params, obs_norm, env_state, obs_next, stats), (transition, obs)

    def _loss(params, batch, advantages, targets):
        dist, value = policy(params, batch.obs)
        return ppo_loss(
            dist.log_prob(batch.action),
            value,
            dist.entropy(),
            batch,
            advantages,
            targets,
            config.clip_eps,
            config.vf_coef,
            config.ent_coef,
        )

    def _update_minibatch(carry, minibatch):
        params, opt_state = carry
        (_, parts), grads = jax.value_and_grad(_loss, has_aux=True)(params, *minibatch)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        parts["train/grad_norm"] = optax.tree.norm(grads)
        parts["train/learning_rate"] = learning_rate(lr, opt_state)
        return (optax.apply_updates(params, updates), opt_state), parts

    def _update_epoch(carry, key):
        params, opt_state, data = carry
        order = jax.random.permutation(key, batch_size)
        shuffled = jax.tree.map(
            lambda x: x.reshape((batch_size,) + x.shape[2:])[order].reshape(
                (config.num_minibatches, -1) + x.shape[2:]
            ),
            data,
        )
        (params, opt_state), parts = jax.lax.scan(_update_minibatch, (params, opt_state), shuffled)
        return (params, opt_state, data), parts

    def update(state: TrainState):
        key, key_roll, key_epochs = jax.random.split(state.key, 3)
        carry = (state.params, state.obs_norm, state.env_state, state.obs, state.stats)
        (_, _, env_state, obs, stats), (traj, raw_obs) = jax.lax.scan(
            _env_step, carry, jax.random.split(key_roll, config.num_steps)
        )
        _, last_value = policy(state.params, state.obs_norm.apply(obs))
        obs_norm = state.obs_norm
        if config.normalize_obs:  # statistics for the next rollout, after this one is used
            obs_norm = obs_norm.updated(raw_obs.reshape(-1, raw_obs.shape[-1]))
        advantages, targets = compute_gae(traj, last_value, config.gamma, config.gae_lambda)
        data = (traj, advantages, targets)
        (params, opt_state, _), parts = jax.lax.scan(
            _update_epoch,
            (state.params, state.opt_state, data),
            jax.random.split(key_epochs, config.update_epochs),
        )
        stats, episode_metrics = stats.summary()
        metrics = {k: v.mean() for k, v in parts.items()}
        metrics.update({f"train/{k}": v for k, v in episode_metrics.items()})
        metrics["train/params_norm"] = optax.tree.norm(params)
        # How much of the return targets' variance the rollout's values explain (CleanRL's
        # and SB3's explained_variance: 1 is perfect, 0 no better than a constant).
        residual = jnp.var(targets - traj.value)
        metrics["train/explained_variance"] = 1.0 - residual / (jnp.var(targets) + 1e-8)
        return TrainState(params, obs_norm, opt_state, env_state, obs, stats, key), metrics

    return Agent(
        init=init,
        update=update,
        act=act,
        policy_params=lambda s: (s.params, s.obs_norm),
        steps_per_update=batch_size,
    )
