"""Two poles on a cart: the model of MuJoCo's InvertedDoublePendulum-v5 (Gymnasium 1.4).

Generalised coordinates as MuJoCo's qpos and qvel: q = [x, theta1, theta2], theta1 pole 1's
angle from upright and theta2 pole 2's angle relative to pole 1 (both positive leaning
towards +x), v = dq/dt. Pole 1 hinges on the cart; pole 2 hinges `pole1_length` up pole 1.
Each pole is a rigid body: its mass, its centre of mass `pole*_com` from its own hinge, its
inertia about that centre (about the hinges' axis). The equations are Lagrange's,

    M(q) dv/dt = sum_i m_i J_i(q)^T (g - dJ_i/dt v) + m_cart g_x e_x - damping * v + force e_x

with J_i the Jacobian of body i's centre of mass, M = sum_i (m_i J_i^T J_i + I_i j_i^T j_i)
(j_i the body's angular-velocity row) and g = (gravity_x, -gravity): MuJoCo's gravity is
(1e-5, 0, -9.81). `force` is the slider's force in newtons (MuJoCo: gear 500 times the
action clipped to [-1, 1]). Every float field of `DoublePendulumParams` is a
differentiable leaf; `integrator` and `substeps` are static. The defaults are MuJoCo's:
5 RK4 steps of 0.01 s per env step (`adapters.mujoco.double_pendulum_params` reads them from
the compiled model), MuJoCo's soft slider limit (acting at |x| > 0.99) included.

The tasks (registered when this module is imported): `inverted_double_pendulum_v5`,
Gymnasium's InvertedDoublePendulum-v5, and `double_swingup`, from hanging to both poles
upright.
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
from rlcart.systems import System, check_values, slider_limit
from rlcart.systems.integrators import integrate
from rlcart.tasks import register


def capsule(radius: float, length: float, density: float = 1000.0) -> tuple[float, float]:
    """(mass, inertia about the centre across the axis) of a solid capsule: a cylinder of
    `length` with a hemisphere at each end, as MuJoCo derives them from a geom
    (inertiafromgeom). A hemisphere's inertia about its own centroid, 3 r / 8 from its flat
    face, is 83/320 m r^2."""
    cylinder = density * math.pi * radius**2 * length
    cap = density * 2.0 / 3.0 * math.pi * radius**3
    offset = length / 2 + 3 * radius / 8
    inertia = cylinder * (3 * radius**2 + length**2) / 12
    inertia += 2 * (83 / 320 * cap * radius**2 + cap * offset**2)
    return cylinder + 2 * cap, inertia


# MuJoCo's XML: poles are capsules of radius 0.045 and 0.6 m, the cart one of 0.1 and 0.2 m.
POLE_MASS, POLE_INERTIA = capsule(0.045, 0.6)
CART_MASS = capsule(0.1, 0.2)[0]


@struct.dataclass
class DoublePendulumParams:
    """The double pendulum's constants (MuJoCo's InvertedDoublePendulum-v5 by default)."""

    cart_mass: Any = CART_MASS
    pole1_mass: Any = POLE_MASS
    pole2_mass: Any = POLE_MASS
    pole1_inertia: Any = POLE_INERTIA  # about the centre of mass, across the pole
    pole2_inertia: Any = POLE_INERTIA
    pole1_com: Any = 0.3  # m from the pole's own hinge to its centre of mass
    pole2_com: Any = 0.3
    pole1_length: Any = 0.6  # m from hinge 1 to hinge 2
    tip_length: Any = 0.6  # m from hinge 2 to pole 2's tip
    cart_damping: Any = 0.05  # N s/m on the slider
    hinge1_damping: Any = 0.05  # N m s/rad on each hinge
    hinge2_damping: Any = 0.05
    gravity: Any = 9.81
    gravity_x: Any = 1e-5  # MuJoCo's gravity has a component along the slider
    dt: Any = 0.05  # s per env step
    # MuJoCo's soft slider limit (a joint limit at +-x_limit with `limit_margin`, solref
    # (timeconst, dampratio), solimp (d0, dwidth, width, midpoint, power) and the slider's
    # dof_invweight0); x_limit None: no limit.
    x_limit: Any = 1.0
    limit_margin: Any = 0.01
    limit_timeconst: Any = 0.02
    limit_dampratio: Any = 1.0
    limit_d0: Any = 0.9
    limit_dwidth: Any = 0.95
    limit_width: Any = 0.001
    limit_midpoint: Any = 0.5
    limit_power: Any = 2.0
    limit_invweight: Any = 0.08467261918769675
    integrator: str = struct.field(pytree_node=False, default="rk4")
    substeps: int = struct.field(pytree_node=False, default=5)
    max_steps: int = struct.field(pytree_node=False, default=1000)  # Gymnasium's episode


# Fields that must be strictly positive; every other float field must be >= 0 (gravity_x
# may take any sign); x_limit None is no slider limit.
_POSITIVE = (
    "cart_mass",
    "pole1_mass",
    "pole2_mass",
    "pole1_length",
    "tip_length",
    "dt",
    *slider_limit.POSITIVE,
)
_NON_NEGATIVE = tuple(
    f.name
    for f in dataclasses.fields(DoublePendulumParams)
    if f.metadata.get("pytree_node", True) and f.name not in (*_POSITIVE, "gravity_x")
)


def validate(params: DoublePendulumParams) -> DoublePendulumParams:
    """Check every concrete value of `params`; raise ValueError naming the bad field.
    Tracers (inside jit, grad or vmap) are skipped."""
    return check_values(
        params, positive=_POSITIVE, non_negative=_NON_NEGATIVE, optional=("x_limit",)
    )


@struct.dataclass
class DoublePendulumState:
    """q = [..., 3] positions [x, theta1, theta2], v = [..., 3] their velocities.

    `sensed_q` and `limit_force`: where MuJoCo's derived quantities stand after a step,
    which Gymnasium's reward, termination and observation read: the positions of the
    step's last evaluation of the accelerations (for RK4 the last stage's, micrometres from
    q) and the slider limit's generalised force there (0 off the limit); None for a state
    that no step produced (q itself, and 0)."""

    q: jax.Array
    v: jax.Array
    sensed_q: jax.Array | None = None
    limit_force: jax.Array | None = None

    @classmethod
    def at(cls, q, v) -> DoublePendulumState:
        """A state as MuJoCo's reset or set_state leaves it, with every field set (so that
        it has a step's tree structure, e.g. for a lax.scan carry)."""
        q = jnp.asarray(q)
        return cls(q, jnp.asarray(v), q, jnp.zeros_like(q[..., 0]))

    def sensed(self) -> jax.Array:
        return self.q if self.sensed_q is None else self.sensed_q


def _angles(q):
    """sin and cos of the poles' absolute angles theta1 and theta1 + theta2."""
    phi1, phi2 = q[..., 1], q[..., 1] + q[..., 2]
    return jnp.sin(phi1), jnp.cos(phi1), jnp.sin(phi2), jnp.cos(phi2)


def _links(params: DoublePendulumParams):
    """The poles' masses, centres of mass and the hinges' distance."""
    return (
        params.pole1_mass,
        params.pole2_mass,
        params.pole1_com,
        params.pole2_com,
        params.pole1_length,
    )


def mass_matrix(params: DoublePendulumParams, q) -> jax.Array:
    """M(q): [..., 3, 3], symmetric positive definite."""
    m1, m2, c1, c2, length = _links(params)
    _, k1, _, k2 = _angles(q)
    cos2 = jnp.cos(q[..., 2])
    m_xx = jnp.zeros_like(k1) + params.cart_mass + m1 + m2
    m_x1 = m1 * c1 * k1 + m2 * (length * k1 + c2 * k2)
    m_x2 = m2 * c2 * k2
    m_22 = jnp.zeros_like(k1) + m2 * c2**2 + params.pole2_inertia
    m_12 = m_22 + m2 * length * c2 * cos2
    m_11 = m1 * c1**2 + params.pole1_inertia + m2 * (length**2 + 2 * length * c2 * cos2) + m_22
    rows = (
        jnp.stack([m_xx, m_x1, m_x2], -1),
        jnp.stack([m_x1, m_11, m_12], -1),
        jnp.stack([m_x2, m_12, m_22], -1),
    )
    return jnp.stack(rows, -2)


def generalized_forces(params: DoublePendulumParams, q, v, force) -> jax.Array:
    """The right-hand side of M dv/dt = f: gravity, the velocity-product terms, damping and
    the slider's force [..., 3]."""
    m1, m2, c1, c2, length = _links(params)
    g_x, g_z = params.gravity_x, -params.gravity
    s1, k1, s2, k2 = _angles(q)
    w1_sq = v[..., 1] ** 2
    w2_sq = (v[..., 1] + v[..., 2]) ** 2
    # m_i (g - dJ_i/dt v): the centres' gravity minus their centripetal accelerations.
    e1x = m1 * (g_x + c1 * s1 * w1_sq)
    e1z = m1 * (g_z + c1 * k1 * w1_sq)
    e2x = m2 * (g_x + length * s1 * w1_sq + c2 * s2 * w2_sq)
    e2z = m2 * (g_z + length * k1 * w1_sq + c2 * k2 * w2_sq)
    f_x = params.cart_mass * g_x + e1x + e2x + force - params.cart_damping * v[..., 0]
    f_1 = (
        c1 * (k1 * e1x - s1 * e1z)
        + (length * k1 + c2 * k2) * e2x
        - (length * s1 + c2 * s2) * e2z
        - params.hinge1_damping * v[..., 1]
    )
    f_2 = c2 * (k2 * e2x - s2 * e2z) - params.hinge2_damping * v[..., 2]
    return jnp.stack([f_x, f_1, f_2], -1)


def _solve_symmetric3(m, f):
    """(m^-1 f, m^-1's first column) for symmetric 3 x 3 matrices [..., 3, 3], by the
    adjugate (no LAPACK call)."""
    a, b, c = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    d, e, k = m[..., 1, 1], m[..., 1, 2], m[..., 2, 2]
    c00, c01, c02 = d * k - e * e, c * e - b * k, b * e - c * d
    c11, c12, c22 = a * k - c * c, b * c - a * e, a * d - b * b
    det = a * c00 + b * c01 + c * c02
    f0, f1, f2 = f[..., 0], f[..., 1], f[..., 2]
    out = (
        c00 * f0 + c01 * f1 + c02 * f2,
        c01 * f0 + c11 * f1 + c12 * f2,
        c02 * f0 + c12 * f1 + c22 * f2,
    )
    column = jnp.stack((c00, c01, c02), -1)
    return jnp.stack(out, -1) / det[..., None], column / det[..., None]


def _dynamics(params: DoublePendulumParams, q, v, force, gains=None):
    """(dv/dt, (q, the slider limit's generalised force)); `gains`: `slider_limit.gains`."""
    m = mass_matrix(params, q)
    free, inverse = _solve_symmetric3(m, generalized_forces(params, q, v, jnp.asarray(force)))
    if params.x_limit is None:
        return free, (q, jnp.zeros_like(q[..., 0]))
    gains = slider_limit.gains(params) if gains is None else gains
    # inverse: M^-1's first column, M^-1 e_x
    limit_force = slider_limit.force(
        params, gains, q[..., 0], v[..., 0], inverse[..., 0], free[..., 0]
    )
    return free + limit_force[..., None] * inverse, (q, limit_force)


def accelerations(params: DoublePendulumParams, q, v, force) -> jax.Array:
    """dv/dt [..., 3] under `force` newtons on the slider (and the soft slider limit);
    arrays broadcast together."""
    return _dynamics(params, q, v, force)[0]


def step(params: DoublePendulumParams, state: DoublePendulumState, force):
    """The state after `params.dt` (`params.substeps` steps of `params.integrator`) under a
    constant `force` newtons on the slider."""
    gains = None if params.x_limit is None else slider_limit.gains(params)
    q, v, (sensed, limit_force) = integrate(
        lambda q, v: _dynamics(params, q, v, force, gains),
        state.q,
        state.v,
        params.dt,
        params.substeps,
        params.integrator,
    )
    return DoublePendulumState(q, v, sensed, limit_force)


def state_vector(state: DoublePendulumState) -> jax.Array:
    """[..., 6]: [x, theta1, theta2, x_dot, theta1_dot, theta2_dot]."""
    return jnp.concatenate([state.q, state.v], -1)


def linearize(params: DoublePendulumParams, state: DoublePendulumState | None = None, force=0.0):
    """(A [6, 6], B [6, 1]) of one env step x' = A x + B u about (state, force): x the
    `state_vector`, u newtons on the slider. Default: both poles upright, at rest."""
    dtype = jnp.asarray(params.dt).dtype
    x0 = jnp.zeros(6, dtype) if state is None else state_vector(state)

    from rlcart.toolbox.control import linearize_step  # the toolbox builds on this module

    def one_step(x, u):
        return state_vector(step(params, DoublePendulumState.at(x[:3], x[3:]), u[0]))

    return linearize_step(one_step, x0, jnp.reshape(jnp.asarray(force, dtype), (1,)))


def lqr(params: DoublePendulumParams, q=None, r=None) -> tuple[jax.Array, jax.Array]:
    """(K [1, 6], P [6, 6]): discrete LQR about upright, u = -K state_vector newtons, for
    costs x'Qx + r u^2 (default Q = I and r = 1 / GEAR^2: a unit cost per unit action)."""
    from rlcart.toolbox.control import lqr_gain

    a, b = linearize(params)
    return lqr_gain(a, b, q, 1.0 / GEAR**2 if r is None else r)


def tip(params: DoublePendulumParams, q) -> tuple[jax.Array, jax.Array]:
    """(x, z) of pole 2's tip (MuJoCo's `tip` site); z = pole1_length + tip_length upright."""
    s1, k1, s2, k2 = _angles(q)
    x = q[..., 0] + params.pole1_length * s1 + params.tip_length * s2
    return x, params.pole1_length * k1 + params.tip_length * k2


def energy(params: DoublePendulumParams, state: DoublePendulumState) -> jax.Array:
    """Kinetic plus potential energy (J), the hinge of pole 1 at height 0; conserved with no
    force and no damping."""
    q, v = state.q, state.v
    kinetic = 0.5 * jnp.einsum("...i,...ij,...j->...", v, mass_matrix(params, q), v)
    s1, k1, s2, k2 = _angles(q)
    c1, c2, length = params.pole1_com, params.pole2_com, params.pole1_length
    x1, z1 = q[..., 0] + c1 * s1, c1 * k1
    x2, z2 = q[..., 0] + length * s1 + c2 * s2, length * k1 + c2 * k2
    m1, m2 = params.pole1_mass, params.pole2_mass
    height = params.gravity * (m1 * z1 + m2 * z2)
    along = params.gravity_x * (params.cart_mass * q[..., 0] + m1 * x1 + m2 * x2)
    return kinetic + height - along


# --- InvertedDoublePendulum-v5's task (Gymnasium 1.4) -------------------------------------

OBS_SIZE = 9
ALIVE_BONUS = 10.0
RESET_NOISE = 0.1
GEAR = 500.0  # the slider motor: force = GEAR * clip(action, -1, 1) newtons
FALLEN_BELOW = 1.0  # m: the episode ends when the tip is at or below this height


def force(params: DoublePendulumParams, action) -> jax.Array:
    """The slider's force in newtons of an action (clipped to [-1, 1], as MuJoCo does)."""
    del params
    return GEAR * jnp.clip(action, -1.0, 1.0)


def observation(state: DoublePendulumState) -> jax.Array:
    """[..., 9]: x, sin and cos of theta1 and theta2, the velocities clipped to [-10, 10],
    and the slider limit's generalised force clipped to [-10, 10] (0 away from the limit)."""
    q, v = state.q, state.v
    force = 0.0 if state.limit_force is None else state.limit_force
    limit = jnp.clip(jnp.zeros_like(q[..., 0]) + force, -10.0, 10.0)
    parts = (q[..., :1], jnp.sin(q[..., 1:]), jnp.cos(q[..., 1:]), jnp.clip(v, -10.0, 10.0))
    return jnp.concatenate([*parts, limit[..., None]], -1)


def terminated(params: DoublePendulumParams, state: DoublePendulumState) -> jax.Array:
    """The tip (at the sensed positions, as Gymnasium reads it) at or below FALLEN_BELOW;
    upright it is at pole1_length + tip_length."""
    return tip(params, state.sensed())[1] <= FALLEN_BELOW


def reward(params: DoublePendulumParams, state, force, next_state) -> jax.Array:
    """Gymnasium's reward as it is, alive bonus included (returns compare with published
    ones): ALIVE_BONUS unless the step ended the episode (`terminated`), minus the tip's
    distance penalty 0.01 x_tip^2 + (z_tip - 2)^2 and the hinges' velocity penalty
    1e-3 w1^2 + 5e-3 w2^2 (unclipped; w2 relative to pole 1): at most 9.36 a step, upright
    and still. The tip at the sensed positions, as Gymnasium reads it from MuJoCo's site."""
    del state, force
    done = terminated(params, next_state)
    x_tip, z_tip = tip(params, next_state.sensed())
    v = next_state.v
    penalty = 0.01 * x_tip**2 + (z_tip - 2.0) ** 2 + 1e-3 * v[..., 1] ** 2 + 5e-3 * v[..., 2] ** 2
    return jnp.where(done, 0.0, ALIVE_BONUS) - penalty


def sample_start(key: jax.Array, params: DoublePendulumParams) -> DoublePendulumState:
    """MuJoCo's reset: every joint's position U(-0.1, 0.1), every velocity 0.1 N(0, 1), in
    the dtype of `params.dt`."""
    key_q, key_v = jax.random.split(key)
    dtype = jnp.result_type(params.dt)
    q = jax.random.uniform(key_q, (3,), dtype, -RESET_NOISE, RESET_NOISE)
    v = RESET_NOISE * jax.random.normal(key_v, (3,), dtype)
    return DoublePendulumState.at(q, v)


# --- double swing-up: from hanging to both poles upright ---------------------------------

DOUBLE_SWINGUP_HOLD_STEPS = 20  # the last second of the episode (50 ms steps)
SWINGUP_UPRIGHT = 0.1  # rad: both poles' absolute angles held within this of upright


def hanging_start(key: jax.Array, params: DoublePendulumParams) -> DoublePendulumState:
    """MuJoCo's reset noise about both poles hanging: pole 1 at pi (pole 2 straight on
    from it, so also down), every position U(-0.1, 0.1) about that, every velocity
    0.1 N(0, 1)."""
    state = sample_start(key, params)
    return DoublePendulumState.at(state.q.at[..., 1].add(math.pi), state.v)


def swingup_reward(params: DoublePendulumParams, state, force, next_state) -> jax.Array:
    """minus InvertedDoublePendulum-v5's penalties, measured from the upright tip: the
    tip's distance 0.01 x_tip^2 + (z_tip - height)^2 (height = pole1_length + tip_length)
    and the hinges' velocities 1e-3 w1^2 + 5e-3 w2^2. 0 upright and still, about -5.8
    hanging; smooth everywhere, for gradients."""
    del state, force
    x_tip, z_tip = tip(params, next_state.q)
    v = next_state.v
    height = params.pole1_length + params.tip_length
    penalty = 0.01 * x_tip**2 + (z_tip - height) ** 2
    return -(penalty + 1e-3 * v[..., 1] ** 2 + 5e-3 * v[..., 2] ** 2)


def upright(q) -> jax.Array:
    """Both poles' absolute angles within SWINGUP_UPRIGHT of upright (any number of turns)."""
    limit = math.cos(SWINGUP_UPRIGHT)
    return (jnp.cos(q[..., 1]) >= limit) & (jnp.cos(q[..., 1] + q[..., 2]) >= limit)


def swingup_success(params: DoublePendulumParams, states) -> jax.Array:
    """[N]: both poles upright through the episode's last second. `upright` after each of
    its last DOUBLE_SWINGUP_HOLD_STEPS steps, from the states [T, N] after each step."""
    del params
    return jnp.all(upright(states.q[-DOUBLE_SWINGUP_HOLD_STEPS:]), axis=0)


# --- the env's state and the system -------------------------------------------------------


@struct.dataclass
class DoublePendulumEnvState:
    """One env's state (or a batch: every field with the same leading shape): the physical
    state's fields (`DoublePendulumState`) and `time`, the steps taken in the episode."""

    q: jax.Array
    v: jax.Array
    sensed_q: jax.Array
    limit_force: jax.Array
    time: jax.Array

    @classmethod
    def from_physics(cls, s: DoublePendulumState, time=0) -> DoublePendulumEnvState:
        full = DoublePendulumState.at(s.q, s.v) if s.sensed_q is None else s
        force = jnp.zeros_like(full.q[..., 0]) if full.limit_force is None else full.limit_force
        clock = jnp.zeros(jnp.shape(full.q)[:-1], jnp.int32) + time
        return cls(full.q, full.v, full.sensed_q, force, clock)

    def physics(self) -> DoublePendulumState:
        return DoublePendulumState(self.q, self.v, self.sensed_q, self.limit_force)

    def sensed(self) -> jax.Array:
        return self.sensed_q


def _env_step(params: DoublePendulumParams, state: DoublePendulumEnvState, force):
    return DoublePendulumEnvState.from_physics(step(params, state.physics(), force), state.time)


def _size(state: DoublePendulumEnvState) -> jax.Array:
    return jnp.sum(jnp.abs(state.q), -1) + jnp.sum(jnp.abs(state.v), -1)


def _drawing_sizes(params: DoublePendulumParams) -> dict:
    limit = np.inf if params.x_limit is None else params.x_limit
    return {
        "pole_length": (params.pole1_length, "params.pole1_length"),
        "pole2_length": (params.tip_length, "params.tip_length"),
        "force_max": (GEAR, "the gear"),
        "x_limit": (limit, "params.x_limit"),
    }


def _drawing_pose(state) -> tuple[tuple, dict]:
    q = np.asarray(state.q)
    if q.ndim == 0 or q.shape[-1] != 3:
        raise ValueError(
            f"render: a double pendulum's state.q has shape {q.shape}; expected [..., 3] "
            "(x, theta1, theta2)"
        )
    return q.shape[:-1], {
        "x": (q[..., 0], "state.q[..., 0]"),
        "theta": (q[..., 1], "state.q[..., 1]"),
        "theta2": (q[..., 1] + q[..., 2], "state.q"),
    }


SYSTEM = System(
    name="double_pendulum",
    params_cls=DoublePendulumParams,
    state_cls=DoublePendulumEnvState,
    step=_env_step,
    size=_size,
    validate=validate,
    vector=state_vector,
    from_vector=lambda x: DoublePendulumState.at(x[..., :3], x[..., 3:]),
    drawing_sizes=_drawing_sizes,
    drawing_pose=_drawing_pose,
)


# --- the tasks ----------------------------------------------------------------------------

INVERTED_DOUBLE_PENDULUM_V5 = register(
    Task(
        name="inverted_double_pendulum_v5",
        gym_id="rlcart/InvertedDoublePendulum-v5",
        system=SYSTEM,
        default_params=DoublePendulumParams(),
        num_actions=0,
        obs_size=OBS_SIZE,
        force=force,
        observation=observation,
        reward=reward,
        terminated=terminated,
        sample_start=sample_start,
        # Gymnasium's reward_threshold, with 99% of the episodes lasting their 1,000 steps:
        # a mean of 9,100 alone lets 3% of them fall (they then score it in MuJoCo too).
        solved=(("return_mean", 9100.0), ("success", 0.99)),
    )
)

# MuJoCo's double pendulum (its 1 m slider, 500 N motor and soft limit) started hanging, for
# 5 s (100 steps of 50 ms) with no termination. Success: both poles held within 0.1 rad of
# upright over the last second.
DOUBLE_SWINGUP = register(
    Task(
        name="double_swingup",
        gym_id="rlcart/DoubleSwingUp-v0",
        system=SYSTEM,
        default_params=DoublePendulumParams(max_steps=100),
        num_actions=0,
        obs_size=OBS_SIZE,
        force=force,
        observation=observation,
        reward=swingup_reward,
        terminated=never_terminated,
        sample_start=hanging_start,
        success=swingup_success,
        solved=(("success", 0.9),),
    )
)
