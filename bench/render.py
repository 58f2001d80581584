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


def _span(values, fmt: Callable[[float], str]) -> str:
    """'1.5-1.7x': the smallest and the largest of `values` as `fmt` writes them (one figure
    when they write alike)."""
    low, high = fmt(min(values)), fmt(max(values))
    if low == high:
        return low
    unit = re.search(r"[^\d.,]*$", low)[0]  # '1.5x' and '1.7x' -> '1.5-1.7x'
    return f"{low.removesuffix(unit)}-{high}" if unit and high.endswith(unit) else f"{low}-{high}"


def _ratio(value: float) -> str:
    return f"{value:.2f}x" if value < 10 else f"{value:.1f}x"


def _msteps(value: float) -> str:
    return f"{value:,.0f}" if value >= 10 else f"{value:.1f}"


# --- the simulator (bench/sim_throughput.py) ---------------------------------------------

SIM = "bench/results/sim_throughput.json"
SIM_ENVS = 4096  # the size the pages quote
SIM_POLICIES = ("lqr", "lean_rate", "naive", "two_obs", "right")


def _sim() -> tuple[dict, Callable[..., float | None]]:
    """(the report, speed(reduce, policy, num_envs, impl) -> M env steps/s or None)."""
    report = load(SIM)
    keyed = {(r["reduce"], r["policy"], r["num_envs"], r["impl"]): r for r in report["rows"]}

    def speed(reduce, policy, num_envs, impl):
        row = keyed.get((reduce, policy, num_envs, impl))
        return None if row is None else row["msteps_per_s"]

    def kernels(reduce, policy, num_envs, impl):
        return keyed.get((reduce, policy, num_envs, impl), {}).get("kernels_per_step")

    speed.kernels = kernels
    return report, speed


def sim_figures(speed, reduce: str, policy: str, num_envs: int) -> dict:
    """The figures of one (reduce, policy, size) group of the simulator's rows: each way's
    speed, the best rlcart row (the rollout where it sums over envs on every step) over
    Gymnasium's, and the two cores over the faster one-device row."""
    get = lambda impl: speed(reduce, policy, num_envs, impl)
    ways = {
        "all": get("rlcart VecEnv/all"),
        "rollout_all": get("rlcart rollout/all"),
        "one": get("rlcart VecEnv"),
        "rollout_one": get("rlcart rollout"),
        "jax": get("rlcart VecEnv/jax"),
        "vmap": get("rlcart vmap(step)"),
        "gymnax": get("gymnax"),
        "gymnasium": get("gymnasium"),
    }
    best = ways["rollout_all"] if reduce == "sum" and ways["rollout_all"] else ways["all"]
    one = max((v for v in (ways["one"], ways["rollout_one"]) if v), default=None)
    ways["over_gymnasium"] = best / ways["gymnasium"] if best and ways["gymnasium"] else None
    ways["over_one"] = best / one if best and one else None
    return ways


@renders("sim_table")
def sim_table() -> str:
    """docs/throughput.md's table: every policy and reduction at SIM_ENVS envs."""
    report, speed = _sim()
    cell = lambda v, f=_msteps: "-" if v is None else f(v)
    rows = []
    for reduce in ("acc", "sum"):
        for policy in SIM_POLICIES:
            f = sim_figures(speed, reduce, policy, SIM_ENVS)
            kernels = [
                speed.kernels(reduce, policy, SIM_ENVS, i)
                for i in ("rlcart VecEnv", "rlcart rollout")
            ]
            rows.append(
                [reduce, policy]
                + [
                    cell(f[k])
                    for k in (
                        "all",
                        "rollout_all",
                        "one",
                        "rollout_one",
                        "jax",
                        "vmap",
                        "gymnax",
                        "gymnasium",
                    )
                ]
                + [cell(f["over_gymnasium"], _ratio), cell(f["over_one"], _ratio)]
                + ["/".join(str(k) for k in kernels if k) or "-"]
            )
    header = [
        "reduce", "policy", "rlcart, 2 cores", "`rollout`, 2 cores", "rlcart, 1 device",
        "`rollout`, 1 device", "JAX step, 1 device", "`vmap(env.step)`", "gymnax",
        "Gymnasium vector", "best / Gymnasium", "2 cores / best 1 device", "kernels per step",
    ]  # fmt: skip
    caption = f"M env steps/s at {SIM_ENVS:,} envs; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "ll" + "r" * 11)


@renders("sim_headline")
def sim_headline() -> str:
    """The README's simulator row: the fastest way at SIM_ENVS envs under the LQR policy
    against the anchors of the same run."""
    report, speed = _sim()
    f = sim_figures(speed, "acc", "lqr", SIM_ENVS)
    return (
        f"| simulator, CartPole-v1, {SIM_ENVS:,} envs, LQR policy | {_msteps(f['all'])} M env "
        f"steps/s ({_ratio(f['over_gymnasium'])} Gymnasium's) | gymnax {_msteps(f['gymnax'])} M, "
        f"Gymnasium's vector env {_msteps(f['gymnasium'])} M | {measured(report)} |"
    )


@renders("sim_policies")
def sim_policies() -> str:
    """The policies and their mean episode lengths at SIM_ENVS envs (the native rows)."""
    report, _ = _sim()
    words = {
        "lqr": "`lqr`",
        "lean_rate": "`lean_rate`",
        "naive": "`naive` (push towards the lean)",
        "two_obs": "`two_obs` (x_dot + theta, uneven)",
        "right": "`right` (always push right)",
    }
    lengths = {}
    for r in report["rows"]:
        if r["impl"] == "rlcart VecEnv" and r["num_envs"] == SIM_ENVS and r["reduce"] == "acc":
            lengths[r["policy"]] = r["num_envs"] * r["steps"] / max(r["episodes"], 1)
    return ", ".join(f"{words[p]} {lengths[p]:.3g}" for p in SIM_POLICIES if p in lengths)


@renders("sim_fast_path")
def sim_fast_path() -> str:
    """The fast path's speed: VecEnv on every core at SIM_ENVS envs, LQR policy."""
    _, speed = _sim()
    return f"{_msteps(speed('acc', 'lqr', SIM_ENVS, 'rlcart VecEnv/all'))} M steps/s"


@renders("sim_native_over_jax")
def sim_native_over_jax() -> str:
    """The native step over the JAX step on one device, across the policies (acc rows),
    at SIM_ENVS envs and at the largest size measured."""
    report, speed = _sim()
    sizes = sorted({r["num_envs"] for r in report["rows"]})
    spans = []
    for n in (SIM_ENVS, sizes[-1]):
        ratios = [
            speed("acc", p, n, "rlcart VecEnv") / speed("acc", p, n, "rlcart VecEnv/jax")
            for p in SIM_POLICIES
        ]
        spans.append(f"{_span(ratios, _ratio)} at {n:,} envs")
    return "; ".join(dict.fromkeys(spans))


@renders("sim_kernels")
def sim_kernels() -> str:
    """Kernels per step of the native and the JAX one-device loops (acc rows)."""
    _, speed = _sim()
    count = lambda impl: [speed.kernels("acc", p, SIM_ENVS, impl) for p in SIM_POLICIES]
    fmt = lambda v: f"{v:.0f}"
    native, jax_step = (_span(count(impl), fmt) for impl in ("rlcart VecEnv", "rlcart VecEnv/jax"))
    return f"{native} kernels per step against {jax_step}"


@renders("sim_short_episodes")
def sim_short_episodes() -> str:
    """The native one-device speed of the policies whose episodes last about 10 steps, as a
    share of the LQR policy's (500-step episodes)."""
    _, speed = _sim()
    full = speed("acc", "lqr", SIM_ENVS, "rlcart VecEnv")
    shares = [speed("acc", p, SIM_ENVS, "rlcart VecEnv") / full for p in ("two_obs", "right")]
    return _span([100 * v for v in shares], lambda v: f"{v:.0f}%")


@renders("sim_sum")
def sim_sum() -> str:
    """Summing over envs on every step across two cores: the scan around step against
    VecEnv.rollout, and the rollout over the faster one-device row (sum rows)."""
    _, speed = _sim()
    groups = [sim_figures(speed, "sum", p, SIM_ENVS) for p in SIM_POLICIES]
    scan = _span([g["all"] for g in groups], _msteps)
    rollout = _span([g["rollout_all"] for g in groups], _msteps)
    over = _span([g["over_one"] for g in groups], _ratio)
    return (
        f"a scan around `VecEnv.step` ran at {scan} M steps/s, `VecEnv.rollout` at {rollout} M "
        f"({over} the faster one-device row)"
    )


@renders("sim_cores")
def sim_cores() -> str:
    """Two cores over one device (the native step, acc rows) at each size measured."""
    report, speed = _sim()
    sizes = sorted({r["num_envs"] for r in report["rows"]})
    parts = []
    for n in sizes:
        ratios = [
            speed("acc", p, n, "rlcart VecEnv/all") / speed("acc", p, n, "rlcart VecEnv")
            for p in SIM_POLICIES
        ]
        parts.append(f"{_span(ratios, _ratio)} at {n:,} envs")
    return ", ".join(parts)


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
