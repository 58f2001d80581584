"""Pieces agents share: episode statistics, observation normalisation, the training state
of APG and PPO, the optimiser, the episode clocks and the factories' shared checks."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

import rlcart
from agents.hparams import require

# Every continuous task here pushes the cart with one force.
ACTION_SIZE = 1


@struct.dataclass
class EpisodeStats:
    """Running return and length of each env's current episode [N], and the totals of
    the episodes completed since the last `summary`."""

    ret: jax.Array
    length: jax.Array
    done_return: jax.Array
    done_length: jax.Array
    done_count: jax.Array

    @classmethod
    def zeros(cls, num_envs: int) -> EpisodeStats:
        z = jnp.zeros(num_envs)
        return cls(z, z, jnp.zeros(()), jnp.zeros(()), jnp.zeros(()))

    def record(self, reward: jax.Array, done: jax.Array) -> EpisodeStats:
        """Add one step's rewards [N]; close the episodes that ended (done [N])."""
        ret, length = self.ret + reward, self.length + 1
        return EpisodeStats(
            ret=jnp.where(done, 0.0, ret),
            length=jnp.where(done, 0.0, length),
            done_return=self.done_return + jnp.sum(jnp.where(done, ret, 0.0)),
            done_length=self.done_length + jnp.sum(jnp.where(done, length, 0.0)),
            done_count=self.done_count + jnp.sum(done),
        )

    def summary(self) -> tuple[EpisodeStats, dict[str, jax.Array]]:
        """Mean return and length of the completed episodes (NaN if none), and reset."""
        n = self.done_count
        metrics = {
            "episode_return": jnp.where(n > 0, self.done_return / jnp.maximum(n, 1), jnp.nan),
            "episode_length": jnp.where(n > 0, self.done_length / jnp.maximum(n, 1), jnp.nan),
            "episodes": n,
        }
        z = jnp.zeros(())
        return self.replace(done_return=z, done_length=z, done_count=z), metrics


@struct.dataclass
class ObsNorm:
    """Running mean and variance of observations [obs_size] over `count` samples."""

    mean: jax.Array
    var: jax.Array
    count: jax.Array

    @classmethod
    def identity(cls, size: int) -> ObsNorm:
        return cls(jnp.zeros(size), jnp.ones(size), jnp.zeros(()))

    def apply(self, obs: jax.Array) -> jax.Array:
        return jnp.clip((obs - self.mean) / jnp.sqrt(self.var + 1e-8), -10.0, 10.0)

    def updated(self, batch: jax.Array) -> ObsNorm:
        """Merge a batch [B, obs_size] (Chan et al.'s parallel variance update). A batch
        whose merge is not finite (a non-finite value, or values so large that the
        variance overflows) is left out whole, so the statistics stay finite (as a
        non-finite gradient's update is skipped)."""
        n = batch.shape[0]
        b_mean, b_var = batch.mean(0), batch.var(0)
        total = self.count + n
        delta = b_mean - self.mean
        mean = self.mean + delta * n / total
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        merged = ObsNorm(mean, m2 / total, total)
        finite = jnp.all(jnp.isfinite(merged.mean)) & jnp.all(jnp.isfinite(merged.var))
        return jax.tree.map(lambda new, old: jnp.where(finite, new, old), merged, self)


@struct.dataclass
class TrainState:
    """What APG and PPO carry from update to update: the policy (and critic) parameters,
    the observation statistics, the optimiser state, the envs' state and last
    observations [N, obs_size], the episode statistics and the key."""

    params: dict
    obs_norm: ObsNorm
    opt_state: optax.OptState
    env_state: rlcart.VecState
    obs: jax.Array
    stats: EpisodeStats
    key: jax.Array


def clipped_surrogate(ratio: jax.Array, advantages: jax.Array, clip_eps) -> jax.Array:
    """PPO's clipped surrogate loss: the mean of -min(ratio A, clip(ratio, 1 +- eps) A)."""
    clipped = jnp.clip(ratio, 1 - clip_eps, 1 + clip_eps)
    return -jnp.minimum(ratio * advantages, clipped * advantages).mean()


def make_optimizer(
    learning_rate, max_grad_norm: float, b1: float = 0.9, b2: float = 0.999, weight_decay=None
):
    """Adam after global-norm clipping (AdamW with `weight_decay`); updates with a
    non-finite gradient are skipped (optax.apply_if_finite), and the skips are counted in
    its state."""
    if weight_decay is None:
        step = optax.adam(learning_rate, b1=b1, b2=b2)
    else:
        step = optax.adamw(learning_rate, b1=b1, b2=b2, weight_decay=weight_decay)
    adam = optax.chain(optax.clip_by_global_norm(max_grad_norm), step)
    return optax.apply_if_finite(adam, max_consecutive_errors=1_000_000)


def learning_rate(schedule, opt_state) -> jax.Array:
    """The step size the next update of `make_optimizer(schedule, ...)`'s state applies:
    `schedule(count)` for a schedule (count: the updates applied so far), else the
    constant."""
    if not callable(schedule):
        return jnp.asarray(schedule, jnp.float32)
    counts = optax.tree_utils.tree_get_all_with_path(opt_state, "count")
    return jnp.asarray(schedule(counts[0][1]), jnp.float32)


def skipped_updates(opt_state) -> jax.Array:
    """Total updates skipped for non-finite gradients so far."""
    return opt_state.total_notfinite


def desynchronise_clocks(key: jax.Array, state: rlcart.VecState, max_steps: int):
    """Start each env's episode clock at a random step, so that truncations are spread
    over time instead of all envs resetting together."""
    env = state.env
    time = jax.random.randint(key, env.time.shape, 0, max_steps)
    return state.replace(env=env.replace(time=time.astype(env.time.dtype)))


def require_continuous(agent: str, venv: rlcart.VecEnv) -> None:
    """ValueError unless `venv`'s task has a continuous action (agents that differentiate
    through the action)."""
    if venv.env.discrete:
        raise ValueError(
            f"agent={agent} needs a continuous action; env {venv.env.name!r} is discrete "
            "(use balance or swingup, or agent=ppo)"
        )


def check_minibatches(num_envs: int, steps_key: str, steps: int, num_minibatches: int) -> int:
    """The batch num_envs * steps; ValueError unless agent.num_minibatches divides it
    (`steps_key`: the agent's key for the steps per env, e.g. "num_steps")."""
    batch_size = num_envs * steps
    if batch_size % num_minibatches:
        raise ValueError(
            f"agent.num_minibatches={num_minibatches} does not divide num_envs * "
            f"agent.{steps_key} = {num_envs} * {steps} = {batch_size}; use a divisor"
        )
    return batch_size


def check_log_std_bounds(config, where: str) -> None:
    """ValueError unless the config's max_log_std lies above its min_log_std (the clip of a
    state-dependent log-std head)."""
    key = f"{where}.max_log_std" if where else "max_log_std"
    require(
        config.max_log_std > config.min_log_std,
        key,
        config.max_log_std,
        f"a bound above min_log_std={config.min_log_std}",
    )
