"""The tasks table, from the registry and the tuned configs (a fact of the code)."""

from __future__ import annotations

import re

from rendering.core import ROOT, _first_clause, _number, renders, table


@renders("tasks")
def tasks_table() -> str:
    """Every registered task: its system and Gymnasium id, observation, action, reward,
    episode length, success, the solved bar, and the agents with tuned defaults for it."""
    import jax.numpy as jnp

    import rlcart

    tuned = sorted(p.stem for p in (ROOT / "configs" / "tuned").glob("*.yaml"))
    rows = []
    for name in rlcart.registered():
        task = rlcart.get_task(name)
        params = task.default_params
        if task.num_actions:
            newtons = float(task.force(params, jnp.asarray(1)))
            action = f"{task.num_actions} discrete (+-{_number(newtons)} N)"
        else:
            newtons = float(task.force(params, jnp.asarray(1.0)))
            action = f"[-1, 1] ({_number(newtons)} N at 1)"
        seconds = params.max_steps * float(params.dt)
        success = "lasting all its steps"
        if task.success is not None:  # its docstring: "[N]: what counts, ..."
            success = _first_clause(re.sub(r"^\s*\[N\]:", "", task.success.__doc__ or ""))
        solved = " and ".join(f"{metric} >= {_number(bar)}" for metric, bar in task.solved)
        agents = [t.split("_", 1)[0] for t in tuned if t.split("_", 1)[1] == name]
        rows.append(
            [
                f"`{name}`",
                f"{task.system.name} (`{task.gym_id}`)",
                f"{task.obs_size} floats",
                action,
                _first_clause(task.reward.__doc__),
                f"{params.max_steps} steps, {_number(seconds)} s",
                success,
                solved or "-",
                ", ".join(agents) or "-",
            ]
        )
    header = [
        "task",
        "system (Gymnasium id)",
        "observation",
        "action",
        "reward",
        "episode",
        "success",
        "solved when",
        "tuned defaults",
    ]
    return table(header, rows)
