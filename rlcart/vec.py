"""The batched fast path: N envs stepped as one vectorised computation.

`jax.vmap(env.step)` needs one PRNG key per env per step, and drawing those keys caps a
rollout at 15-23 M env-steps/s on a 2-core CPU whatever the physics costs. `VecEnv.step`
takes a single key per step instead and keeps, for every env, one fresh start state that
has not been used yet. A resetting env takes its buffered start; only on a step where some
env would need a second start before the buffer was refilled are new starts drawn (for all
envs at once, from that step's key). Every reset therefore gets its own independent draw,
and steps on which the buffer suffices pay for no random numbers at all. With episodes of
L steps the refill runs about once every L steps.

Parameters may be shared (scalar leaves) or per env (leaves with a leading [N] axis, e.g.
from `rlcart.randomize`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from rlcart.env import Env, EnvState, _select
from rlcart.params import EnvParams
from rlcart.physics import CartPoleState


@struct.dataclass
class VecState:
    """The state of N envs: `env` fields are [N]; `start` holds one unused start per env
    while `start_used` [N] is False."""

    env: EnvState
    start: CartPoleState
    start_used: jax.Array


def params_axes(params: EnvParams):
    """vmap in_axes for `params`: 0 for per-env leaves (ndim >= 1), None for shared ones."""
    return jax.tree.map(lambda leaf: 0 if jnp.ndim(leaf) > 0 else None, params)


@dataclasses.dataclass(frozen=True)
class VecEnv:
    """`num_envs` copies of `env` with auto-reset and a single key per step."""

    env: Env
    num_envs: int

    def __post_init__(self):
        if not isinstance(self.num_envs, int) or self.num_envs < 1:
            raise ValueError(f"num_envs={self.num_envs!r} is invalid; expected an integer >= 1")

    def _vmap(self, fn, params, *args):
        axes = (0,) * len(args) + (params_axes(params),)
        return jax.vmap(fn, in_axes=axes)(*args, params)

    def _draw_starts(self, key: jax.Array, params: EnvParams) -> CartPoleState:
        keys = jax.random.split(key, self.num_envs)
        return self._vmap(self.env.task.sample_start, params, keys)

    def observation(self, state: VecState) -> jax.Array:
        """[N, obs_size] observations."""
        return jax.vmap(self.env.observation)(state.env)

    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, VecState]:
        """(obs [N, obs_size], state) for N fresh episodes."""
        key_start, key_buffer = jax.random.split(key)
        env_state = EnvState.from_physics(self._draw_starts(key_start, params))
        state = VecState(
            env=env_state,
            start=self._draw_starts(key_buffer, params),
            start_used=jnp.zeros(self.num_envs, bool),
        )
        return self.observation(state), state

    def transition(self, state: EnvState, action: jax.Array, params: EnvParams):
        """N steps with no reset: (next_state, reward, terminated, truncated), each [N]."""
        self.env.check_action(action, (self.num_envs,))
        return self._vmap(self.env.transition, params, state, action)

    def _starts_for(self, key, state: VecState, done, params):
        """(starts for the envs that reset now, buffer after this step, used flags)."""

        def from_buffer(_):
            return state.start, state.start, state.start_used | done

        def refill(_):
            key_now, key_next = jax.random.split(key)
            fresh = self._draw_starts(key_now, params)
            starts = _select(state.start_used, fresh, state.start)
            return starts, self._draw_starts(key_next, params), jnp.zeros_like(done)

        need_fresh = jnp.any(done & state.start_used)
        return jax.lax.cond(need_fresh, refill, from_buffer, None)

    def step(self, key: jax.Array, state: VecState, action: jax.Array, params: EnvParams):
        """(obs, state, reward, terminated, truncated, info) for all N envs, auto-resetting
        the finished ones. `key` is one key for the whole batch (not one per env).
        """
        next_state, reward, terminated, truncated = self.transition(state.env, action, params)
        done = terminated | truncated
        starts, buffer, used = self._starts_for(key, state, done, params)
        env_state = _select(done, EnvState.from_physics(starts), next_state)
        final_obs = jax.vmap(self.env.observation)(next_state)
        state = VecState(env=env_state, start=buffer, start_used=used)
        obs = _select(done, self.observation(state), final_obs)
        return obs, state, reward, terminated, truncated, {"final_obs": final_obs}


def make_vec(name: str, num_envs: int, params: EnvParams | None = None, **overrides):
    """(VecEnv, params) for task `name`: `rlcart.make` batched over `num_envs` envs."""
    from rlcart.tasks import make

    env, params = make(name, params, **overrides)
    return VecEnv(env, num_envs), params
