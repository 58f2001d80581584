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


def where(report: dict) -> str:
    """'AMD EPYC, 2 cores, 2026-12-24': the machine and the date of a report."""
    found = report["provenance"]
    machine = found["machine"]
    place = f"{machine['cpu']}, {machine['cores']} cores"
    if machine.get("accelerator"):
        place += f", {machine['accelerator']}"
    return f"{place}, {found['date'][:10]}"


def command(report: dict) -> str:
    return f"`{report['provenance']['command']}`"


def measured(report: dict) -> str:
    """'AMD EPYC, 2 cores, 2026-12-24: `python bench/...`': where a table's figures were
    measured, said once per table."""
    return f"{where(report)}: {command(report)}"


def sources_caption(reports: list[dict]) -> str:
    """One sentence naming the machine and date of every report, said once where they
    share them."""
    places = list(dict.fromkeys(where(r) for r in reports))
    if len(places) == 1:
        return f"Measured on {places[0]}."
    return "Measured on " + "; ".join(places) + "."


def table(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    """A markdown table; `align` has one character per column, "l" or "r" (default l)."""
    align = align or "l" * len(header)
    rule = ["---:" if a == "r" else "---" for a in align]
    escape = lambda cells: [c.replace("|", "\\|") for c in cells]
    lines = [escape(header), rule, *(escape(row) for row in rows)]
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
    if low.startswith("-"):
        return f"{low} to {high}"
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


# --- the Gymnasium adapter (bench/adapter_throughput.py) ---------------------------------

ADAPTER = "bench/results/adapter_throughput.json"


def _rate(value: float) -> str:
    """Steps per second: '41 k', '1.7 M'."""
    return f"{value / 1e6:.2g} M" if value >= 1e6 else f"{value / 1e3:.0f} k"


@renders("adapter_table")
def adapter_table() -> str:
    """docs/seeing.md's table: the adapters' env steps/s against Gymnasium's own CartPole
    (and its `sync` vector env where measured), medians."""
    report = load(ADAPTER)
    keyed = {(r["kind"], r["impl"], r["num_envs"]): r["steps_per_s"] for r in report["rows"]}
    rows = []
    for kind, num_envs in sorted(
        {(k, n) for k, _, n in keyed}, key=lambda kn: (kn[0] != "single", kn[1])
    ):
        ours, theirs = (
            keyed.get((kind, "rlcart", num_envs)),
            keyed.get((kind, "gymnasium", num_envs)),
        )
        sync = keyed.get((kind, "sync", num_envs))
        rows.append(
            [
                "`gym.make`" if kind == "single" else "`gym.make_vec`",
                f"{num_envs:,}",
                _rate(ours),
                _rate(theirs),
                "-" if sync is None else _rate(sync),
                _ratio(ours / theirs),
            ]
        )
    header = [
        "",
        "envs",
        "rlcart adapter",
        "Gymnasium CartPole",
        "Gymnasium `sync`",
        "adapter / Gymnasium",
    ]
    caption = f"Env steps/s, medians of {report['args']['repeats']}; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "lrrrrr")


@renders("devices_table")
def devices_table() -> str:
    """docs/devices.md's table: the simulator (the native step, LQR policy, SIM_ENVS envs)
    and APG's training on balance, on one device and on one device per core."""
    sim_report, speed = _sim()
    sim = {reduce: sim_figures(speed, reduce, "lqr", SIM_ENVS) for reduce in ("acc", "sum")}
    train = load(TRAIN_DEVICES)
    one, every = (train["results"][k] for k in ("apg_balance", "apg_balance_all_devices"))
    apg = lambda r: (
        f"{_msteps(r['env_steps_per_s'] / 1e6)} M steps/s, solved {_seconds(r['cold_solved_s'])}"
    )
    rows = [
        [
            f"simulator, {SIM_ENVS:,} envs, LQR policy, `VecEnv.rollout`",
            f"{_msteps(sim['sum']['rollout_one'])} M steps/s",
            f"{_msteps(sim['sum']['rollout_all'])} M steps/s",
            command(sim_report),
        ],
        [
            "the same, a `lax.scan` around `VecEnv.step` with per-env accumulators",
            f"{_msteps(sim['acc']['one'])} M steps/s",
            f"{_msteps(sim['acc']['all'])} M steps/s",
            "the same",
        ],
        [
            f"APG training on balance, {SIM_ENVS:,} envs, medians of 3 seeds",
            apg(one),
            apg(every),
            command(train),
        ],
    ]
    header = ["", "1 device", "2 devices (one per core)", "command"]
    caption = sources_caption([sim_report, train])
    return caption + "\n\n" + table(header, rows, "lrrl")


# --- parity with MuJoCo (bench/mujoco_parity.py) ----------------------------------------

PARITY = "bench/results/mujoco_parity.json"
PARITY_LABELS = {
    "inverted_pendulum_v5": "`inverted_pendulum_v5`",
    "without pole_tilt": "without `pole_tilt`",
    "a Hunt-Crossley wall instead": "a Hunt-Crossley wall instead (7.5e3 N/m, 2.8e4 N s/m^2)",
    "as modelled": "as modelled, float64",
    "without slider gravity": "without gravity's 1e-5 along the slider",
    "thin-rod inertia": "thin rods instead of capsules",
    "euler instead of rk4": "Euler instead of RK4",
    "without damping": "without joint damping",
}


def _error(value: float) -> str:
    """'2.9e-3' below 0.1, else two significant figures ('0.17', '2.1', '17')."""
    if value >= 0.1:
        return f"{value:.2g}"
    mantissa, exponent = f"{value:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _parity_rows(variants: dict, steps: list[str], solver_note: bool = False) -> list[list[str]]:
    rows = []
    for name, v in variants.items():
        at_limit = _error(v["one_step"]["at the limit"]["max"])
        solver = v.get("one_step_at_the_limit_mujoco_solver_to_1e-15")
        if solver_note and solver is not None:
            at_limit += f" ({_error(solver)} against MuJoCo's solver run to 1e-15)"
        opened = v["open_loop_median_max_error"]
        rows.append(
            [
                PARITY_LABELS.get(name, name),
                _error(v["one_step"]["away from the limit"]["max"]),
                at_limit,
            ]
            + [_error(opened[k]) for k in steps]
        )
    return rows


@renders("parity_pendulum")
def parity_pendulum() -> str:
    """docs/sim2sim.md's table: inverted_pendulum_v5's step against MuJoCo's, and what each
    term of the model is worth."""
    report = load(PARITY)
    steps = ["1", "10", "20", "30"]
    header = [
        "model", "one step, |x| < 0.8", "one step, at the limit (x in [0.9, 1.02])",
        "open loop after 1 step", "10", "20", "30",
    ]  # fmt: skip
    rows = _parity_rows(report["results"], steps, solver_note=True)
    caption = f"Largest error of the state, float64; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "lrrrrrr")


@renders("parity_inside")
def parity_inside() -> str:
    """How many of inverted_pendulum_v5's open loops are still inside after 30 steps."""
    counted = load(PARITY)["results"]["inverted_pendulum_v5"]["open_loop_trajectories_counted"]
    return f"{counted['30']} of {counted['1']}"


@renders("parity_double")
def parity_double() -> str:
    """docs/world.md's table: the double pendulum's step against MuJoCo's."""
    report = load(PARITY)
    steps = ["20", "60"]
    header = [
        "model",
        "one step, |x| < 0.8",
        "one step, at the limit",
        "open loop, 20 steps",
        "60 steps",
    ]
    rows = _parity_rows(report["inverted_double_pendulum_v5"], steps)
    caption = f"Largest error of a position or velocity; {measured(report)}."
    return caption + "\n\n" + table(header, rows, "lrrrr")


# --- the README's results (sim_throughput, train_bench, compare_agents) -----------------

TRAIN = "bench/results/train_bench.json"
TRAIN_DEVICES = "bench/results/train_bench_devices.json"
COMPARE = "bench/results/compare_agents.json"
COMPARE_WARM = "bench/results/compare_agents_warm.json"
AGENTS = {"apg": "APG", "shac": "SHAC", "ppo": "PPO"}


def _seconds(value: float) -> str:
    return f"{value:.1f} s"


def _env_steps(value: float) -> str:
    """'0.29 M', '1.47 M', '20.5 M'; '50 k' below 0.1 M."""
    if value < 1e5:
        return f"{value / 1e3:.0f} k"
    return f"{value / 1e6:.2f} M" if value < 1e6 else f"{value / 1e6:.3g} M"


def _compare(task: str, relative: str = COMPARE) -> tuple[dict, dict]:
    """(compare_agents' entry for `task`, a report of its own provenance: a report keeps the
    tasks of earlier runs, each with where it came from)."""
    report = load(relative)
    entry = report["tasks"][task]
    if "provenance" not in entry:
        raise ValueError(f"{relative}: task {task!r} has no provenance: rerun it")
    return entry, {"provenance": entry["provenance"]}


def _swingup() -> tuple[dict, dict]:
    """The warm swing-up comparison (`_compare`)."""
    return _compare("swingup", COMPARE_WARM)


@renders("results")
def results_table() -> str:
    """The README's headline figures: the simulator, time to solved for PPO on CartPole-v1
    (against PureJaxRL's own ppo.py) and for `make train`, and swing-up for every agent,
    each row with the command that measured it and where."""
    sim_report, speed = _sim()
    sim = sim_figures(speed, "acc", "lqr", SIM_ENVS)
    train = load(TRAIN)
    ppo, apg = train["results"]["ppo_cartpole_v1"], train["results"]["apg_balance"]
    anchor = _side_by_side(train)
    swing, swing_source = _swingup()
    steps = {a: swing[a]["median_solved_env_steps"] for a in AGENTS}
    secs = {a: swing[a]["median_solved_s"] for a in AGENTS}
    pjrl = (
        f"PureJaxRL `ppo.py` compile + run: {_seconds(anchor['total_s'])}"
        if anchor.get("total_s")
        else "-"
    )
    rows = [
        [
            f"simulator, CartPole-v1, {SIM_ENVS:,} envs, LQR policy",
            f"{_msteps(sim['all'])} M env steps/s",
            f"gymnax {_msteps(sim['gymnax'])} M, Gymnasium's vector env "
            f"{_msteps(sim['gymnasium'])} M",
            command(sim_report),
        ],
        [
            "PPO to return 475 on CartPole-v1, from the start, compile included",
            f"{_seconds(ppo['cold_solved_s'])} cold, {_seconds(ppo['warm_solved_s'])} warm "
            "(changed lr and seed)",
            pjrl,
            command(train),
        ],
        [
            "`make train` (APG balance) solved, whole process",
            f"{_seconds(apg['cold_process_s'])} cold, {_seconds(apg['warm_process_s'])} warm "
            "(changed lr, pole mass, seed)",
            "-",
            "the same",
        ],
        [
            "swing-up, env steps to solved",
            f"SHAC {_env_steps(steps['shac'])}, APG {_env_steps(steps['apg'])}",
            f"PPO {_env_steps(steps['ppo'])}",
            command(swing_source),
        ],
        [
            "swing-up, seconds to solved (warm, a new seed)",
            f"SHAC {_seconds(secs['shac'])}, APG {_seconds(secs['apg'])}",
            f"PPO {_seconds(secs['ppo'])}",
            "the same",
        ],
    ]
    caption = sources_caption([sim_report, train, swing_source])
    return caption + "\n\n" + table(["what", "rlcart", "anchor", "command"], rows)


def _side_by_side(train: dict) -> dict:
    """train_bench's PureJaxRL figures where they ran in the same run as rlcart's, else {}
    (figures a report carries from an earlier run are not quoted beside its own)."""
    anchor = train.get("purejaxrl") or {}
    return anchor if anchor.get("source") == "run side by side" else {}


TRAIN_JOBS = {
    "apg_balance": "`train.py agent=apg num_envs=4096` (balance)",
    "ppo_cartpole_v1": "`train.py agent=ppo env=cartpole_v1`",
    "ppo_balance": "`train.py agent=ppo env=balance`",
    "apg_balance_all_devices": "`train.py agent=apg num_envs=4096 devices=all` (balance)",
}


@renders("train_table")
def train_table() -> str:
    """docs/benchmarks.md's training table: each job's seconds to solved cold and warm, env
    steps, whole process, start-up, compile and training, and PureJaxRL's ppo.py."""
    train = load(TRAIN)
    one = lambda v: f"{v:.1f}"
    rows = []
    for name, job in TRAIN_JOBS.items():
        r = train["results"].get(name)
        if r is None:
            continue
        programs = "/".join(one(r[f"cold_compile_{p}_s"]) for p in ("init", "chunk", "evaluate"))
        rows.append(
            [
                job,
                f"{one(r['cold_solved_s'])} / {one(r['warm_solved_s'])}",
                _env_steps(r["solved_env_steps"]),
                f"{one(r['cold_process_s'])} / {one(r['warm_process_s'])} "
                f"({_ratio(r['warm_over_cold_process'])})",
                one(r["cold_startup_s"]),
                f"{one(r['cold_compile_s'])} ({programs})",
                one(r["warm_compile_s"]),
                one(r["cold_train_s"]),
            ]
        )
    anchor = _side_by_side(train)
    if anchor.get("total_s"):
        rows.append(
            [
                "PureJaxRL `ppo.py`, gymnax CartPole-v1 (compile + run)",
                one(anchor["total_s"]),
                "0.5 M (all)",
                "-",
                "-",
                one(anchor["compile_s"]),
                "-",
                one(anchor["run_s"]),
            ]
        )
    header = [
        "job (tuned defaults)", "solved, cold / warm", "env steps", "process cold / warm",
        "start-up", "compile cold (init / chunk / eval)", "compile warm", "training",
    ]  # fmt: skip
    seeds = len(train["results"]["apg_balance"]["runs"])
    caption = f"Seconds, medians of {seeds} seeds; {measured(train)}."
    return caption + "\n\n" + table(header, rows, "l" + "r" * 7)


@renders("train_findings")
def train_findings() -> str:
    """What the training table says, in figures of the same JSON."""
    train = load(TRAIN)
    apg, ppo = train["results"]["apg_balance"], train["results"]["ppo_cartpole_v1"]
    anchor = _side_by_side(train)
    share = lambda r: f"{100 * r['cold_compile_share_of_solved']:.0f}%"
    warm = _span([apg["warm_compile_s"], ppo["warm_compile_s"]], lambda v: f"{v:.1f} s")
    lines = [
        f"- Compiling is most of every cold run: {share(apg)} of APG's time to solved, "
        f"{share(ppo)} of PPO's on CartPole-v1. Warm, every program loads from the program "
        f"store (no tracing, lowering or compiling: {warm} for all three), and the whole "
        f"process takes {_ratio(apg['warm_over_cold_process'])} (APG) and "
        f"{_ratio(ppo['warm_over_cold_process'])} (PPO) of the cold one.",
    ]
    if anchor.get("total_s"):
        totals = [r["total_s"] for r in anchor["runs"]]
        lines.append(
            f"- rlcart's PPO reaches 475 on CartPole-v1 in "
            f"{_ratio(ppo['cold_solved_s'] / anchor['total_s'])} PureJaxRL's compile + run "
            f"cold ({_seconds(ppo['cold_solved_s'])} against {_seconds(anchor['total_s'])}) "
            f"and in {_ratio(ppo['warm_solved_s'] / anchor['total_s'])} warm "
            f"({_seconds(ppo['warm_solved_s'])}); PureJaxRL's seeds took "
            f"{_span(totals, lambda v: f'{v:.1f} s')}."
        )
    startup = [r["cold_startup_s"] for r in train["results"].values()]
    lines.append(
        f"- Start-up (imports, composing and checking the config) takes "
        f"{_span(startup, lambda v: f'{v:.1f} s')}; tensorboardX is imported on a thread "
        "while the run compiles."
    )
    return "\n".join(lines)


@renders("warm_over_cold")
def warm_over_cold() -> str:
    """A second process's whole time over the first's (changed numbers, programs loaded
    from the store), across train_bench's runs."""
    train = load(TRAIN)
    ratios = [r["warm_over_cold_process"] for r in train["results"].values()]
    return _span(ratios, _ratio)


def _compare_table(task: str) -> str:
    """compare_agents' cold runs of `task`: each agent's medians to the reference return and
    to solved, at the fixed budget, at the end, its compile and its speed."""
    entry, source = _compare(task)
    budget = f"{entry['budget_s']:.0f} s"
    reference = "median_reference_env_steps" in entry["apg"] and task == "swingup"
    rows = []
    for agent, label in AGENTS.items():
        r = entry[agent]
        nums = lambda key, fmt, r=r: "-" if r.get(key) is None else fmt(r[key])
        cells = [label]
        if reference:
            cells += [
                nums("median_reference_env_steps", _env_steps),
                nums("median_reference_s", _seconds),
            ]
        cells += [
            nums("median_solved_env_steps", _env_steps),
            nums("median_solved_s", _seconds),
            f"{nums('median_budget_return', lambda v: f'{v:.1f}')} / "
            f"{nums('median_budget_success', lambda v: f'{v:.3f}')}",
            f"{nums('median_final_return', lambda v: f'{v:.1f}')} / "
            f"{nums('median_final_success', lambda v: f'{v:.3f}')} "
            f"({_env_steps(r['median_env_steps'])})",
            nums("median_compile_s", _seconds),
            nums("median_env_steps_per_s", lambda v: f"{v / 1e6:.2f}"),
        ]
        rows.append(cells)
    header = ["agent (tuned defaults)"]
    if reference:
        header += ["to -450: env steps", "to -450: s"]
    header += [
        "solved: env steps", "solved: s", f"at {budget}: return / success",
        "final return / success (env steps)", "compile", "M env steps/s",
    ]  # fmt: skip
    seeds = len(entry["seeds"])
    caption = f"Medians of {seeds} seeds, seconds from the process start, cold; {measured(source)}."
    return caption + "\n\n" + table(header, rows, "l" + "r" * (len(header) - 1))


@renders("compare_swingup")
def compare_swingup() -> str:
    return _compare_table("swingup")


@renders("compare_balance")
def compare_balance() -> str:
    return _compare_table("balance")


@renders("compare_findings")
def compare_findings() -> str:
    """What the cold comparison says, in its own figures."""
    swing, _ = _compare("swingup")
    balance, _ = _compare("balance")
    to_ref = lambda e, a: e[a]["median_reference_env_steps"] or e[a]["median_solved_env_steps"]
    fewer = lambda e, a, steps: _ratio(steps(e, a) / steps(e, "shac"))
    solved = lambda e, a: e[a]["median_solved_env_steps"]
    secs = {a: _seconds(swing[a]["median_solved_s"]) for a in AGENTS}
    ratio = _ratio(swing["shac"]["median_solved_s"] / swing["ppo"]["median_solved_s"])
    finals = _span([swing[a]["median_budget_return"] for a in AGENTS], lambda v: f"{v:.0f}")
    return "\n".join(
        [
            f"- SHAC reaches the swing-up reference with {fewer(swing, 'ppo', to_ref)} fewer "
            f"env steps than PPO and {fewer(swing, 'apg', to_ref)} fewer than APG. On balance "
            f"it needs {fewer(balance, 'ppo', solved)} fewer than PPO and "
            f"{fewer(balance, 'apg', solved)} fewer than APG.",
            "- In wall-clock time from the process start, cold, the three are close: on "
            f"swing-up APG {secs['apg']}, SHAC {secs['shac']}, PPO {secs['ppo']} (SHAC "
            f"{ratio} PPO's time). Compiling and start-up are most of every run.",
            f"- All three end near the same return on swing-up ({finals} at the budget), above "
            "the energy-pumping + LQR reference (-450).",
        ]
    )


@renders("compare_warm")
def compare_warm() -> str:
    """The warm swing-up comparison: seconds and env steps to solved per agent."""
    swing, source = _swingup()
    parts = [
        f"{AGENTS[a]} {_seconds(swing[a]['median_solved_s'])} "
        f"({_env_steps(swing[a]['median_solved_env_steps'])})"
        for a in ("apg", "shac", "ppo")
    ]
    return f"{', '.join(parts)}; {measured(source)}"


@renders("swingup_gain")
def swingup_gain() -> str:
    """SHAC over PPO on swing-up, in env steps and in seconds to solved (warm runs)."""
    swing, _ = _swingup()
    steps = swing["shac"]["median_solved_env_steps"] / swing["ppo"]["median_solved_env_steps"]
    secs = swing["shac"]["median_solved_s"] / swing["ppo"]["median_solved_s"]
    return f"SHAC needs {_ratio(steps)} PPO's env steps on swing-up and {_ratio(secs)} its seconds"


# --- how often the defaults solve (bench/seeds.py) ---------------------------------------

SEEDS = "bench/results/seeds.json"


def _never(value: float | None, fmt: Callable[[float], str]) -> str:
    return "never" if value is None else fmt(value)


def seeds_table(relative: str = SEEDS) -> str:
    """A seeds report's table: per (agent, task) pair, seeds solved, env steps and seconds
    to solved (median [IQR]; a seed that never meets the bar counts as never) and the final
    return's IQM [95% CI]. Every pair must carry its own provenance (seeds.py --update keeps
    earlier runs' pairs); the caption names the machines and dates they span."""
    report = load(relative)
    rows, sources = [], []
    for name, pair in report["pairs"].items():
        if "provenance" not in pair:
            raise ValueError(f"{relative}: pair {name!r} has no provenance: rerun it")
        sources.append({"provenance": pair["provenance"]})
        a = pair["aggregate"]
        steps, secs, ci = (
            a["env_steps_to_solved"],
            a["seconds_to_solved"],
            a["final_return_iqm_ci95"],
        )
        iqr = lambda q, fmt: (
            f"{_never(q['median'], fmt)} [{_never(q['q25'], fmt)}, {_never(q['q75'], fmt)}]"
        )
        one = lambda v: f"{v:.1f}"
        rows.append(
            [
                name,
                f"{round(a['solved_fraction'] * a['seeds'])}/{a['seeds']}",
                iqr(steps, _env_steps),
                iqr(secs, one),
                "-" if ci is None else f"{a['final_return_iqm']:.1f} [{ci[0]:.1f}, {ci[1]:.1f}]",
            ]
        )
    header = [
        "agent, task", "solved", "env steps to solved: median [IQR]",
        "seconds to solved: median [IQR]", "final return: IQM [95% CI]",
    ]  # fmt: skip
    seeds = report["seeds"]
    caption = f"Seeds {seeds[0]}-{seeds[-1]}. {sources_caption(sources)}"
    return caption + "\n\n" + table(header, rows, "lrrrr")


@renders("seeds")
def seeds_main() -> str:
    return seeds_table(SEEDS)


@renders("seeds_heldout")
def seeds_heldout() -> str:
    return seeds_table("bench/results/seeds_heldout.json")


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
