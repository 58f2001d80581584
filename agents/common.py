"""Pieces shared by agents: episode statistics, the optimiser, evaluation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

import rlcart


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
        """Merge a batch [B, obs_size] (Chan et al.'s parallel variance update)."""
        n = batch.shape[0]
        b_mean, b_var = batch.mean(0), batch.var(0)
        total = self.count + n
        delta = b_mean - self.mean
        mean = self.mean + delta * n / total
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        return ObsNorm(mean, m2 / total, total)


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


def make_optimizer(learning_rate, max_grad_norm: float, b1: float = 0.9, b2: float = 0.999):
    """Adam after global-norm clipping; updates with a non-finite gradient are skipped
    (optax.apply_if_finite), and the skips are counted in its state."""
    adam = optax.chain(
        optax.clip_by_global_norm(max_grad_norm), optax.adam(learning_rate, b1=b1, b2=b2)
    )
    return optax.apply_if_finite(adam, max_consecutive_errors=1_000_000)


def skipped_updates(opt_state) -> jax.Array:
    """Total updates skipped for non-finite gradients so far."""
    return opt_state.total_notfinite


def desynchronise_clocks(key: jax.Array, state: rlcart.VecState, max_steps: int):
    """Start each env's episode clock at a random step, so that truncations are spread
    over time instead of all envs resetting together."""
    env = state.env
    time = jax.random.randint(key, env.time.shape, 0, max_steps)
    return state.replace(env=env.replace(time=time.astype(env.time.dtype)))


def evaluate(venv: rlcart.VecEnv, env_params, act, policy_params, key: jax.Array):
    """One episode per env from the reset distribution, deterministic actions, no reset.

    Returns return_mean, return_std, length_mean and success (the fraction of episodes that
    reach `max_steps` without terminating), each a scalar.
    """
    obs, state = venv.reset(key, env_params)

    def one_step(carry, _):
        env_state, obs, alive, ret, length = carry
        action = act(policy_params, obs, key, True)
        nxt, reward, terminated, _ = venv.transition(env_state, action, env_params)
        ret = ret + jnp.where(alive, reward, 0.0)
        length = length + alive
        alive = alive & ~terminated
        obs = jax.vmap(venv.env.observation)(nxt)
        return (nxt, obs, alive, ret, length), None

    n = venv.num_envs
    carry = (state.env, obs, jnp.ones(n, bool), jnp.zeros(n), jnp.zeros(n))
    (_, _, alive, ret, length), _ = jax.lax.scan(one_step, carry, None, length=env_params.max_steps)
    return {
        "return_mean": ret.mean(),
        "return_std": ret.std(),
        "length_mean": length.mean(),
        "success": alive.mean(),
    }


def record_episode(env: rlcart.Env, env_params, act, policy_params, key: jax.Array):
    """One deterministic episode from the reset distribution of `key`, for rendering.

    Returns (states, forces, length): an EnvState of [max_steps + 1] (the start, then each
    step's state, frozen after termination), forces [max_steps] in newtons (0 after
    termination) and the episode's length in steps.
    """
    _, state = env.reset(key, env_params)

    def one_step(carry, _):
        state, alive = carry
        action = act(policy_params, env.observation(state)[None], key, True)[0]
        force = env.task.force(env_params, jnp.reshape(action, ()))
        nxt, _, terminated, _ = env.transition(state, action, env_params)
        nxt = jax.tree.map(lambda new, old: jnp.where(alive, new, old), nxt, state)
        return (nxt, alive & ~terminated), (nxt, jnp.where(alive, force, 0.0), alive)

    carry = (state, jnp.ones((), bool))
    _, (states, forces, alive) = jax.lax.scan(one_step, carry, None, length=env_params.max_steps)
    states = jax.tree.map(lambda first, rest: jnp.concatenate([first[None], rest]), state, states)
    return states, forces, alive.sum()


def quadratic_cost(
    venv: rlcart.VecEnv,
    env_params,
    act,
    policy_params,
    key: jax.Array,
    q_diag=(1.0, 1.0, 1.0, 1.0),
    r: float = 1.0,
) -> jax.Array:
    """Mean over episodes of sum_t x_t' Q x_t + r F_t^2 (F in newtons, x the physical state)
    until termination or `max_steps`, deterministic actions from the reset distribution
    of `key`: the balance cost that learned policies are scored by against LQR's."""
    _, state = venv.reset(key, env_params)
    q = jnp.asarray(q_diag)

    def one_step(carry, _):
        env_state, alive, cost = carry
        obs = jax.vmap(venv.env.observation)(env_state)
        action = act(policy_params, obs, key, True)
        force = jax.vmap(venv.env.task.force, in_axes=(None, 0))(
            env_params, jnp.reshape(action, (venv.num_envs,))
        )
        nxt, _, terminated, _ = venv.transition(env_state, action, env_params)
        x = rlcart.state_vector(nxt)
        cost = cost + jnp.where(alive, x**2 @ q + r * force**2, 0.0)
        return (nxt, alive & ~terminated, cost), None

    carry = (state.env, jnp.ones(venv.num_envs, bool), jnp.zeros(venv.num_envs))
    (_, _, cost), _ = jax.lax.scan(one_step, carry, None, length=env_params.max_steps)
    return cost.mean()


def lqr_act(env_params):
    """(act, policy_params) of the LQR controller (Q = I, R = 1) in `act`'s signature, for a
    continuous task: action = -K x / force_max, clipped by the env."""
    controller = rlcart.lqr(env_params)

    def act(gain, obs, key, deterministic):
        del key, deterministic
        return -(obs[:, :4] @ gain[0]) / env_params.force_max

    return act, controller.gain


def params_norm(params) -> jax.Array:
    return optax.tree.norm(params)
