"""Closed-loop rollouts: a policy drives N envs for a fixed horizon, with no reset.

    final, trajectory = rlcart.policy_rollout(venv, params, policy, state, horizon)
    trajectory.episode_return()  # [N]

The name is the article's `policy_rollout`. Nothing stops a gradient: the trajectory is
differentiable in the policy's parameters (an analytic policy gradient), the start state and
every physics parameter. An env that terminates goes on stepping its physics; `alive` marks
the steps that belong to its episode. (`rlcart.rollout` is the open-loop one: forces given.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from rlcart.env import EnvState
from rlcart.systems import Params
from rlcart.vec import VecEnv


class Trajectory(NamedTuple):
    """A closed-loop rollout of N envs over T steps with no reset; every field [T, N, ...]."""

    state: EnvState  # the state after each step [T, N]
    action: jax.Array  # the policy's action, as given to the env [T, N] or [T, N, 1]
    force: jax.Array  # [T, N] newtons (task.force of the action)
    reward: jax.Array  # [T, N]
    terminated: jax.Array  # [T, N] bool
    alive: jax.Array  # [T, N] bool: step t belongs to the episode (no termination before it)

    def episode_return(self) -> jax.Array:
        """[N] sum of the rewards of the episode's steps."""
        return jnp.where(self.alive, self.reward, 0.0).sum(0)

    def episode_length(self) -> jax.Array:
        """[N] number of the episode's steps."""
        return self.alive.sum(0)

    def survived(self) -> jax.Array:
        """[N] bool: reached the horizon without terminating."""
        return self.alive[-1] & ~self.terminated[-1]


def policy_rollout(
    venv: VecEnv,
    params: Params,
    policy: Callable[[jax.Array], jax.Array],
    state: EnvState,
    horizon: int,
) -> tuple[EnvState, Trajectory]:
    """(final state [N], trajectory [horizon, N]) of `horizon` steps from `state` [N].

    policy(obs [N, obs_size]) -> actions for `venv`. Steps with `venv.transition` (no reset)
    and observes with `venv.observation`; params may be shared or per env (leaves [N]).
    """

    def one_step(state, _):
        action = policy(venv.observation(state))
        next_state, reward, terminated, _ = venv.transition(state, action, params)
        force = venv.force(action, params)
        return next_state, (next_state, action, force, reward, terminated)

    final, (states, actions, forces, rewards, terminated) = jax.lax.scan(
        one_step, state, None, length=horizon
    )
    alive = jnp.cumsum(terminated, axis=0) - terminated == 0  # no termination before step t
    return final, Trajectory(states, actions, forces, rewards, terminated, alive)
