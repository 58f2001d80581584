"""Euler, semi-implicit Euler and RK4 for a mechanical system in generalised coordinates:
positions q and velocities v (arrays, or pytrees of arrays, of one structure), and
accelerations a(q, v) of the same structure as v.

- "euler": positions move with the old velocities (Gymnasium's "euler");
- "semi_implicit": velocities first, then positions with the new ones (symplectic Euler);
- "rk4": the classical fourth-order Runge-Kutta on (q, v), as MuJoCo's RK4 integrator.

`accel(q, v)` returns (acceleration, aux): aux is anything the system computes with its
accelerations at that evaluation (the positions, a constraint force), and `integrate` hands
back the aux of the last evaluation, where MuJoCo's derived quantities (its sites, its
constraint forces) stand after its step: for RK4 the last stage's (q + h k3 of the last
substep), for Euler the last substep's start.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax

INTEGRATORS = ("euler", "semi_implicit", "rk4")

Accelerations = Callable[[Any, Any], tuple[Any, Any]]


def _add(x, h, dx):
    """x + h dx, leaf by leaf."""
    return jax.tree.map(lambda a, b: a + h * b, x, dx)


def _euler(accel: Accelerations, q, v, h):
    a, aux = accel(q, v)
    return _add(q, h, v), _add(v, h, a), aux


def _semi_implicit(accel: Accelerations, q, v, h):
    a, aux = accel(q, v)
    v_next = _add(v, h, a)
    return _add(q, h, v_next), v_next, aux


def _rk4(accel: Accelerations, q, v, h):
    k1q, (k1v, _) = v, accel(q, v)
    q2, v2 = _add(q, h / 2, k1q), _add(v, h / 2, k1v)
    k2q, (k2v, _) = v2, accel(q2, v2)
    q3, v3 = _add(q, h / 2, k2q), _add(v, h / 2, k2v)
    k3q, (k3v, _) = v3, accel(q3, v3)
    q4, v4 = _add(q, h, k3q), _add(v, h, k3v)
    k4q, (k4v, aux) = v4, accel(q4, v4)

    def combine(x, a, b, c, d):
        return x + h * (a + 2 * b + 2 * c + d) / 6

    q_next = jax.tree.map(combine, q, k1q, k2q, k3q, k4q)
    v_next = jax.tree.map(combine, v, k1v, k2v, k3v, k4v)
    return q_next, v_next, aux


_METHODS = {"euler": _euler, "semi_implicit": _semi_implicit, "rk4": _rk4}


def integrate(accel: Accelerations, q, v, dt, substeps: int, integrator: str):
    """(q, v, aux) after `dt` in `substeps` equal substeps of `integrator` under `accel`;
    aux: that of the last evaluation of the accelerations."""
    if integrator not in _METHODS:
        raise ValueError(
            f"integrator={integrator!r} is unknown; valid integrators are: {', '.join(INTEGRATORS)}"
        )
    method, h = _METHODS[integrator], dt / substeps
    q, v, aux = method(accel, q, v, h)
    if substeps > 1:  # a loop, not an unrolled chain: one substep's code, compiled once
        q, v, aux = jax.lax.fori_loop(
            1, substeps, lambda _, carry: method(accel, carry[0], carry[1], h), (q, v, aux)
        )
    return q, v, aux
