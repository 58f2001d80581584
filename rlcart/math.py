"""Fast, accurate sin/cos for the simulator's hot loop.

XLA's CPU sin and cos bound the cart-pole step (see `bench/`). In float32 we evaluate both
from one Cody-Waite range reduction and two short minimax polynomials on [-pi/4, pi/4]
(Cephes' single-precision coefficients): about 1 ulp of error up to |theta| ~ 1e4, and
faster than XLA's inside a fused step. In float64 (parity and finite-difference tests)
we call `jnp.sin`/`jnp.cos` unchanged, so nothing is lost there.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# pi/2 split into three parts so that k * part is exact in float32 for |k| < 2^16.
_PIO2_HI = 1.5703125
_PIO2_MID = 4.837512969970703125e-4
_PIO2_LO = 7.54978995489188216e-8
_TWO_OVER_PI = 0.6366197723675814
_SIN = (-1.6666654611e-1, 8.3321608736e-3, -1.9515295891e-4)
_COS = (4.166664568298827e-2, -1.388731625493765e-3, 2.443315711809948e-5)


def _sincos_poly(theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    k = jnp.round(theta * _TWO_OVER_PI)
    r = ((theta - k * _PIO2_HI) - k * _PIO2_MID) - k * _PIO2_LO
    r2 = r * r
    s = r + r * r2 * (_SIN[0] + r2 * (_SIN[1] + r2 * _SIN[2]))
    c = 1.0 - 0.5 * r2 + r2 * r2 * (_COS[0] + r2 * (_COS[1] + r2 * _COS[2]))
    q = k.astype(jnp.int32)
    swap = (q & 1) == 1
    sin = jnp.where(swap, c, s)
    cos = jnp.where(swap, s, c)
    sin = jnp.where((q & 2) == 2, -sin, sin)
    cos = jnp.where(((q + 1) & 2) == 2, -cos, cos)
    return sin, cos


@jax.custom_jvp
def sincos(theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(sin(theta), cos(theta)), elementwise, any shape; float32 uses the fast polynomial."""
    theta = jnp.asarray(theta)
    if theta.dtype == jnp.float32:
        return _sincos_poly(theta)
    return jnp.sin(theta), jnp.cos(theta)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    # d sin = cos dtheta, d cos = -sin dtheta: exact derivatives of the true functions, not
    # of the polynomial (whose rounding step has no useful derivative).
    (theta,), (dtheta,) = primals, tangents
    sin, cos = sincos(theta)
    return (sin, cos), (cos * dtheta, -sin * dtheta)
