"""The registered tasks and the task registry.

`balance` is the world and task of the article "Building a Differentiable Cart-Pole World
in JAX"; `swingup` is DiffRL's cart-pole swing-up; `cartpole_v1` is Gymnasium's CartPole-v1;
`inverted_pendulum_v5` models MuJoCo's cart-pole, Gymnasium's InvertedPendulum-v5;
`inverted_double_pendulum_v5` is the double pendulum on a cart (`rlcart.systems.
double_pendulum`), Gymnasium's InvertedDoublePendulum-v5; `double_swingup` brings that
double pendulum up from hanging.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from rlcart.env import Env, Task
from rlcart.math import sincos
from rlcart.params import EnvParams
from rlcart.physics import CartPoleState, state_vector
from rlcart.systems import double_pendulum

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
    return Env(task), task.system.make_params(params or task.default_params, **overrides)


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


GYMNASIUM_START = 0.05  # CartPole-v1 starts every coordinate from U(-0.05, 0.05)


def _gymnasium_start(key, params):
    return uniform_start(key, [-GYMNASIUM_START] * 4, [GYMNASIUM_START] * 4, params)


def _gymnasium_host_start(np_random: np.random.Generator, params: EnvParams) -> np.ndarray:
    # Exactly as Gymnasium's `CartPoleEnv.reset` draws it, so seeds give Gymnasium's starts.
    del params
    return np_random.uniform(low=-GYMNASIUM_START, high=GYMNASIUM_START, size=(4,))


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
    return jnp.zeros(jnp.shape(next_state.time), bool)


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
        # The reference: energy pumping (Astrom & Furuta, Automatica 2000) with an LQR catch
        # scores about -450 on these starts (a NumPy re-implementation); doing nothing -1950.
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


# --- inverted_pendulum_v5: MuJoCo's cart-pole (Gymnasium's InvertedPendulum-v5) ---------

# The constants of Gymnasium's inverted_pendulum.xml as MuJoCo compiles it (density 1000):
# a 0.2 m capsule cart of radius 0.1 and a 0.6 m capsule pole of radius 0.049 whose far end
# is 1 mm off the hinge's vertical, damping 1 on both joints, a slider limited to +-1 m,
# gear 100 with ctrl in [-3, 3], RK4 at 0.02 s with 2 frames per step. Read from
# `mujoco.MjModel` (body_mass, body_inertia, body_ipos, dof_damping) by
# rlcart.adapters.mujoco.model_params; tests/test_mujoco.py checks them against the model,
# and docs/sim2sim.md compares the two simulators.
MUJOCO_CTRL_MAX = 3.0  # InvertedPendulum-v5's action space is [-3, 3]; rlcart's is [-1, 1]
MUJOCO_GEAR = 100.0  # newtons per unit of MuJoCo's action


def _pendulum_obs(state):
    # MuJoCo's order: positions, then velocities.
    return jnp.stack([state.x, state.theta, state.x_dot, state.theta_dot], axis=-1)


def _pendulum_reward(params, state, force, next_state):
    # MuJoCo scores 1 per step alive; for gradients the reward is its smooth relative: the
    # pole's height, less a cost on the cart's distance from the centre (the slider ends at
    # +-1 m) and on the force.
    del params, state
    s = next_state
    ctrl = force / (MUJOCO_GEAR * MUJOCO_CTRL_MAX)
    return sincos(s.theta)[1] - 0.1 * s.x**2 - 0.01 * ctrl**2


def _pendulum_start(key, params):
    # MuJoCo's reset: each of qpos, qvel is U(-0.01, 0.01) around 0.
    return uniform_start(key, [-0.01] * 4, [0.01] * 4, params)


def _pole_fallen(params, next_state):
    # MuJoCo's InvertedPendulum-v5 ends an episode at |theta| > 0.2 only; the slider's limit
    # is a soft constraint (limit_*), not a termination.
    return jnp.abs(next_state.theta) > params.theta_limit


def _pendulum_high(params: EnvParams) -> list[float]:
    del params
    return [np.inf] * 4  # as MuJoCo's observation space


INVERTED_PENDULUM_V5 = register(
    Task(
        name="inverted_pendulum_v5",
        default_params=EnvParams(
            gravity=9.81,
            cart_mass=10.47197551196598,
            pole_mass=5.018591641363306,
            pole_half_length=0.3000004166663773,  # hinge to the pole's centre of mass
            pole_inertia=0.1887497668730885,  # about the centre of mass
            pole_tilt=0.0016666651234593622,  # atan2(0.0005, 0.3)
            cart_damping=1.0,
            pole_friction=1.0,  # viscous, N m s
            force_max=MUJOCO_GEAR * MUJOCO_CTRL_MAX,  # rlcart's action 1 is MuJoCo's 3
            dt=0.04,
            substeps=2,
            integrator="rk4",
            x_limit=1.0,
            # MuJoCo's soft slider limit: its margin, solref and solimp (MuJoCo's defaults)
            # and the slider's dof_invweight0, as adapters.mujoco.model_params reads them.
            limit_margin=0.0,
            limit_timeconst=0.02,
            limit_dampratio=1.0,
            limit_d0=0.9,
            limit_dwidth=0.95,
            limit_width=0.001,
            limit_midpoint=0.5,
            limit_power=2.0,
            limit_invweight=0.08367433805859587,
            theta_limit=0.2,
            max_steps=1000,
        ),
        num_actions=0,
        obs_size=4,
        force=_continuous_force,
        observation=_pendulum_obs,
        reward=_pendulum_reward,
        terminated=_pole_fallen,
        sample_start=_pendulum_start,
        obs_high=_pendulum_high,
        solved=(("success", 0.99),),
    )
)


# --- inverted_double_pendulum_v5: Gymnasium's InvertedDoublePendulum-v5 (MuJoCo) -----------


def _double_force(params, action):
    del params
    return double_pendulum.force(action)


def _double_reward(params, state, force, next_state):
    # Gymnasium's reward as it is, alive bonus included: returns compare with published ones.
    del state, force
    done = double_pendulum.terminated(params, next_state)
    return double_pendulum.reward(params, next_state, done)


def _double_start(key, params):
    return double_pendulum.sample_start(key, jnp.result_type(params.dt))


INVERTED_DOUBLE_PENDULUM_V5 = register(
    Task(
        name="inverted_double_pendulum_v5",
        default_params=double_pendulum.DoublePendulumParams(),
        num_actions=0,
        obs_size=double_pendulum.OBS_SIZE,
        force=_double_force,
        observation=double_pendulum.observation,
        reward=_double_reward,
        terminated=double_pendulum.terminated,
        sample_start=_double_start,
        # Gymnasium's reward_threshold, with 99% of the episodes lasting their 1,000 steps:
        # a mean of 9,100 alone lets 3% of them fall (they then score it in MuJoCo too).
        solved=(("return_mean", 9100.0), ("success", 0.99)),
        system=double_pendulum.SYSTEM,
    )
)


# --- double_swingup: the double pendulum from hanging to both poles upright --------------


def _double_swingup_reward(params, state, force, next_state):
    del state, force
    return double_pendulum.swingup_reward(params, next_state)


def _double_hanging(key, params):
    return double_pendulum.hanging_start(key, jnp.result_type(params.dt))


def _double_swingup_success(params, states):
    del params
    return double_pendulum.swingup_success(states)


# MuJoCo's double pendulum (its 1 m slider, 500 N motor and soft limit) started hanging, for
# 5 s (100 steps of 50 ms) with no termination. Success: both poles held within 0.1 rad of
# upright over the last second.
DOUBLE_SWINGUP = register(
    Task(
        name="double_swingup",
        default_params=double_pendulum.DoublePendulumParams(max_steps=100),
        num_actions=0,
        obs_size=double_pendulum.OBS_SIZE,
        force=_double_force,
        observation=double_pendulum.observation,
        reward=_double_swingup_reward,
        terminated=_never,
        sample_start=_double_hanging,
        success=_double_swingup_success,
        solved=(("success", 0.9),),
        system=double_pendulum.SYSTEM,
    )
)
