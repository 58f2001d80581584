"""Classical control references: linearisation about upright and discrete-time LQR.

Everything is JAX (no new dependency): the linear model comes from `jax.jacfwd` of
`physics_step`, the discrete algebraic Riccati equation is solved by the structure-
preserving doubling iteration, and the policy and its optimal cost are pure functions.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from rlcart.systems.cartpole import CartPoleParams, CartPoleState, state_vector
from rlcart.systems.cartpole import step as physics_step


def linearize_step(step, x0: jax.Array, u0: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(A [n, n], B [n, m]) of x' = step(x, u) about (x0 [n], u0 [m]): its Jacobians there,
    by forward-mode differentiation (any system's step on state vectors)."""
    return jax.jacfwd(step, argnums=0)(x0, u0), jax.jacfwd(step, argnums=1)(x0, u0)


def linearize(params: CartPoleParams, state: CartPoleState | None = None, force=0.0):
    """(A [4, 4], B [4, 1]) of one env step x' = A x + B u about (state, force), with the
    state ordered [x, x_dot, theta, theta_dot] and u in newtons. Default: upright at rest.
    """
    zero = jnp.zeros((), jnp.asarray(params.dt).dtype)
    state = state or CartPoleState(zero, zero, zero, zero)
    force = jnp.asarray(force, zero.dtype)

    def step(x, u):
        return state_vector(physics_step(params, CartPoleState(*x), u[0]))

    return linearize_step(step, state_vector(state), jnp.reshape(force, (1,)))


def solve_dare(a, b, q, r, iterations: int = 60):
    """P [n, n] solving P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q, by the doubling
    iteration (converges quadratically for a stabilisable, detectable pair)."""
    n, m = b.shape
    for name, value, shape in (("a", a, (n, n)), ("q", q, (n, n)), ("r", r, (m, m))):
        if jnp.shape(value) != shape:
            raise ValueError(f"solve_dare: {name} has shape {jnp.shape(value)}; expected {shape}")
    g = b @ jnp.linalg.solve(r, b.T)

    def double(carry, _):
        a_k, g_k, h_k = carry
        w = jnp.eye(a.shape[0], dtype=a.dtype) + g_k @ h_k
        a_w = jnp.linalg.solve(w.T, a_k.T).T  # A_k W^-1
        return (
            a_w @ a_k,
            g_k + a_w @ g_k @ a_k.T,
            h_k + a_k.T @ h_k @ jnp.linalg.solve(w, a_k),
        ), None

    (_, _, p), _ = jax.lax.scan(double, (a, g, q), None, length=iterations)
    return p


class LQR(NamedTuple):
    """A discrete LQR controller u = -K x (newtons) and its cost-to-go matrix P."""

    gain: jax.Array  # K [1, 4]
    cost_matrix: jax.Array  # P [4, 4]

    def force(self, state) -> jax.Array:
        """u = -K x for a state (any object with the four fields, scalars or [N])."""
        return -(state_vector(state) @ self.gain[0])

    def cost(self, state) -> jax.Array:
        """Optimal infinite-horizon cost x' P x of the linear model from `state`."""
        x = state_vector(state)
        return jnp.einsum("...i,ij,...j->...", x, self.cost_matrix, x)


def lqr_gain(a, b, q=None, r=None) -> tuple[jax.Array, jax.Array]:
    """(K [m, n], P [n, n]): the discrete LQR gain of x' = A x + B u (u = -K x) and its
    cost-to-go matrix, for costs x'Qx + u'Ru (default Q = I, R = I)."""
    n, m = b.shape
    q = jnp.eye(n, dtype=a.dtype) if q is None else jnp.asarray(q, a.dtype)
    r = jnp.eye(m, dtype=a.dtype) if r is None else jnp.atleast_2d(jnp.asarray(r, a.dtype))
    p = solve_dare(a, b, q, r)
    return jnp.linalg.solve(r + b.T @ p @ b, b.T @ p @ a), p


def lqr(params: CartPoleParams, q=None, r=None) -> LQR:
    """Discrete LQR about upright for `params` (default Q = I, R = 1, u in newtons)."""
    a, b = linearize(params)
    return LQR(*lqr_gain(a, b, q, r))
