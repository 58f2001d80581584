"""The cart-pole: Gymnasium's analytic model, generalised, and its tasks.

State convention: `[x, x_dot, theta, theta_dot]`, theta = 0 upright, theta > 0 leaning
towards +x; a positive force pushes the cart towards +x.

The accelerations are Gymnasium's (Barto, Sutton & Anderson 1983), generalised as in
Florian (2007): Coulomb cart friction with the sign of the normal force, viscous pivot
friction, and a pole whose inertia about its centre of mass is `I` (the factor 4/3 becomes
1 + I / (m_p l^2)); and further viscous cart damping (a force -b x_dot on the cart) and a
centre of mass `pole_tilt` radians off the pole's axis (the trigonometric terms take theta +
tilt), the two terms MuJoCo's InvertedPendulum-v5 adds. With no friction, no damping, no
tilt and a uniform rod they are exactly Gymnasium's. The track's ends are either
terminations (the tasks' x_limit), a Hunt-Crossley wall (`track_stiffness`) or MuJoCo's soft
slider limit (`limit_*`, `rlcart.systems.slider_limit`), as InvertedPendulum-v5's.

Every float field of `CartPoleParams` is a leaf: it can be differentiated (system
identification), vmapped (domain randomisation) or swept without a recompile. Fields that
fix the shape of the computation (the integrator, the number of substeps, the episode
length) are static. Derived quantities (total mass, the rod's inertia) are computed in the
step, never stored.

The tasks (registered when this module is imported): `balance`, the world and task of the
article "Building a Differentiable Cart-Pole World in JAX"; `swingup`, DiffRL's cart-pole
swing-up; `cartpole_v1`, Gymnasium's CartPole-v1; `inverted_pendulum_v5`, MuJoCo's
cart-pole, Gymnasium's InvertedPendulum-v5.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rlcart.env import Task, never_terminated
from rlcart.math import sincos
from rlcart.systems import System, check_values, slider_limit
from rlcart.systems.integrators import integrate
from rlcart.tasks import register


@struct.dataclass
class CartPoleParams:
    """Physics and task constants. Defaults are Gymnasium's CartPole-v1.

    The pole's centre of mass is `pole_half_length` from the pivot. `pole_inertia` is its
    inertia about the centre of mass; `None` means a uniform rod (m l^2 / 3), which follows
    `pole_mass` and `pole_half_length` when either changes.

    Optional physics terms (`pole_inertia`, `pole_tilt`, `cart_friction`, `cart_damping`,
    `pole_friction`, `track_stiffness`, `track_damping`, and the slider limit's `limit_*`)
    are `None` by default: the term is absent (for the tilt, friction, damping and wall
    terms exactly as if the coefficient were 0) and costs nothing. A number
    switches the term on and makes it a differentiable leaf; 0.0 gives the same trajectory as
    `None`, so system identification can start from 0.0.
    """

    gravity: Any = 9.8
    cart_mass: Any = 1.0
    pole_mass: Any = 0.1
    pole_half_length: Any = 0.5
    pole_inertia: Any = None
    # Angle (rad) of the pole's centre of mass off its axis, in the direction of theta: the
    # pole balances at theta = -pole_tilt (MuJoCo's InvertedPendulum-v5: 0.5 mm in 0.3 m).
    pole_tilt: Any = None
    cart_friction: Any = None  # Coulomb coefficient of the cart on the track (Florian 2007)
    cart_damping: Any = None  # viscous damping of the cart on the track, N s/m
    pole_friction: Any = None  # viscous coefficient at the pivot, N m s
    # Velocity scale (m/s) of the smooth sign tanh(v / eps) in the Coulomb term. Stick phases
    # are stiff at rate ~ mu g / eps: keep eps above about mu * g * dt / 2 for stability.
    friction_smoothing: Any = 0.01
    force_max: Any = 10.0  # newtons for an action of magnitude 1
    dt: Any = 0.02  # seconds per env step (all substeps together)
    x_limit: Any = 2.4  # termination (or soft wall) position, metres
    theta_limit: Any = 12 * 2 * math.pi / 360  # termination angle, radians
    track_stiffness: Any = None  # soft wall beyond |x| > x_limit, N/m
    track_damping: Any = None  # soft wall damping per metre of penetration, N s/m^2
    # MuJoCo's soft slider limit at +-x_limit (rlcart.systems.slider_limit: the margin,
    # solref (timeconst, dampratio), solimp (d0, dwidth, width, midpoint, power) and the
    # slider's dof_invweight0): on when these are numbers, all of them; None: off.
    limit_margin: Any = None
    limit_timeconst: Any = None
    limit_dampratio: Any = None
    limit_d0: Any = None
    limit_dwidth: Any = None
    limit_width: Any = None
    limit_midpoint: Any = None
    limit_power: Any = None
    limit_invweight: Any = None
    integrator: str = struct.field(pytree_node=False, default="euler")
    substeps: int = struct.field(pytree_node=False, default=1)
    max_steps: int = struct.field(pytree_node=False, default=500)


FIELD_NAMES = tuple(f.name for f in dataclasses.fields(CartPoleParams))
# The fields that fix the computation's shape: not leaves, so never traced or randomized.
STATIC_FIELDS = tuple(
    f.name for f in dataclasses.fields(CartPoleParams) if not f.metadata.get("pytree_node", True)
)

# Fields that must be strictly positive, and fields that must be >= 0.
_POSITIVE = (
    "cart_mass",
    "pole_mass",
    "pole_half_length",
    "dt",
    "x_limit",
    "theta_limit",
    *slider_limit.POSITIVE,
)
_NON_NEGATIVE = (
    "gravity",
    "pole_inertia",
    "cart_friction",
    "cart_damping",
    "pole_friction",
    "force_max",
    "track_stiffness",
    "track_damping",
    "friction_smoothing",
    *(name for name in slider_limit.FIELDS if name not in slider_limit.POSITIVE),
)


def validate(params: CartPoleParams) -> CartPoleParams:
    """Check every concrete value of `params`; raise ValueError naming the bad field.

    Values that are tracers (inside `jit`, `grad` or `vmap`) are skipped: validation is for
    the host, before anything is compiled. None is an absent term, for every field.
    """
    limit = {name: getattr(params, name) for name in slider_limit.FIELDS}
    if any(v is not None for v in limit.values()) and any(v is None for v in limit.values()):
        unset = [name for name, v in limit.items() if v is None]
        raise ValueError(
            f"CartPoleParams.{unset[0]}=None while other limit_* fields are set; the slider "
            f"limit needs all of {', '.join(slider_limit.FIELDS)} as numbers, or all None"
        )
    return check_values(
        params, positive=_POSITIVE, non_negative=_NON_NEGATIVE, optional=FIELD_NAMES
    )


@struct.dataclass
class CartPoleState:
    """The physical state; each field is an array of the same shape (scalar for one env)."""

    x: jax.Array
    x_dot: jax.Array
    theta: jax.Array
    theta_dot: jax.Array


@struct.dataclass
class CartPoleEnvState:
    """One env's state (or a batch: every field with the same leading shape): the physical
    state's fields and `time`, the steps taken in the current episode."""

    x: jax.Array
    x_dot: jax.Array
    theta: jax.Array
    theta_dot: jax.Array
    time: jax.Array

    @classmethod
    def from_physics(cls, s: CartPoleState, time=0) -> CartPoleEnvState:
        """An env state at `time` (default 0) from a physical state."""
        return cls(s.x, s.x_dot, s.theta, s.theta_dot, jnp.zeros_like(s.x, jnp.int32) + time)

    def physics(self) -> CartPoleState:
        return CartPoleState(self.x, self.x_dot, self.theta, self.theta_dot)


def state_vector(state) -> jax.Array:
    """[..., 4] array [x, x_dot, theta, theta_dot] of any object with those fields."""
    return jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot], axis=-1)


def from_vector(x) -> CartPoleState:
    """The physical state of a [..., 4] `state_vector`."""
    return CartPoleState(*jnp.moveaxis(jnp.asarray(x), -1, 0))


def inertia_factor(params: CartPoleParams):
    """1 + I / (m_p l^2): 4/3 for a uniform rod, the default when `pole_inertia` is None."""
    if params.pole_inertia is None:
        return 4.0 / 3.0
    return 1.0 + params.pole_inertia / (params.pole_mass * params.pole_half_length**2)


def _wall_force(params: CartPoleParams, x, x_dot):
    """Soft track limits beyond |x| > x_limit: a Hunt-Crossley contact, -k d - c |d| x_dot
    for penetration d, so the force is continuous where contact begins."""
    if params.track_stiffness is None:
        return 0.0
    over = jnp.maximum(x - params.x_limit, 0.0) - jnp.maximum(-x - params.x_limit, 0.0)
    force = -params.track_stiffness * over
    if params.track_damping is not None:
        force = force - params.track_damping * jnp.abs(over) * x_dot
    return force


def _com_angle(params: CartPoleParams, theta):
    """The angle of the pole's centre of mass from upright: theta + pole_tilt."""
    return theta if params.pole_tilt is None else theta + params.pole_tilt


def accelerations(params: CartPoleParams, state, force, limit_gains=None):
    """(x_ddot, theta_ddot) for `state` (any object with x, x_dot, theta, theta_dot fields)
    under `force` newtons on the cart, with the slider limit's force when `limit_*` are set
    (`limit_gains`: `slider_limit.gains(params)`, computed here when None); all arrays
    broadcast together.
    """
    x_ddot, theta_ddot, cos = _free_accelerations(params, state, force)
    if params.limit_invweight is None:
        return x_ddot, theta_ddot
    # M^-1's first column, the accelerations per newton on the slider: (k, -cos / l) / det
    # with det = k (m_c + m_p) - m_p cos^2 (the rigid bodies' mass matrix over m_p l^2).
    m_p, l = params.pole_mass, params.pole_half_length
    k = inertia_factor(params)
    det = k * (params.cart_mass + m_p) - m_p * cos * cos
    inverse = (k / det, -cos / (l * det))
    limit_gains = slider_limit.gains(params) if limit_gains is None else limit_gains
    f = slider_limit.force(params, limit_gains, state.x, state.x_dot, inverse[0], x_ddot)
    return x_ddot + inverse[0] * f, theta_ddot + inverse[1] * f


def _free_accelerations(params: CartPoleParams, state, force):
    """(x_ddot, theta_ddot, cos of the centre of mass's angle) without the slider limit."""
    g, m_p, l = params.gravity, params.pole_mass, params.pole_half_length
    total_mass = params.cart_mass + m_p
    pole_ml = m_p * l
    k = inertia_factor(params)
    sin, cos = sincos(_com_angle(params, state.theta))
    theta_dot_sq = state.theta_dot * state.theta_dot
    force = force + _wall_force(params, state.x, state.x_dot)
    if params.cart_damping is not None:
        force = force - params.cart_damping * state.x_dot
    pivot = (
        0.0 if params.pole_friction is None else params.pole_friction * state.theta_dot / pole_ml
    )

    def theta_acc(s_c):
        # s_c = mu_c * sgn(N_c * x_dot); with s_c = 0 this is Gymnasium's expression.
        temp = (force + pole_ml * theta_dot_sq * (sin + s_c * cos)) / total_mass
        num = g * sin - cos * temp + s_c * g * cos - pivot
        return num / (l * (k - m_p * cos * (cos - s_c) / total_mass)), temp

    if params.cart_friction is None:
        theta_ddot, temp = theta_acc(0.0)
        x_ddot = temp - pole_ml * theta_ddot * cos / total_mass
        return x_ddot, theta_ddot, cos

    # Florian's procedure: assume the normal force N_c is positive, solve, and solve again
    # with the other sign where N_c came out negative.
    s_c = params.cart_friction * jnp.tanh(state.x_dot / params.friction_smoothing)  # smooth sign
    theta_ddot, _ = theta_acc(s_c)
    normal = total_mass * g - pole_ml * (theta_ddot * sin + theta_dot_sq * cos)
    s_c = jnp.where(normal < 0.0, -s_c, s_c)
    theta_ddot, _ = theta_acc(s_c)
    normal = total_mass * g - pole_ml * (theta_ddot * sin + theta_dot_sq * cos)
    x_ddot = (force + pole_ml * (theta_dot_sq * sin - theta_ddot * cos) - normal * s_c) / total_mass
    return x_ddot, theta_ddot, cos


def step(params: CartPoleParams, state, force):
    """Advance `state` by `params.dt` (in `params.substeps` equal substeps of
    `params.integrator`, `rlcart.systems.integrators`) under a constant `force` in newtons.
    `state` is a `CartPoleState` or anything with the same four fields and `.replace` (the
    env state keeps its other fields); arrays broadcast together. This is the article's
    `cartpole_dynamics(state, force)` with the constants in `params`.
    """
    limit_gains = None if params.limit_invweight is None else slider_limit.gains(params)

    def accel(q, v):
        s = CartPoleState(q[0], v[0], q[1], v[1])
        return accelerations(params, s, force, limit_gains), None

    (x, theta), (x_dot, theta_dot), _ = integrate(
        accel,
        (state.x, state.theta),
        (state.x_dot, state.theta_dot),
        params.dt,
        params.substeps,
        params.integrator,
    )
    return state.replace(x=x, x_dot=x_dot, theta=theta, theta_dot=theta_dot)


def energy(params: CartPoleParams, state):
    """Total mechanical energy (J): cart and pole kinetic energy plus the pole's potential
    energy above the pivot. Conserved with no force, no friction, no damping and no wall.
    """
    m_p, l = params.pole_mass, params.pole_half_length
    total_mass = params.cart_mass + m_p
    pivot_inertia = m_p * l**2 * inertia_factor(params)
    cos = jnp.cos(_com_angle(params, state.theta))
    kinetic = (
        0.5 * total_mass * state.x_dot**2
        + m_p * l * state.x_dot * state.theta_dot * cos
        + 0.5 * pivot_inertia * state.theta_dot**2
    )
    return kinetic + m_p * params.gravity * l * cos


def _size(state) -> jax.Array:
    return jnp.abs(state.x) + jnp.abs(state.x_dot) + jnp.abs(state.theta) + jnp.abs(state.theta_dot)


def _drawing_sizes(params: CartPoleParams) -> dict:
    return {
        "pole_length": (2.0 * np.asarray(params.pole_half_length), "params.pole_half_length"),
        "pole2_length": (0.0, "no second pole"),
        "force_max": (params.force_max, "params.force_max"),
        "x_limit": (params.x_limit, "params.x_limit"),
    }


def _drawing_pose(state) -> tuple[tuple, dict]:
    batch_shape = np.shape(state.x)
    if np.shape(state.theta) != batch_shape:
        raise ValueError(
            f"render: state.x has shape {batch_shape} but state.theta has shape "
            f"{np.shape(state.theta)}; every field must have the same batch shape"
        )
    pose = {"x": (state.x, "state.x"), "theta": (state.theta, "state.theta")}
    return batch_shape, pose | {"theta2": (0.0, "no second pole")}


SYSTEM = System(
    name="cartpole",
    params_cls=CartPoleParams,
    state_cls=CartPoleEnvState,
    step=step,
    size=_size,
    validate=validate,
    vector=state_vector,
    from_vector=from_vector,
    drawing_sizes=_drawing_sizes,
    drawing_pose=_drawing_pose,
)


# --- the tasks' shared pieces ----------------------------------------------------------


def uniform_start(key: jax.Array, low, high, params: CartPoleParams) -> CartPoleState:
    """A CartPoleState with each field drawn from U(low[i], high[i])."""
    del params
    low, high = jnp.asarray(low, float), jnp.asarray(high, float)
    u = jax.random.uniform(key, (4,), dtype=low.dtype, minval=low, maxval=high)
    return CartPoleState(u[0], u[1], u[2], u[3])


def _outside_limits(params: CartPoleParams, s) -> jax.Array:
    return (jnp.abs(s.x) > params.x_limit) | (jnp.abs(s.theta) > params.theta_limit)


def _continuous_force(params: CartPoleParams, action):
    return params.force_max * jnp.clip(action, -1.0, 1.0)


GYMNASIUM_START = 0.05  # CartPole-v1 starts every coordinate from U(-0.05, 0.05)


def _gymnasium_start(key, params):
    return uniform_start(key, [-GYMNASIUM_START] * 4, [GYMNASIUM_START] * 4, params)


def _gymnasium_host_start(np_random: np.random.Generator, params: CartPoleParams) -> np.ndarray:
    # Exactly as Gymnasium's `CartPoleEnv.reset` draws it, so seeds give Gymnasium's starts.
    del params
    return np_random.uniform(low=-GYMNASIUM_START, high=GYMNASIUM_START, size=(4,))


def _limit_high(params: CartPoleParams) -> list[float]:
    # Twice the termination limits, as Gymnasium's CartPole: the observation an episode
    # ends on lies past the limit but still inside the space.
    x_limit = float(np.max(params.x_limit))
    theta_limit = float(np.max(params.theta_limit))
    return [2 * x_limit, np.inf, 2 * theta_limit, np.inf]


# --- balance: the article's world and task ----------------------------------------------


def _balance_reward(params, state, force, next_state):
    """cos theta - 0.01 |F| (F in newtons): the article's smooth reward, whose derivatives
    in theta and F exist everywhere but at F = 0, as an analytic policy gradient needs."""
    del params, state
    return sincos(next_state.theta)[1] - 0.01 * jnp.abs(force)


BALANCE = register(
    Task(
        name="balance",
        gym_id="rlcart/Balance-v0",
        system=SYSTEM,
        default_params=CartPoleParams(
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
    """-(theta^2 + 0.1 theta_dot^2 + 0.05 x^2 + 0.1 x_dot^2), theta wrapped to [-pi, pi]:
    DiffRL's swing-up cost."""
    del params, state, force
    s = next_state
    return -(_wrap_angle(s.theta) ** 2 + 0.1 * s.theta_dot**2 + 0.05 * s.x**2 + 0.1 * s.x_dot**2)


def _swingup_start(key, params):
    del params
    u = jax.random.uniform(key, (4,), dtype=jnp.asarray(0.0).dtype) - 0.5
    return CartPoleState(math.pi * u[0], 0.5 * u[1], math.pi + math.pi * u[2], 0.5 * u[3])


# Swing-up succeeds when the pole is held up, not when the episode lasts (nothing
# terminates it): over the episode's last second (60 steps of 1/60 s) the pole stays within
# the classic cart-pole's 12 degrees of upright (params.theta_limit, the angle at which
# CartPole-v1 and balance fail) with the cart inside the track (|x| <= params.x_limit). A
# pole that swings through upright crosses those 24 degrees in a few steps; one held there
# for a second is balanced.
SWINGUP_HOLD_STEPS = 60


def _swingup_success(params, states) -> jax.Array:
    """[N]: the pole within theta_limit of upright and the cart within x_limit through the
    episode's last second. Over its last SWINGUP_HOLD_STEPS steps, from the states [T, N]
    after each step."""
    last = jax.tree.map(lambda leaf: leaf[-SWINGUP_HOLD_STEPS:], states)
    upright = jnp.cos(last.theta) >= jnp.cos(params.theta_limit)
    inside = jnp.abs(last.x) <= params.x_limit
    return jnp.all(upright & inside, axis=0)


def _swingup_high(params: CartPoleParams) -> list[float]:
    # The track's walls are soft (the cart can pass x_limit), so x is unbounded.
    del params
    return [np.inf, np.inf, 1.0, 1.0, np.inf]


SWINGUP = register(
    Task(
        name="swingup",
        gym_id="rlcart/SwingUp-v0",
        system=SYSTEM,
        default_params=CartPoleParams(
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
        terminated=never_terminated,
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
    """1 per step: Gymnasium's CartPole-v1."""
    del params, state, force
    return jnp.ones(jnp.shape(next_state.x), jnp.asarray(0.0).dtype)


CARTPOLE_V1 = register(
    Task(
        name="cartpole_v1",
        gym_id="rlcart/CartPole-v1",
        system=SYSTEM,
        default_params=CartPoleParams(),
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
    """cos theta - 0.1 x^2 - 0.01 u^2 (u MuJoCo's action, in [-3, 3]): MuJoCo scores 1 per
    step alive; for gradients the reward is its smooth relative, the pole's height less a
    cost on the cart's distance from the centre (the slider ends at +-1 m) and the force."""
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


def _pendulum_high(params: CartPoleParams) -> list[float]:
    del params
    return [np.inf] * 4  # as MuJoCo's observation space


INVERTED_PENDULUM_V5 = register(
    Task(
        name="inverted_pendulum_v5",
        gym_id="rlcart/InvertedPendulum-v5",
        system=SYSTEM,
        default_params=CartPoleParams(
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
