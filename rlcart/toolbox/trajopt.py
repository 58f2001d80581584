"""Trajectory optimisation and model-predictive control through the differentiable step.

`optimize_forces` finds an open-loop force sequence for a start state by projected gradient
descent (optax Adam, then a clip to [-force_max, force_max] after every step) on a
differentiable cost of the trajectory. (A tanh parametrisation saturates and stalls.)
`MPC` re-optimises a plan at every step, warm-started from the previous plan shifted by one,
and applies its first force: jitted, vmappable over envs, usable as a policy in `env.step`
loops.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from rlcart.params import EnvParams
from rlcart.physics import CartPoleState, state_vector
from rlcart.toolbox.control import lqr
from rlcart.toolbox.sensitivity import _physics, rollout


def article_cost(trajectory: CartPoleState, forces: jax.Array) -> jax.Array:
    """The article's trajectory loss: mean(theta^2 + 0.1 x^2) over the steps."""
    del forces
    return jnp.mean(trajectory.theta**2 + 0.1 * trajectory.x**2)


def _check_horizon(horizon: int) -> None:
    if not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon={horizon!r} is invalid; expected an integer >= 1")


def plan_cost(params: EnvParams, state, z: jax.Array, cost: Callable) -> jax.Array:
    """cost(trajectory, forces) of the plan z [H] in units of force_max (|z| <= 1)."""
    forces = params.force_max * z
    _, trajectory = rollout(params, state, forces)
    return cost(trajectory, forces)


def optimize_forces(
    params: EnvParams,
    state,
    horizon: int = 100,
    cost: Callable = article_cost,
    iterations: int = 300,
    learning_rate: float = 0.02,
    init: jax.Array | None = None,
):
    """(forces [H] in newtons, cost per iteration [iterations + 1]) minimising
    `cost(trajectory, forces)` from `state`, starting from zero force (or `init` [H], N).
    """
    _check_horizon(horizon)
    state = _physics(state)
    if init is None:
        z0 = jnp.zeros(horizon, jnp.asarray(state.x).dtype)
    else:
        z0 = jnp.clip(jnp.asarray(init) / params.force_max, -1.0, 1.0)
    z, history = _descend(params, state, z0, cost, iterations, optax.adam(learning_rate))
    return params.force_max * z, history


def _descend(params, state, z, cost, iterations, optimizer):
    loss_and_grad = jax.value_and_grad(lambda z_: plan_cost(params, state, z_, cost))

    def one_iteration(carry, _):
        z, opt_state = carry
        loss, grad = loss_and_grad(z)
        updates, opt_state = optimizer.update(grad, opt_state, z)
        z = jnp.clip(optax.apply_updates(z, updates), -1.0, 1.0)  # the force limits
        return (z, opt_state), loss

    (z, _), losses = jax.lax.scan(one_iteration, (z, optimizer.init(z)), None, length=iterations)
    return z, jnp.append(losses, plan_cost(params, state, z, cost))


def quadratic_cost(q_diag, r: float, terminal=None) -> Callable:
    """cost(trajectory, forces) = sum_t x_t' Q x_t + r u_t^2 (+ x_H' P x_H with P given),
    with x = [x, x_dot, theta, theta_dot] and u in newtons."""
    q = jnp.asarray(q_diag)

    def cost(trajectory: CartPoleState, forces: jax.Array) -> jax.Array:
        x = state_vector(trajectory)
        total = jnp.sum(x**2 * q) + r * jnp.sum(forces**2)
        if terminal is not None:
            total = total + x[-1] @ terminal @ x[-1]
        return total

    return cost


@dataclasses.dataclass(frozen=True)
class MPC:
    """Receding-horizon control: `iterations` Adam steps on an H-step plan per env step,
    on the quadratic cost diag(q_diag), r with the LQR cost-to-go of the same weights as
    terminal cost (so a short horizon still sees the slow unstable mode), or on `cost`.

    plan = mpc.init(params)            # [H] plan in units of force_max (zero force)
    force, plan = mpc.act(params, state, plan)
    """

    horizon: int = 50
    iterations: int = 20
    learning_rate: float = 0.05
    q_diag: tuple[float, ...] = (0.1, 0.01, 1.0, 0.01)
    r: float = 1e-5
    cost: Callable | None = None  # cost(trajectory, forces) replacing the quadratic one

    def __post_init__(self):
        _check_horizon(self.horizon)
        if not isinstance(self.iterations, int) or self.iterations < 1:
            raise ValueError(f"iterations={self.iterations!r} is invalid; expected an integer >= 1")
        if len(self.q_diag) != 4 or min(self.q_diag) < 0 or self.r <= 0:
            raise ValueError(
                f"q_diag={self.q_diag!r}, r={self.r!r} are invalid; expected 4 "
                "non-negative state weights and r > 0"
            )

    def init(self, params: EnvParams) -> jax.Array:
        return jnp.zeros(self.horizon, jnp.asarray(params.dt).dtype)

    def act(self, params: EnvParams, state, plan: jax.Array):
        """(force in newtons, the re-optimised plan shifted by one step for next time)."""
        cost = self.cost
        if cost is None:
            terminal = lqr(params, jnp.diag(jnp.asarray(self.q_diag)), self.r).cost_matrix
            cost = quadratic_cost(self.q_diag, self.r, terminal)
        z, _ = _descend(
            params, _physics(state), plan, cost, self.iterations, optax.adam(self.learning_rate)
        )
        shifted = jnp.append(z[1:], z[-1])
        return params.force_max * z[0], shifted
