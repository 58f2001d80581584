"""The registered tasks and the task registry.

`balance` is the world and task of the article "Building a Differentiable Cart-Pole World
in JAX"; `swingup` is DiffRL's cart-pole swing-up; `cartpole_v1` is Gymnasium's CartPole-v1.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from rlcart.env import Env, Task
from rlcart.math import sincos
from rlcart.params import EnvParams, make_params
from rlcart.physics import CartPoleState, state_vector

_REGISTRY: dict[str, Task] = {}


def register(task: Task, *, overwrite: bool = False) -> Task:
    """Add `task` to the registry under `task.name` (third-party tasks too)."""
    if task.name in _REGISTRY and not overwrite:
        raise ValueError(f"task {task.name!r} is already registered; pass overwrite=True")
    _REGISTRY[task.name] = task
    return task


def unregister(name: str) -> None:
    """Remove task `name` from the registry."""
    get_task(name)
    del _REGISTRY[name]


def registered() -> tuple[str, ...]:
    """Names of all registered tasks, sorted."""
    return tuple(sorted(_REGISTRY))


def get_task(name: str) -> Task:
    """The registered task called `name`; ValueError listing the valid names otherwise."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; registered tasks are: {', '.join(registered())}")
    return _REGISTRY[name]


def make(name: str, params: EnvParams | None = None, **overrides) -> tuple[Env, EnvParams]:
    """The env for task `name` and its parameters: the task's defaults (or `params`) with
    keyword overrides of `EnvParams` fields, validated on the host.
    """
    task = get_task(name)
    return Env(task), make_params(params or task.default_params, **overrides)


def uniform_start(key: jax.Array, low, high, params: EnvParams) -> CartPoleState:
    """A CartPoleState with each field drawn from U(low[i], high[i])."""
    del params
    low, high = jnp.asarray(low, float), jnp.asarray(high, float)
    u = jax.random.uniform(key, (4,), dtype=low.dtype, minval=low, maxval=high)
    return CartPoleState(u[0], u[1], u[2], u[3])


def _outside_limits(params: EnvParams, s) -> jax.Array:
    return (jnp.abs(s.x) > params.x_limit) | (jnp.abs(s.theta) > params.theta_limit)


def _continuous_force(params: EnvParams, action):
    return params.force_max * jnp.clip(action, -1.0, 1.0)


def _gymnasium_start(key, params):
    return uniform_start(key, [-0.05] * 4, [0.05] * 4, params)


def _gymnasium_host_start(np_random: np.random.Generator, params: EnvParams) -> np.ndarray:
    # Exactly as Gymnasium's `CartPoleEnv.reset` draws it, so seeds give Gymnasium's starts.
    del params
    return np_random.uniform(low=-0.05, high=0.05, size=(4,))


def _limit_high(params: EnvParams) -> list[float]:
    # Twice the termination limits, as Gymnasium's CartPole: the observation an episode
    # ends on lies past the limit but still inside the space.
    x_limit = float(np.max(params.x_limit))
    theta_limit = float(np.max(params.theta_limit))
    return [2 * x_limit, np.inf, 2 * theta_limit, np.inf]


# --- balance: the article's world and task ----------------------------------------------


def _balance_reward(params, state, force, next_state):
    # The article's smooth reward: d reward / d theta and d reward / d force exist everywhere
    # but at force = 0, which is what an analytic policy gradient needs.
    del params, state
    return sincos(next_state.theta)[1] - 0.01 * jnp.abs(force)


BALANCE = register(
    Task(
        name="balance",
        default_params=EnvParams(
            gravity=9.81,
            cart_mass=0.5,
            pole_mass=0.1,
            pole_half_length=2.0,
            force_max=18.0,
            dt=0.01,
            x_limit=2.4,
            theta_limit=0.209,
            integrator="semi_implicit",
            max_steps=500,
        ),
        num_actions=0,
        obs_size=4,
        force=_continuous_force,
        observation=state_vector,
        reward=_balance_reward,
        terminated=_outside_limits,
        sample_start=_gymnasium_start,
        obs_high=_limit_high,
        host_start=_gymnasium_host_start,
        solved=(("success", 0.99),),
        compare_lqr=True,
    )
)


# --- swingup: the differentiable-RL benchmark (DiffRL's constants) ----------------------


def _wrap_angle(theta):
    return theta - 2.0 * math.pi * jnp.round(theta / (2.0 * math.pi))


def _swingup_obs(state):
    sin, cos = sincos(state.theta)
    return jnp.stack([state.x, state.x_dot, sin, cos, state.theta_dot], axis=-1)


def _swingup_reward(params, state, force, next_state):
    del params, state, force
    s = next_state
    return -(_wrap_angle(s.theta) ** 2 + 0.1 * s.theta_dot**2 + 0.05 * s.x**2 + 0.1 * s.x_dot**2)


def _swingup_start(key, params):
    del params
    u = jax.random.uniform(key, (4,), dtype=jnp.asarray(0.0).dtype) - 0.5
    return CartPoleState(math.pi * u[0], 0.5 * u[1], math.pi + math.pi * u[2], 0.5 * u[3])


def _never(params, next_state):
    del params
    return jnp.zeros(jnp.shape(next_state.x), bool)


# Swing-up succeeds when the pole is held up, not when the episode lasts (nothing
# terminates it): over the episode's last second (60 steps of 1/60 s) the pole stays within
# the classic cart-pole's 12 degrees of upright (params.theta_limit, the angle at which
# CartPole-v1 and balance fail) with the cart inside the track (|x| <= params.x_limit). A
# pole that swings through upright crosses those 24 degrees in a few steps; one held there
# for a second is balanced.
SWINGUP_HOLD_STEPS = 60


def _swingup_success(params, states) -> jax.Array:
    last = jax.tree.map(lambda leaf: leaf[-SWINGUP_HOLD_STEPS:], states)
    upright = jnp.cos(last.theta) >= jnp.cos(params.theta_limit)
    inside = jnp.abs(last.x) <= params.x_limit
    return jnp.all(upright & inside, axis=0)


def _swingup_high(params: EnvParams) -> list[float]:
    # The track's walls are soft (the cart can pass x_limit), so x is unbounded.
    del params
    return [np.inf, np.inf, 1.0, 1.0, np.inf]


SWINGUP = register(
    Task(
        name="swingup",
        default_params=EnvParams(
            gravity=9.81,
            cart_mass=1.0,
            pole_mass=10.0,
            pole_half_length=0.5,
            pole_inertia=1.0,
            force_max=1000.0,
            dt=1.0 / 60.0,
            substeps=4,
            x_limit=4.0,
            track_stiffness=1e4,
            track_damping=1e4,
            integrator="semi_implicit",
            max_steps=240,
        ),
        num_actions=0,
        obs_size=5,
        force=_continuous_force,
        observation=_swingup_obs,
        reward=_swingup_reward,
        terminated=_never,
        sample_start=_swingup_start,
        obs_high=_swingup_high,
        success=_swingup_success,
        # The energy-pumping + LQR reference scores about -450 (REFERENCES.md).
        solved=(("success", 0.95), ("return_mean", -450.0)),
    )
)


# --- cartpole_v1: Gymnasium's CartPole-v1, exactly --------------------------------------


def _discrete_force(params, action):
    # Action 1 pushes +force_max, action 0 pushes -force_max (Gymnasium's convention). An
    # integer outside {0, 1} is clipped to it (jitted code cannot refuse a value, as
    # Gymnasium's assert does): 5 pushes right, -7 left. A float action a is the relaxed
    # force_max * (2a - 1), differentiable in a (gradient-based methods on the discrete task).
    if jnp.issubdtype(jnp.result_type(action), jnp.integer):
        action = jnp.clip(action, 0, 1)
    return params.force_max * (2.0 * action - 1.0)


def _one(params, state, force, next_state):
    del params, state, force
    return jnp.ones(jnp.shape(next_state.x), jnp.asarray(0.0).dtype)


CARTPOLE_V1 = register(
    Task(
        name="cartpole_v1",
        default_params=EnvParams(),
        num_actions=2,
        obs_size=4,
        force=_discrete_force,
        observation=state_vector,
        reward=_one,
        terminated=_outside_limits,
        sample_start=_gymnasium_start,
        obs_high=_limit_high,
        host_start=_gymnasium_host_start,
        solved=(("return_mean", 475.0),),  # Gymnasium's reward threshold for CartPole-v1
    )
)
