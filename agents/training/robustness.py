"""Robustness of a trained policy over a grid of physics parameters."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from agents.training.evaluation import evaluate


def robustness_grid(trainer, state, grid: dict[str, list[float]], key: jax.Array) -> dict:
    """Evaluate seed 0's policy of `state` on every combination of two parameters.

    grid: {name_a: values_a, name_b: values_b}. Returns the values and, per metric of
    `evaluate`, an array [len(values_a), len(values_b)]; one jitted, vmapped evaluation.
    """
    if len(grid) != 2 or not all(len(v) >= 1 for v in grid.values()):
        raise ValueError(f"grid={grid!r} is invalid; expected two fields with values each")
    trainer.task.system.check_field_names(grid, "grid field")
    (name_a, values_a), (name_b, values_b) = grid.items()
    a, b = np.meshgrid(np.asarray(values_a, float), np.asarray(values_b, float), indexing="ij")
    policy = jax.tree.map(lambda x: x[0], trainer.agent.policy_params(state))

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
