"""The functional environment: `reset` and `step` in gymnax 1.0's order, and the state.

    env, params = rlcart.make("balance")
    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

`step` auto-resets a finished env (terminated or truncated) with a fresh random start, with
no Python branch; `info["final_obs"]` is the observation the episode ended on (also under
gymnax's name, `info["final_observation"]`). Nothing here
applies `stop_gradient`: observation, reward and next state are differentiable in the
action, the state and every physics parameter. A reset is a `jnp.where`, so no gradient
flows from the new episode into the old one (`auto_reset`, which every batched path uses
too). A step whose next state is not finite, or beyond `DIVERGED_AT` in the system's size
(`System.size`: the integration diverged), counts as a termination, so the auto-reset
replaces it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rlcart import spaces
from rlcart.systems import Params, System

# The sum of a state's coordinates' and velocities' magnitudes (`System.size`) at which it
# has diverged: far beyond any cart-pole or double pendulum (metres, m/s, radians, rad/s),
# where float32 keeps no digit of an angle.
DIVERGED_AT = 1e8

EnvState = Any  # a system's env state: an instance of its `System.state_cls`


def never_terminated(params, next_state) -> jax.Array:
    """The termination of a task that nothing ends early (its episodes last `max_steps`)."""
    del params
    return jnp.zeros(jnp.shape(next_state.time), bool)


@dataclasses.dataclass(frozen=True)
class Task:
    """What turns the physics into an RL problem. Every function is pure and per-env.

    Attributes:
      name: the registry name (`rlcart.make(name)`, `train.py env=name`).
      system: the mechanical system the task runs on (`rlcart.systems.System`).
      default_params: the task's parameters (an instance of `system.params_cls`).
      num_actions: 0 for a continuous action in [-1, 1] (shape () or (1,)), else the
        number of discrete actions (shape ()).
      obs_size: length of the observation vector.
      force: (params, action) -> force in newtons.
      observation: (state) -> [obs_size] observation.
      reward: (params, state, force, next_state) -> scalar reward.
      terminated: (params, next_state) -> bool (`never_terminated` where nothing ends an
        episode early).
      sample_start: (key, params) -> the system's physical state of one env, the reset
        distribution.
      gym_id: the task's Gymnasium id (`gymnasium.make(gym_id)` once
        `rlcart.adapters.gym` is imported); None (the default) becomes `rlcart/<name>`.
      obs_high: (params) -> [obs_size] floats, the symmetric bound of the observation that
        adapters give their observation space (inf where unbounded; params may be per env,
        the bound then covers every env); None: unbounded.
      host_start: (np_random, params) -> [4] float64 start [x, x_dot, theta, theta_dot],
        the reset distribution drawn on the host from a NumPy Generator, for adapters whose
        seeds must give another library's starts (the Gymnasium adapter); None: adapters
        draw a JAX key from the Generator and use `sample_start`.
      success: (params, states) -> [N] bool, whether each evaluation episode succeeded,
        from the states after each of its steps (an env state of [T, N] leaves: the full
        horizon from a reset, no reset inside, the steps after a termination included);
        None: success is reaching `max_steps` without terminating.
      solved: ((metric, threshold), ...): an evaluation is "solved" when every metric
        ("success", "return_mean" or "length_mean") is >= its threshold; () for never.
      compare_lqr: evaluations also report the policy's quadratic balance cost against
        LQR's about the state vector's zero, for a continuous task that balances there and
        observes the state vector.
    """

    name: str
    system: System
    default_params: Any
    num_actions: int
    obs_size: int
    force: Callable[[Params, Any], jax.Array]
    observation: Callable[[Any], jax.Array]
    reward: Callable[[Params, Any, jax.Array, Any], jax.Array]
    terminated: Callable[[Params, Any], jax.Array]
    sample_start: Callable[[jax.Array, Any], Any]
    gym_id: str | None = None
    obs_high: Callable[[Params], Sequence[float]] | None = None
    host_start: Callable[[np.random.Generator, Params], np.ndarray] | None = None
    success: Callable[[Params, Any], jax.Array] | None = None
    solved: tuple[tuple[str, float], ...] = ()
    compare_lqr: bool = False

    def __post_init__(self):
        if self.gym_id is None:
            object.__setattr__(self, "gym_id", f"rlcart/{self.name}")


def select(pred, on_true, on_false):
    """Tree-wise `where`, broadcasting `pred` [B] against leaves [B, ...]."""

    def pick(a, b):
        p = jnp.reshape(pred, jnp.shape(pred) + (1,) * (jnp.ndim(a) - jnp.ndim(pred)))
        return jnp.where(p, a, b)

    return jax.tree.map(pick, on_true, on_false)


def auto_reset(done, fresh: EnvState, next_state: EnvState, observe) -> tuple[jax.Array, EnvState]:
    """The auto-reset, the one place where a finished episode gives way to a fresh start:
    (obs, state) with `fresh` (an env state at time 0) where `done` [B] holds and
    `next_state` elsewhere; `observe` turns a state into its observation. A `jnp.where`,
    so no gradient flows from the new episode into the old one. `Env.step`, `VecEnv` and
    the Gymnasium adapter's vector env (in each of its autoreset modes) all reset here.
    """
    state = select(done, fresh, next_state)
    return observe(state), state


@dataclasses.dataclass(frozen=True)
class Env:
    """A stateless env for one task; all state and parameters are passed explicitly."""

    task: Task

    @property
    def name(self) -> str:
        return self.task.name

    @property
    def system(self) -> System:
        return self.task.system

    @property
    def num_actions(self) -> int:
        return self.task.num_actions

    @property
    def discrete(self) -> bool:
        return self.task.num_actions > 0

    @property
    def obs_size(self) -> int:
        return self.task.obs_size

    # --- gymnax's interface (PureJaxRL-style code runs on an Env unchanged) -------------

    @property
    def default_params(self) -> Params:
        """The task's default parameters (gymnax's `env.default_params`)."""
        return self.task.default_params

    def action_space(self, params: Params | None = None):
        """gymnax-style: Discrete(num_actions) (`.n`), or Box(-1, 1, (1,)) for a
        continuous task; `.sample(key)`, `.contains(x)` (`rlcart.spaces`: gymnax's own
        classes where gymnax is installed)."""
        del params
        return spaces.action_space(self.task)

    def observation_space(self, params: Params | None = None):
        """gymnax-style Box [obs_size] float32, bounded by the task's `obs_high`."""
        return spaces.observation_space(
            self.task, self.default_params if params is None else params
        )

    def check_action(self, action, batch_shape: tuple[int, ...] = ()) -> None:
        """Raise ValueError (at trace time, on the host) if `action` has the wrong shape.
        (Values are not checked: a discrete task's force maps each value as its
        documentation says; cartpole_v1 clips integers to 0/1 and takes a float as a
        differentiable relaxation.)"""
        shape = tuple(jnp.shape(action))
        accepted = [batch_shape] if self.discrete else [batch_shape, batch_shape + (1,)]
        if shape not in accepted:
            kind = f"discrete in 0..{self.num_actions - 1}" if self.discrete else "in [-1, 1]"
            raise ValueError(
                f"{self.name}: action has shape {shape}; expected "
                f"{' or '.join(str(a) for a in accepted)} ({kind})"
            )

    def check_params(self, params: Params, batch_shape: tuple[int, ...] = ()) -> None:
        """Raise ValueError (at trace time, on the host) if a leaf of `params` is neither a
        scalar (shared) nor of shape `batch_shape` (one value per env)."""
        expected = self.system.params_cls
        if not isinstance(params, expected):
            raise ValueError(
                f"{self.name}: params is {type(params).__name__}; expected {expected.__name__}"
            )
        accepted = [()] if batch_shape == () else [(), batch_shape]
        for name in dataclasses.fields(params):
            value = getattr(params, name.name)
            shape = () if value is None else tuple(jnp.shape(value))
            if shape not in accepted:
                raise ValueError(
                    f"{self.name}: params.{name.name} has shape {shape}; expected "
                    f"{' or '.join(str(a) for a in accepted)} ("
                    + ("a scalar for one env" if batch_shape == () else "shared, or one per env")
                    + ")"
                )

    def observation(self, state: EnvState) -> jax.Array:
        """[obs_size] observation of one env's state."""
        return self.task.observation(state)

    def force(self, action, params: Params) -> jax.Array:
        """The force in newtons of one env's `action` (shape () or (1,))."""
        return self.task.force(params, jnp.reshape(action, ()))

    def reset(self, key: jax.Array, params: Params | None = None) -> tuple[jax.Array, EnvState]:
        """A fresh episode from the task's reset distribution: (obs, state). `params`
        None: the task's defaults (as gymnax's envs and wrappers pass it)."""
        params = self.default_params if params is None else params
        self.check_params(params)
        state = self.fresh_start(key, params)
        return self.observation(state), state

    def fresh_start(self, key: jax.Array, params: Params):
        """An env state at time 0 drawn from the task's reset distribution."""
        return self.system.state_cls.from_physics(self.task.sample_start(key, params))

    def transition(self, state: EnvState, action, params: Params | None = None):
        """One step with no reset: (next_state, reward, terminated, truncated)."""
        params = self.default_params if params is None else params
        self.check_action(action)
        self.check_params(params)
        force = self.force(action, params)
        next_state = self.system.step(params, state, force).replace(time=state.time + 1)
        reward = self.task.reward(params, state, force, next_state)
        # A state that is not finite, or so large that no system reaches it (float32
        # then carries no digit of an angle), has diverged (too large a dt or force): it
        # ends its episode, so the auto-reset puts a fresh start in its place rather than
        # carrying NaN on. One sum, so the check costs nothing in the fused step; that
        # step's reward is left as computed.
        diverged = ~(self.system.size(next_state) < DIVERGED_AT)  # NaN compares False
        terminated = self.task.terminated(params, next_state) | diverged
        truncated = next_state.time >= params.max_steps
        return next_state, reward, terminated, truncated

    def step(self, key: jax.Array, state: EnvState, action, params: Params | None = None):
        """(obs, state, reward, terminated, truncated, info) with auto-reset from `key`;
        `params` None: the task's defaults."""
        params = self.default_params if params is None else params
        next_state, reward, terminated, truncated = self.transition(state, action, params)
        final_obs = self.observation(next_state)
        done = terminated | truncated
        obs, state = auto_reset(done, self.fresh_start(key, params), next_state, self.observation)
        # gymnax 1.x's wrappers read the same array as info["final_observation"].
        info = {"final_obs": final_obs, "final_observation": final_obs}
        return obs, state, reward, terminated, truncated, info
