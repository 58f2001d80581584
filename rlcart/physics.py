"""Cart-pole dynamics: Gymnasium's analytic model, generalised, and three integrators.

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
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rlcart.math import sincos
from rlcart.params import EnvParams
from rlcart.systems import slider_limit


@struct.dataclass
class CartPoleState:
    """The physical state; each field is an array of the same shape (scalar for one env)."""

    x: jax.Array
    x_dot: jax.Array
    theta: jax.Array
    theta_dot: jax.Array


def state_vector(state) -> jax.Array:
    """[..., 4] array [x, x_dot, theta, theta_dot] of any object with those fields."""
    return jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot], axis=-1)


def inertia_factor(params: EnvParams):
    """1 + I / (m_p l^2): 4/3 for a uniform rod, the default when `pole_inertia` is None."""
    if params.pole_inertia is None:
        return 4.0 / 3.0
    return 1.0 + params.pole_inertia / (params.pole_mass * params.pole_half_length**2)


def _wall_force(params: EnvParams, x, x_dot):
    """Soft track limits beyond |x| > x_limit: a Hunt-Crossley contact, -k d - c |d| x_dot
    for penetration d, so the force is continuous where contact begins."""
    if params.track_stiffness is None:
        return 0.0
    over = jnp.maximum(x - params.x_limit, 0.0) - jnp.maximum(-x - params.x_limit, 0.0)
    force = -params.track_stiffness * over
    if params.track_damping is not None:
        force = force - params.track_damping * jnp.abs(over) * x_dot
    return force


def _com_angle(params: EnvParams, theta):
    """The angle of the pole's centre of mass from upright: theta + pole_tilt."""
    return theta if params.pole_tilt is None else theta + params.pole_tilt


def accelerations(params: EnvParams, state, force, limit_gains=None):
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


def _free_accelerations(params: EnvParams, state, force):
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


def _euler(params, state, force, h, limit_gains=None):
    # Gymnasium's "euler": positions move with the old velocities.
    x_ddot, theta_ddot = accelerations(params, state, force, limit_gains)
    return state.replace(
        x=state.x + h * state.x_dot,
        x_dot=state.x_dot + h * x_ddot,
        theta=state.theta + h * state.theta_dot,
        theta_dot=state.theta_dot + h * theta_ddot,
    )


def _semi_implicit(params, state, force, h, limit_gains=None):
    # Velocities first, then positions with the new velocities (symplectic Euler).
    x_ddot, theta_ddot = accelerations(params, state, force, limit_gains)
    x_dot = state.x_dot + h * x_ddot
    theta_dot = state.theta_dot + h * theta_ddot
    return state.replace(
        x=state.x + h * x_dot, x_dot=x_dot, theta=state.theta + h * theta_dot, theta_dot=theta_dot
    )


def _rk4(params, state, force, h, limit_gains=None):
    def deriv(s):
        x_ddot, theta_ddot = accelerations(params, s, force, limit_gains)
        return (s.x_dot, x_ddot, s.theta_dot, theta_ddot)

    def shifted(d, a):
        return state.replace(
            x=state.x + a * d[0],
            x_dot=state.x_dot + a * d[1],
            theta=state.theta + a * d[2],
            theta_dot=state.theta_dot + a * d[3],
        )

    k1 = deriv(state)
    k2 = deriv(shifted(k1, h / 2))
    k3 = deriv(shifted(k2, h / 2))
    k4 = deriv(shifted(k3, h))
    slope = tuple((a + 2 * b + 2 * c + d) / 6 for a, b, c, d in zip(k1, k2, k3, k4, strict=True))
    return shifted(slope, h)


INTEGRATOR_FNS = {"euler": _euler, "semi_implicit": _semi_implicit, "rk4": _rk4}


def physics_step(params: EnvParams, state, force):
    """Advance `state` by `params.dt` (in `params.substeps` equal substeps) under a constant
    `force` in newtons. `state` is a `CartPoleState` or anything with the same four fields
    and `.replace` (the env state keeps its other fields); arrays broadcast together.
    This is the article's `cartpole_dynamics(state, force)` with the constants in `params`.
    """
    integrate = INTEGRATOR_FNS[params.integrator]
    h = params.dt / params.substeps
    limit_gains = None if params.limit_invweight is None else slider_limit.gains(params)
    for _ in range(params.substeps):
        state = integrate(params, state, force, h, limit_gains)
    return state


def energy(params: EnvParams, state):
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
