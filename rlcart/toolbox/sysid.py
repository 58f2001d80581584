"""System identification: fit physics parameters to observed trajectories by gradient
descent through the simulator.

Multiple shooting: every trajectory is cut into segments of `segment` steps; each
segment's start state is a free variable (initialised at the noisy observation), so
unknown initial conditions are estimated rather than assumed, and no simulated segment is
long enough for the pole's instability to blow up the loss. Positive parameters are fitted
in log space. The loss is the mean squared error between simulated and observed states,
each state component scaled by the spread of its observations.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import optax

from rlcart.systems.cartpole import SYSTEM, CartPoleParams, CartPoleState, state_vector
from rlcart.toolbox.sensitivity import rollout


def simulate(params: CartPoleParams, start: jax.Array, forces: jax.Array) -> jax.Array:
    """States [H, 4] after each of the forces [H] (newtons) from start [4]."""
    return state_vector(rollout(params, CartPoleState(*start), forces)[1])


def _segments(observed: jax.Array, forces: jax.Array, segment: int):
    """observed [B, T+1, 4], forces [B, T] -> starts [S, 4], forces [S, K], targets [S, K, 4]."""
    steps = forces.shape[1]
    count = steps // segment
    idx = jnp.arange(count) * segment
    starts = observed[:, idx]  # [B, count, 4]
    seg_forces = forces[:, : count * segment].reshape(forces.shape[0], count, segment)
    targets = jnp.stack(
        [observed[:, i + 1 : i + 1 + segment] for i in range(0, count * segment, segment)], axis=1
    )
    return starts.reshape(-1, 4), seg_forces.reshape(-1, segment), targets.reshape(-1, segment, 4)


def fit(
    params: CartPoleParams,
    observed: jax.Array,
    forces: jax.Array,
    fields: Sequence[str] = ("cart_mass", "pole_mass", "pole_half_length"),
    segment: int = 25,
    iterations: int = 2000,
    learning_rate: float = 0.02,
    method: str = "adam",
):
    """(fitted CartPoleParams, loss per iteration) for trajectories observed [B, T+1, 4] under
    forces [B, T] (newtons), starting the fields from their values in `params`.

    Every field in `fields` must be a positive number in `params` (a friction starts from a
    small positive guess, not None). Everything else (dt, integrator, gravity) is taken as
    known. `method`: "adam" (optax.adam at `learning_rate`), or "lbfgs" (optax.lbfgs with
    its zoom line search; `learning_rate` unused), far faster where the loss is a narrow
    valley, as with closed-loop data whose parameters trade off against each other.
    """
    if method not in ("adam", "lbfgs"):
        raise ValueError(f"fit: method={method!r} is unknown; expected 'adam' or 'lbfgs'")
    SYSTEM.check_field_names(fields, "field to fit")
    observed, forces = jnp.asarray(observed), jnp.asarray(forces)
    if (
        observed.ndim != 3
        or observed.shape[-1] != 4
        or forces.shape != observed.shape[:1] + (observed.shape[1] - 1,)
    ):
        raise ValueError(
            f"observed has shape {observed.shape} and forces {forces.shape}; "
            "expected [B, T+1, 4] and [B, T] with T >= 1"
        )
    if forces.shape[1] < segment:
        raise ValueError(
            f"trajectories of {forces.shape[1]} steps are shorter than segment={segment}"
        )
    for f in fields:
        value = getattr(params, f)
        if value is None or float(value) <= 0:
            raise ValueError(f"fit: {f}={value!r} needs a positive starting guess")
    starts, seg_forces, targets = _segments(observed, forces, segment)
    scale = jnp.std(observed.reshape(-1, 4), axis=0) + 1e-6

    def loss(variables):
        log_values, seg_starts = variables
        p = params.replace(**{f: jnp.exp(v) for f, v in zip(fields, log_values, strict=True)})
        sim = jax.vmap(lambda s, u: simulate(p, s, u))(seg_starts, seg_forces)
        start_err = (seg_starts - starts) / scale
        return jnp.mean(((sim - targets) / scale) ** 2) + jnp.mean(start_err**2) / segment

    init = (jnp.log(jnp.array([float(getattr(params, f)) for f in fields])), starts)
    if method == "adam":
        optimizer = optax.adam(learning_rate)

        def one_iteration(carry, _):
            variables, opt_state = carry
            value, grad = jax.value_and_grad(loss)(variables)
            updates, opt_state = optimizer.update(grad, opt_state, variables)
            return (optax.apply_updates(variables, updates), opt_state), value
    else:
        optimizer = optax.lbfgs()
        value_and_grad = optax.value_and_grad_from_state(loss)

        def one_iteration(carry, _):
            variables, opt_state = carry
            value, grad = value_and_grad(variables, state=opt_state)
            updates, opt_state = optimizer.update(
                grad, opt_state, variables, value=value, grad=grad, value_fn=loss
            )
            return (optax.apply_updates(variables, updates), opt_state), value

    (variables, _), history = jax.lax.scan(
        one_iteration, (init, optimizer.init(init)), None, length=iterations
    )
    fitted = params.replace(**{f: jnp.exp(v) for f, v in zip(fields, variables[0], strict=True)})
    return fitted, history


def excitation_data(
    params: CartPoleParams,
    key: jax.Array,
    num: int = 4,
    steps: int = 400,
    noise: float = 0.01,
    amplitude: float = 6.0,
):
    """(observed [num, steps+1, 4], forces [num, steps]) for identification experiments.

    Each trajectory starts near hanging (theta = pi +- 1, x +- 0.5, at rest) and is driven by
    a sum of three sines of random frequencies in 0.3-2 Hz (`amplitude` newtons), which
    swings the pole through large angles; the states are observed with Gaussian noise of
    std `noise` on every component.
    """
    k_x, k_theta, k_freq, k_noise = jax.random.split(key, 4)
    zeros = jnp.zeros(num)
    starts = jnp.stack(
        [
            jax.random.uniform(k_x, (num,), minval=-0.5, maxval=0.5),
            zeros,
            jnp.pi + jax.random.uniform(k_theta, (num,), minval=-1, maxval=1),
            zeros,
        ],
        1,
    )
    t = jnp.arange(steps) * params.dt
    freq = jax.random.uniform(k_freq, (num, 3), minval=0.3, maxval=2.0)
    forces = amplitude * (
        jnp.sin(2 * jnp.pi * freq[:, :1] * t)
        + jnp.sin(2 * jnp.pi * freq[:, 1:2] * t + 1.0)
        + 0.5 * jnp.sin(2 * jnp.pi * freq[:, 2:] * t + 2.0)
    )
    clean = jax.vmap(lambda s, f: jnp.concatenate([s[None], simulate(params, s, f)]))(
        starts, forces
    )
    return clean + noise * jax.random.normal(k_noise, clean.shape), forces
