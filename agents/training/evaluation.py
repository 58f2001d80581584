"""Evaluating a policy. Each rollout function is one closed-loop rollout
(`rlcart.policy_rollout`, deterministic actions, no reset) reduced to what it measures, pure
and jittable. The robustness grid evaluates a trained policy over a grid of physics
parameters (one jitted, vmapped evaluation); `format_table` and `save_heatmap` show it.

`act` is an agent's `act(policy_params, obs, key, deterministic)`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import rlcart
from rlcart.toolbox.control import linearize_step, lqr_gain

EVAL_METRICS = ("return_mean", "return_std", "length_mean", "success")


def _episodes(venv: rlcart.VecEnv, env_params, act, policy_params, key: jax.Array):
    """One episode per env from the reset distribution of `key`: its Trajectory [T, N]."""
    _, state = venv.reset(key, env_params)
    policy = lambda obs: act(policy_params, obs, key, True)
    _, trajectory = rlcart.policy_rollout(venv, env_params, policy, state.env, env_params.max_steps)
    return trajectory


def evaluate(venv: rlcart.VecEnv, env_params, act, policy_params, key: jax.Array):
    """One episode per env from the reset distribution, deterministic actions, no reset.

    Returns return_mean, return_std, length_mean and success (the fraction of episodes that
    succeed: by the task's `success`, or by reaching `max_steps` without terminating), each
    a scalar (EVAL_METRICS).
    """
    trajectory = _episodes(venv, env_params, act, policy_params, key)
    returns = trajectory.episode_return()
    task = venv.env.task
    if task.success is None:
        success = trajectory.survived()
    else:
        success = task.success(env_params, trajectory.state) & trajectory.survived()
    return {
        "return_mean": returns.mean(),
        "return_std": returns.std(),
        "length_mean": trajectory.episode_length().mean(),
        "success": success.mean(),
    }


def balance_cost(
    venv: rlcart.VecEnv,
    env_params,
    act,
    policy_params,
    key: jax.Array,
    q_diag: Sequence[float] | None = None,
    r: float = 1.0,
) -> jax.Array:
    """Mean over episodes of sum_t x_t' Q x_t + r F_t^2 (F in newtons, x the system's state
    vector, Q = diag(q_diag), default I) until termination or `max_steps`, deterministic
    actions from the reset distribution of `key`: the quadratic cost that learned policies
    are scored by against LQR's."""
    trajectory = _episodes(venv, env_params, act, policy_params, key)
    x = venv.env.task.system.vector(trajectory.state)  # [T, N, n]
    q = jnp.ones(x.shape[-1]) if q_diag is None else jnp.asarray(q_diag)
    step_cost = x**2 @ q + r * trajectory.force**2
    return jnp.where(trajectory.alive, step_cost, 0.0).sum(0).mean()


def lqr_act(env: rlcart.Env, env_params):
    """(act, policy_params) of the discrete LQR controller about the state vector's zero
    (upright at rest) in `act`'s signature, for a continuous task that observes its
    system's state vector (`Task.compare_lqr`): u = -K obs, in actions, for the cost
    `balance_cost` scores (Q = I, R = 1 per newton squared) of the system's step
    linearised there (rlcart.vector_step)."""
    step = rlcart.vector_step(env, env_params)
    a, b = linearize_step(step, jnp.zeros(env.task.obs_size), jnp.zeros(1))
    newtons = env.force(jnp.ones(()), env_params)  # the force of action 1
    gain, _ = lqr_gain(a, b, r=newtons**2)

    def act(gain, obs, key, deterministic):
        del key, deterministic
        return -(obs @ gain[0])

    return act, gain


def record_episode(env: rlcart.Env, env_params, act, policy_params, key: jax.Array):
    """One deterministic episode from `env.reset(key)`, for rendering.

    Returns (states, forces, length): an env state of [max_steps + 1] (the start, then each
    step's state; past `length` the states are not part of the episode), forces
    [max_steps] in newtons (0 after termination) and the episode's length in steps.
    """
    _, start = env.reset(key, env_params)
    policy = lambda obs: act(policy_params, obs, key, True)
    batch = jax.tree.map(lambda leaf: leaf[None], start)
    _, trajectory = rlcart.policy_rollout(
        rlcart.VecEnv(env, 1), env_params, policy, batch, env_params.max_steps
    )
    one = jax.tree.map(lambda leaf: leaf[:, 0], trajectory)
    prepend = lambda first, rest: jnp.concatenate([first[None], rest])
    states = jax.tree.map(prepend, start, one.state)
    return states, jnp.where(one.alive, one.force, 0.0), one.alive.sum()


def diagnostics(
    venv: rlcart.VecEnv, env_params, act, policy_params, key: jax.Array, horizons: Sequence[int]
) -> dict[str, jax.Array]:
    """{f"{name}_h{H}": value} gradient diagnostics (rlcart.diagnostics) of the deterministic
    policy, differentiating everything `act` takes."""
    policy = lambda pp, obs: act(pp, obs, key, True)
    found = rlcart.diagnostics.gradient_diagnostics(
        venv, env_params, policy, policy_params, key, horizons
    )
    return {f"{name}_h{h}": value for h, values in found.items() for name, value in values.items()}


def robustness_grid(trainer, state, grid: dict[str, list[float]], key: jax.Array) -> dict:
    """Evaluate seed 0's policy of `state` on every combination of two parameters.

    trainer: the run's `Trainer`; grid: {name_a: values_a, name_b: values_b}. Returns the
    values and, per metric of `evaluate`, an array [len(values_a), len(values_b)]; one
    jitted, vmapped evaluation.
    """
    if len(grid) != 2 or not all(len(v) >= 1 for v in grid.values()):
        raise ValueError(f"grid={grid!r} is invalid; expected two fields with values each")
    trainer.task.system.check_field_names(grid, "grid field")
    (name_a, values_a), (name_b, values_b) = grid.items()
    a, b = np.meshgrid(np.asarray(values_a, float), np.asarray(values_b, float), indexing="ij")
    policy = trainer.member_policy(state)

    @jax.jit
    def run(va, vb):
        def one(x, y):
            params = trainer.env_params.replace(**{name_a: x, name_b: y})
            return evaluate(trainer.eval_venv, params, trainer.agent.act, policy, key)

        return jax.vmap(one)(va, vb)

    metrics = jax.device_get(run(jnp.asarray(a.ravel()), jnp.asarray(b.ravel())))
    return {
        "axes": {name_a: list(values_a), name_b: list(values_b)},
        **{k: np.asarray(v).reshape(a.shape) for k, v in metrics.items()},
    }


def format_table(result: dict, metric: str = "success") -> str:
    """A plain-text table of `metric` over the grid."""
    (name_a, va), (name_b, vb) = result["axes"].items()
    lines = [
        f"{metric}: rows {name_a}, columns {name_b}",
        f"{'':>8s} " + " ".join(f"{v:7.3g}" for v in vb),
    ]
    for i, x in enumerate(va):
        lines.append(f"{x:8.3g} " + " ".join(f"{v:7.3f}" for v in result[metric][i]))
    return "\n".join(lines)


def save_heatmap(result: dict, path: Path, metric: str = "success", title: str = "") -> Path:
    """A PNG heat map of `metric` over the grid."""
    # Imported here, not at the top: matplotlib loads only for the picture.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (name_a, va), (name_b, vb) = result["axes"].items()
    fig, ax = plt.subplots(figsize=(5, 4))
    image = ax.imshow(
        result[metric],
        origin="lower",
        vmin=0.0,
        vmax=1.0 if metric == "success" else None,
        cmap="viridis",
        aspect="auto",
    )
    ax.set_xticks(range(len(vb)), [f"{v:.3g}" for v in vb])
    ax.set_yticks(range(len(va)), [f"{v:.3g}" for v in va])
    ax.set_xlabel(name_b)
    ax.set_ylabel(name_a)
    ax.set_title(title or metric)
    fig.colorbar(image, ax=ax, label=metric)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
