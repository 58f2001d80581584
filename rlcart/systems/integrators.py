"""Euler, semi-implicit Euler and RK4 for a mechanical system in generalised coordinates:
positions q and velocities v (arrays of one shape), and accelerations a(q, v).

- "euler": positions move with the old velocities (Gymnasium's "euler");
- "semi_implicit": velocities first, then positions with the new ones (symplectic Euler);
- "rk4": the classical fourth-order Runge-Kutta on (q, v), as MuJoCo's RK4 integrator.
"""

from __future__ import annotations

from collections.abc import Callable

import jax

INTEGRATORS = ("euler", "semi_implicit", "rk4")

Accelerations = Callable[[jax.Array, jax.Array], jax.Array]


# Each method returns (q, v, the positions of its last evaluation of the accelerations).
def _euler(accel: Accelerations, q, v, h):
    return q + h * v, v + h * accel(q, v), q


def _semi_implicit(accel: Accelerations, q, v, h):
    v_next = v + h * accel(q, v)
    return q + h * v_next, v_next, q


def _rk4(accel: Accelerations, q, v, h):
    k1q, k1v = v, accel(q, v)
    q2, v2 = q + (h / 2) * k1q, v + (h / 2) * k1v
    k2q, k2v = v2, accel(q2, v2)
    q3, v3 = q + (h / 2) * k2q, v + (h / 2) * k2v
    k3q, k3v = v3, accel(q3, v3)
    q4, v4 = q + h * k3q, v + h * k3v
    k4q, k4v = v4, accel(q4, v4)
    q_next = q + h * (k1q + 2 * k2q + 2 * k3q + k4q) / 6
    v_next = v + h * (k1v + 2 * k2v + 2 * k3v + k4v) / 6
    return q_next, v_next, q4


_METHODS = {"euler": _euler, "semi_implicit": _semi_implicit, "rk4": _rk4}


def integrate(accel: Accelerations, q, v, dt, substeps: int, integrator: str):
    """(q, v, q_eval) after `dt` in `substeps` equal substeps of `integrator`, under
    accel(q, v); q_eval: the positions at which the accelerations were last evaluated
    (where MuJoCo's derived quantities, e.g. site_xpos, stand after its step: for RK4 the
    last stage's, q + h k3 of the last substep; for Euler the last substep's start)."""
    if integrator not in _METHODS:
        raise ValueError(
            f"integrator={integrator!r} is unknown; valid integrators are: {', '.join(INTEGRATORS)}"
        )
    method, h = _METHODS[integrator], dt / substeps
    q_eval = q
    for _ in range(substeps):
        q, v, q_eval = method(accel, q, v, h)
    return q, v, q_eval
