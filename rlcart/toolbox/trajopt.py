"""Trajectory optimisation and model-predictive control through the differentiable step.

`optimize_forces` finds an open-loop force sequence for a start state by projected gradient
descent (optax Adam, then a clip to [-force_max, force_max] after every step) on a
differentiable cost of the trajectory. (A tanh parametrisation saturates and stalls.)
`MPC` re-optimises a plan at every step, warm-started from the previous plan shifted by one,
and applies its first force: jitted, vmappable over envs, usable as a policy in `env.step`
loops.

`ilqr` is iterative LQR on any system's state vectors, `track_plan` runs its plan through an
env with the plan's feedback (below).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from rlcart.env import Env
from rlcart.systems.cartpole import CartPoleParams, CartPoleState, state_vector
from rlcart.toolbox.control import lqr
from rlcart.toolbox.sensitivity import _physics, rollout


def article_cost(trajectory: CartPoleState, forces: jax.Array) -> jax.Array:
    """The article's trajectory loss: mean(theta^2 + 0.1 x^2) over the steps."""
    del forces
    return jnp.mean(trajectory.theta**2 + 0.1 * trajectory.x**2)


def _check_horizon(horizon: int) -> None:
    if not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon={horizon!r} is invalid; expected an integer >= 1")


def plan_cost(params: CartPoleParams, state, z: jax.Array, cost: Callable) -> jax.Array:
    """cost(trajectory, forces) of the plan z [H] in units of force_max (|z| <= 1)."""
    forces = params.force_max * z
    _, trajectory = rollout(params, state, forces)
    return cost(trajectory, forces)


def optimize_forces(
    params: CartPoleParams,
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

    def init(self, params: CartPoleParams) -> jax.Array:
        return jnp.zeros(self.horizon, jnp.asarray(params.dt).dtype)

    def act(self, params: CartPoleParams, state, plan: jax.Array):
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


# --- iterative LQR on any system ---------------------------------------------------------

# Iterative LQR: the open-loop actions that minimise a cost from one start, and the
# feedback that tracks them, through the differentiable step of any system.
#
#     step = rlcart.vector_step(env, params)   # x, u -> x' on state vectors
#     plan = rlcart.ilqr(step, cost, x0, jnp.zeros(100))
#     states, rewards = rlcart.track_plan(env, params, plan, start)
#
# `cost(x', u)` is the cost of the step that ends in state vector x' under action u. Each
# iteration linearises the step about the current trajectory (`jax.jacfwd`), takes the
# cost's gradient and Hessian (negative eigenvalues cut to 0: a swing-up's cost is concave
# about hanging), runs the Riccati recursion backwards for the action updates k_t and the
# feedback gains K_t, and rolls forward closed loop, u_t = clip(u_t + alpha k_t + K_t (x_t' -
# x_t), -1, 1), for a few step sizes alpha at once, keeping the best that lowers the cost.
# Levenberg-Marquardt regularisation mu on the value's Hessian is halved after a success (to
# 0 below 1e-6) and raised tenfold (to at least 1e-6) after a failure. The feedback keeps
# each new rollout near the old one, where an open-loop change of the actions would be
# amplified by an unstable system. The action's update is the Newton step clipped to the
# bounds (exact for one action: box-constrained DDP), with no feedback where it is clipped.
# Actions in [-1, 1] (continuous tasks). A local method: the plan it finds depends on the
# actions it starts from. (Li & Todorov 2004; Tassa, Erez & Todorov 2012.)

_STEP_SIZES = (1.0, 0.5, 0.25, 0.1, 0.03, 0.01)


class Plan(NamedTuple):
    """An iLQR plan of T steps from one start."""

    actions: jax.Array  # [T] in [-1, 1]
    states: jax.Array  # [T + 1, n] the system's state vectors along the plan, start first
    gains: jax.Array  # [T, n] feedback: u_t = actions_t + gains_t @ (x_t - states_t)
    costs: jax.Array  # [iterations + 1]: the plan's cost before and after each iteration


def vector_step(env: Env, params) -> Callable:
    """step(x, u) -> x': one env step of `env`'s system on state vectors (`System.vector`)
    under action u in [-1, 1]."""
    system = env.system

    def step(x, u):
        state = system.state_cls.from_physics(system.from_vector(x))
        return system.vector(system.step(params, state, env.force(u, params)))

    return step


def _rollout(step, cost, x0, actions, reference, update, gains, alpha):
    """(states [T + 1, n], actions [T], costs [T]) of the closed loop u_t = clip(actions_t
    + alpha update_t + gains_t @ (x_t - reference_t), -1, 1)."""

    def body(x, inputs):
        t_action, t_ref, t_update, t_gain = inputs
        u = jnp.clip(t_action + alpha * t_update + t_gain @ (x - t_ref), -1.0, 1.0)
        x_next = step(x, u)
        return x_next, (x, u, cost(x_next, u))

    last, (states, us, costs) = jax.lax.scan(body, x0, (actions, reference, update, gains))
    return jnp.concatenate([states, last[None]]), us, costs


def _psd(h):
    """The symmetric matrices h [..., m, m] with their negative eigenvalues cut to 0."""
    values, vectors = jnp.linalg.eigh(h)
    return jnp.einsum("...ij,...j,...kj->...ik", vectors, jnp.maximum(values, 0.0), vectors)


def _backward(step, cost, states, actions, mu):
    """(updates k [T], gains K [T, n], ok): the Riccati recursion about the trajectory; ok is
    False where an action's curvature was not positive."""
    n = states.shape[-1]
    xs, us, next_xs = states[:-1], actions, states[1:]
    a = jax.vmap(jax.jacfwd(step, argnums=0))(xs, us)  # [T, n, n]
    b = jax.vmap(jax.jacfwd(step, argnums=1))(xs, us)  # [T, n]
    joint = jnp.concatenate([next_xs, us[:, None]], -1)  # the cost's inputs (x', u)

    def cost_of(z):
        return cost(z[:n], z[n])

    grads = jax.vmap(jax.grad(cost_of))(joint)
    hessians = _psd(jax.vmap(jax.hessian(cost_of))(joint))

    def body(carry, inputs):
        vx, vxx, ok = carry
        a_t, b_t, g_t, h_t, u_t = inputs
        wx = vx + g_t[:n]  # the value at x' with this step's cost
        wxx = vxx + h_t[:n, :n]
        cross = h_t[:n, n]  # d2 cost / dx' du
        qx = a_t.T @ wx
        qu = b_t @ wx + g_t[n]
        qxx = a_t.T @ wxx @ a_t
        quu = b_t @ wxx @ b_t + 2 * b_t @ cross + h_t[n, n]
        qux = a_t.T @ (wxx @ b_t + cross)
        # The updates from the regularised Q (mu added to the value's Hessian); the value
        # from the plain one, [I; K]' Q [I; K]: positive semi-definite as Q is.
        quu_reg = quu + mu * b_t @ b_t
        qux_reg = qux + mu * a_t.T @ b_t
        ok = ok & (quu_reg > 0)
        quu_safe = jnp.where(quu_reg > 0, quu_reg, 1.0)
        # The box-constrained step (exact for one action): the Newton step clipped to
        # the bounds, with no feedback where it is clipped.
        newton = -qu / quu_safe
        k = jnp.clip(newton, -1.0 - u_t, 1.0 - u_t)
        gain = jnp.where(k == newton, -qux_reg / quu_safe, 0.0)
        vx = qx + gain * quu * k + gain * qu + qux * k
        vxx = qxx + quu * jnp.outer(gain, gain) + jnp.outer(gain, qux) + jnp.outer(qux, gain)
        return (vx, 0.5 * (vxx + vxx.T), ok), (k, gain)

    init = (jnp.zeros(n, states.dtype), jnp.zeros((n, n), states.dtype), True)
    (_, _, ok), (k, gains) = jax.lax.scan(body, init, (a, b, grads, hessians, us), reverse=True)
    return k, gains, ok


def ilqr(
    step: Callable,
    cost: Callable,
    x0: jax.Array,
    actions: jax.Array,
    iterations: int = 100,
    mu: float = 1.0,
) -> Plan:
    """The plan that minimises sum_t cost(x_{t+1}, u_t) over len(actions) steps of
    `step(x, u) -> x'` from the state vector x0 [n], starting from `actions` [T] in
    [-1, 1]. Jittable and vmappable over starts."""
    if not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"ilqr: iterations={iterations!r} is invalid; expected an integer >= 1")
    x0 = jnp.asarray(x0)
    actions = jnp.clip(jnp.asarray(actions, x0.dtype), -1.0, 1.0)
    if actions.ndim != 1 or x0.ndim != 1:
        raise ValueError(
            f"ilqr: x0 has shape {x0.shape} and actions {actions.shape}; expected [n] and [T]"
        )
    alphas = jnp.asarray(_STEP_SIZES, x0.dtype)
    n, horizon = x0.shape[0], actions.shape[0]
    gains = jnp.zeros((horizon, n), x0.dtype)
    none = jnp.zeros((horizon, n), x0.dtype), jnp.zeros(horizon, x0.dtype), gains, 0.0
    states, actions, costs = _rollout(step, cost, x0, actions, *none)

    def iteration(carry, _):
        states, actions, total, gains, mu = carry
        k, new_gains, ok = _backward(step, cost, states, actions, mu)

        def attempt(alpha):
            return _rollout(step, cost, x0, actions, states[:-1], k, new_gains, alpha)

        tried_states, tried_actions, tried_costs = jax.vmap(attempt)(alphas)
        tried = tried_costs.sum(-1)
        tried = jnp.where(jnp.isfinite(tried), tried, jnp.inf)
        best = jnp.argmin(tried)
        better = ok & (tried[best] < total)
        states = jnp.where(better, tried_states[best], states)
        actions = jnp.where(better, tried_actions[best], actions)
        gains = jnp.where(better, new_gains, gains)
        total = jnp.where(better, tried[best], total)
        lowered = jnp.where(mu / 2 < 1e-6, 0.0, mu / 2)
        mu = jnp.where(better, lowered, jnp.clip(mu * 10, 1e-6, 1e10))
        return (states, actions, total, gains, mu), total

    first = costs.sum()
    init = (states, actions, first, gains, jnp.asarray(mu, x0.dtype))
    (states, actions, _, gains, _), history = jax.lax.scan(iteration, init, None, length=iterations)
    return Plan(actions, states, gains, jnp.concatenate([first[None], history]))


def track_plan(env: Env, params, plan: Plan, start):
    """The env states [T] and rewards [T] of `plan` run closed loop from `start` through
    `env.transition`: u_t = clip(plan.actions_t + plan.gains_t @ (x_t - plan.states_t))."""
    system = env.system
    state = system.state_cls.from_physics(system.from_vector(system.vector(start)))

    def body(state, inputs):
        planned, reference, gain = inputs
        action = jnp.clip(planned + gain @ (system.vector(state) - reference), -1.0, 1.0)
        next_state, reward, _, _ = env.transition(state, action, params)
        return next_state, (next_state, reward)

    inputs = (plan.actions, plan.states[:-1], plan.gains)
    _, (states, rewards) = jax.lax.scan(body, state, inputs)
    return states, rewards
