"""The figures of README.md and docs/ rendered from their data.

A rendered block of a page sits between two markers, `<!-- rendered: NAME -->` and
`<!-- end: NAME -->`: a table, or one figure quoted in prose. `RENDERERS[NAME]` makes its
text from the JSON that measured it (under bench/results or studies/results; a JSON without
the provenance that bench/machine_info.write_report records is refused) or, for facts of
the code such as the tasks table, from the code itself.

    python bench/render.py           # rewrite every block (make docs)
    python bench/render.py --check   # write nothing; exit 1 naming each stale block

tests/test_docs.py runs the check, so a page that differs from what its data renders
fails the suite until the docs are rendered again.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"<!-- rendered: (\w+) -->(.*?)<!-- end: \1 -->", re.S)
PROVENANCE = ("command", "commit", "clean", "date", "machine", "versions")

RENDERERS: dict[str, Callable[[], str]] = {}


def renders(name: str):
    """Register the decorated function as the renderer of the blocks called `name`."""

    def register(fn: Callable[[], str]) -> Callable[[], str]:
        RENDERERS[name] = fn
        return fn

    return register


def load(relative: str) -> dict:
    """The result JSON at `relative` (from the project's root), refused (ValueError) unless
    it records its provenance."""
    report = json.loads((ROOT / relative).read_text())
    missing = [k for k in PROVENANCE if k not in report.get("provenance", {})]
    if missing:
        raise ValueError(
            f"{relative} has no provenance ({', '.join(missing)}): rerun the command that "
            "makes it (bench/machine_info.write_report records where a result came from)"
        )
    return report


def measured(report: dict) -> str:
    """'AMD EPYC, 2 cores, 2026-12-24: `python bench/...`': where a table's figures were
    measured, said once per table."""
    found = report["provenance"]
    machine = found["machine"]
    where = f"{machine['cpu']}, {machine['cores']} cores"
    if machine.get("accelerator"):
        where += f", {machine['accelerator']}"
    return f"{where}, {found['date'][:10]}: `{found['command']}`"


def table(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    """A markdown table; `align` has one character per column, "l" or "r" (default l)."""
    align = align or "l" * len(header)
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = [header, rule, *([c.replace("|", "\\|") for c in row] for row in rows)]
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)


def _first_clause(doc: str | None) -> str:
    """A docstring's first clause: up to its first ': ' or '. ', on one line."""
    text = " ".join((doc or "").split())
    return re.split(r"(?<=[^.]): |\. ", text, maxsplit=1)[0].rstrip(".")


def _number(value: float) -> str:
    return f"{value:g}"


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


def rendered(text: str) -> tuple[str, list[str]]:
    """`text` with every block rendered again, and the names of the blocks that changed."""
    changed = []

    def render(match: re.Match) -> str:
        name, old = match[1], match[2]
        if name not in RENDERERS:
            raise ValueError(f"no renderer for block {name!r}; known: {', '.join(RENDERERS)}")
        body = RENDERERS[name]()
        new = f"\n{body}\n" if old.startswith("\n") else body
        if new != old:
            changed.append(name)
        return f"<!-- rendered: {name} -->{new}<!-- end: {name} -->"

    return BLOCK.sub(render, text), changed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if stale")
    args = parser.parse_args()
    stale = []
    for page in PAGES:
        text = page.read_text()
        new, changed = rendered(text)
        stale += [f"{page.relative_to(ROOT)}: {name}" for name in changed]
        if changed and not args.check:
            page.write_text(new)
    if stale:
        verb = "differ from their data" if args.check else "rendered again"
        print(f"{len(stale)} block(s) {verb}:\n  " + "\n  ".join(stale))
    if stale and args.check:
        sys.exit(1)


if __name__ == "__main__":
    main()
