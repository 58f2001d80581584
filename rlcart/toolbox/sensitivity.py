"""How sensitive is the cart-pole? Jacobians of one step and of an H-step rollout.

Results are named pytrees like the article's `CartPoleState(x=..., ...)`: for the force, a
`CartPoleState` of derivatives; for the initial state, a `CartPoleState` whose fields are
`CartPoleState`s (d next.field / d state.other_field); for the parameters, a
`CartPoleState` whose fields are `CartPoleParams` of derivatives. Forward mode is used where
the inputs are few (the force, the 4 states, the parameters); reverse mode for the H forces
of a rollout, where the 4 outputs are fewer than the inputs.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from rlcart.systems.cartpole import CartPoleParams, CartPoleState
from rlcart.systems.cartpole import step as physics_step


class Sensitivity(NamedTuple):
    """d(output state) / d(input), by input."""

    force: Any  # CartPoleState of d out / d force; [H] leaves for a rollout
    state: Any  # CartPoleState (outputs) of CartPoleState (inputs)
    params: Any  # CartPoleState (outputs) of CartPoleParams (inputs)


def _physics(state) -> CartPoleState:
    return CartPoleState(state.x, state.x_dot, state.theta, state.theta_dot)


def rollout(params: CartPoleParams, state: CartPoleState, forces: jax.Array):
    """Open-loop rollout: (final state, trajectory with [H] leaves) under forces [H]."""

    def body(s, force):
        s = physics_step(params, s, force)
        return s, s

    return jax.lax.scan(body, _physics(state), forces)


def step_sensitivity(params: CartPoleParams, state: CartPoleState, force) -> Sensitivity:
    """Jacobians of one `physics_step` with respect to the force, the state and every
    physics parameter (forward mode)."""
    state = _physics(state)
    force = jnp.asarray(force, jnp.asarray(state.x).dtype)
    return Sensitivity(
        force=jax.jacfwd(physics_step, argnums=2)(params, state, force),
        state=jax.jacfwd(physics_step, argnums=1)(params, state, force),
        params=jax.jacfwd(physics_step, argnums=0)(params, state, force),
    )


def rollout_sensitivity(params: CartPoleParams, state: CartPoleState, forces) -> Sensitivity:
    """Jacobians of the state after `len(forces)` steps with respect to each force
    (reverse mode; leaves [H]), the initial state and every parameter (forward mode)."""
    forces = jnp.asarray(forces)
    if forces.ndim != 1 or forces.shape[0] == 0:
        raise ValueError(f"forces has shape {forces.shape}; expected [H] with H >= 1")
    state = _physics(state)

    def final(p, s, f):
        return rollout(p, s, f)[0]

    return Sensitivity(
        force=jax.jacrev(final, argnums=2)(params, state, forces),
        state=jax.jacfwd(final, argnums=1)(params, state, forces),
        params=jax.jacfwd(final, argnums=0)(params, state, forces),
    )
