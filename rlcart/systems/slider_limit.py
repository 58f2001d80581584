"""MuJoCo's soft joint limit on a cart's slider, in closed form, for every system on a cart.

A limited slide joint at +-`x_limit` is one scalar constraint once the cart is within
`limit_margin` of an end, so MuJoCo's solver has its force in closed form:

    f = max(0, (a_ref - J a_free) / (J M^-1 J^T + R)),  generalised force J f on the slider,

with J = -sign(x) (the distance to the nearer end is x_limit - |x|), a_free the
accelerations without it, a_ref = -b J v - k imp r the reference acceleration of the
violation r (solref: timeconst, dampratio, with MuJoCo's refsafe: the time constant at least
twice the integrator's step) and R = (1 - imp) / imp times the slider's dof_invweight0
(solimp: d0, dwidth, width, midpoint, power give the impedance imp). A system's parameters
carry the fields `x_limit`, `limit_margin`, `limit_timeconst`, `limit_dampratio`,
`limit_d0`, `limit_dwidth`, `limit_width`, `limit_midpoint`, `limit_power`,
`limit_invweight`, `dt` and `substeps`; every float is a differentiable leaf.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# The parameters' fields of the limit beyond x_limit: all numbers or (for a system where the
# limit is optional) all None.
FIELDS = (
    "limit_margin",
    "limit_timeconst",
    "limit_dampratio",
    "limit_d0",
    "limit_dwidth",
    "limit_width",
    "limit_midpoint",
    "limit_power",
    "limit_invweight",
)
POSITIVE = ("limit_timeconst", "limit_dampratio", "limit_width", "limit_power", "limit_invweight")


def impedance(params, violation):
    """MuJoCo's constraint impedance (solimp) for a violation `violation` <= 0: from d0 at
    0 to dwidth at `limit_width` and beyond, through two power-law halves meeting at the
    midpoint."""
    x = jnp.minimum(jnp.abs(violation) / params.limit_width, 1.0)
    power, mid = params.limit_power, params.limit_midpoint
    low = x**power / mid ** (power - 1)
    high = 1.0 - (1.0 - x) ** power / (1.0 - mid) ** (power - 1)
    y = jnp.where(x >= 1.0, 1.0, jnp.where(x <= mid, low, high))
    return params.limit_d0 + y * (params.limit_dwidth - params.limit_d0)


def gains(params):
    """(stiffness, damping) of the reference acceleration (solref), with MuJoCo's refsafe:
    the time constant at least twice the integrator's step dt / substeps. Compute it once
    per env step, outside the integrator's loop: with MuJoCo's defaults the two can be
    equal (0.02 s), where max has no derivative, and the loop's forward mode would split
    the tie otherwise than its reverse mode."""
    h = params.dt / params.substeps
    timeconst = jnp.maximum(params.limit_timeconst, 2 * h)
    stiffness = 1.0 / (params.limit_dwidth**2 * timeconst**2 * params.limit_dampratio**2)
    return stiffness, 2.0 / (params.limit_dwidth * timeconst)


# Rematerialised: reverse mode keeps only the inputs and recomputes the rest on the way
# back. The same gradient, and a faster backward pass where the parameters are constants
# (docs/benchmarks.md has the timings).
@jax.checkpoint
def force(params, limit_gains, x, x_dot, inverse_xx, free_x_ddot):
    """The limit's generalised force on the slider (J f; 0 off the limit) for the cart at
    `x` moving at `x_dot`, given J M^-1 J^T's slider entry `inverse_xx` (M^-1 [0, 0]), the
    slider's unconstrained acceleration `free_x_ddot` and `gains(params)`. The system adds
    M^-1's first column times it to its accelerations."""
    jac = jnp.where(x > 0, -1.0, 1.0)
    violation = params.x_limit - jnp.abs(x) - params.limit_margin
    imp = impedance(params, violation)
    stiffness, damping = limit_gains
    a_ref = -damping * jac * x_dot - stiffness * imp * violation
    regulariser = jnp.maximum((1.0 - imp) / imp * params.limit_invweight, 1e-15)
    f = (a_ref - jac * free_x_ddot) / (inverse_xx + regulariser)
    return jac * jnp.where(violation < 0, jnp.maximum(f, 0.0), 0.0)
