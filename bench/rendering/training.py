"""Training: the README's results, time to result and the agents compared
(bench/train_bench.py, bench/compare_agents.py), and what a sweep costs (bench/sweep_cost.py)."""

from __future__ import annotations

from rendering.core import (
    _env_steps,
    _msteps,
    _ratio,
    _seconds,
    _span,
    command,
    load,
    measured,
    renders,
    sources_caption,
    table,
    where,
)
from rendering.simulator import SIM_ENVS, _sim, sim_figures

TRAIN = "bench/results/train_bench.json"
TRAIN_DEVICES = "bench/results/train_bench_devices.json"
COMPARE = "bench/results/compare_agents.json"
COMPARE_WARM = "bench/results/compare_agents_warm.json"
AGENTS = {"apg": "APG", "shac": "SHAC", "ppo": "PPO"}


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


# --- training, sweeps and plots (bench/train_bench.py, bench/sweep_cost.py) --------------

SWEEP_COST = ("bench/results/sweep_cost.json", "bench/results/sweep_cost_apg.json")
SWEEP_JOBS = {
    "ppo_cartpole_v1": ("PPO", "PPO on cartpole_v1", "4 envs"),
    "apg_balance": ("APG", "APG on balance", "4,096 envs"),
}


@renders("apg_solved")
def apg_solved() -> str:
    """`make train`'s job: updates and env steps to solved, its compile and training (cold)."""
    from agents.algorithms.apg import APGConfig
    from agents.training.config import TrainConfig

    report = load(TRAIN)
    r = report["results"]["apg_balance"]
    updates = r["solved_env_steps"] / (TrainConfig().num_envs * APGConfig().horizon)
    return (
        f"after {updates:.0f} updates ({_env_steps(r['solved_env_steps'])} env steps), "
        f"{_seconds(r['cold_train_s'])} of training after {_seconds(r['cold_compile_s'])} of "
        f"compiling (medians of {len(r['runs'])} seeds; {where(report)})"
    )


def _sweep_cost() -> tuple[dict, list[dict]]:
    """({job: its sweep_cost result}, the reports that hold them)."""
    reports = [load(relative) for relative in SWEEP_COST]
    jobs = {name: r for report in reports for name, r in report["results"].items()}
    return {name: jobs[name] for name in SWEEP_JOBS if name in jobs}, reports


@renders("sweep_cost")
def sweep_cost_table() -> str:
    """docs/training.md's table: one run, the sweep in one program and 16 separate runs."""
    jobs, reports = _sweep_cost()
    rows = []
    for name, r in jobs.items():
        _, label, envs = SWEEP_JOBS[name]
        separate = _seconds(r["separate_s"]) + ("" if r["separate"] == "run" else " (estimate)")
        rows.append(
            [
                f"{label} ({envs}, {_env_steps(r['env_steps_per_member'])} steps)",
                _seconds(r["one_run_s"]),
                _seconds(r["sweep_s"]),
                _ratio(r["sweep_over_one_run"]),
                separate,
                f"{r['sweep_over_separate']:.2f}",
            ]
        )
    first = next(iter(jobs.values()))
    sweep = f"{len(first['learning_rates'])} learning rates x {first['seeds']} seeds, one program"
    header = ["job (budget per member)", "one run", sweep, "/ one run"]
    header += [f"{first['members']} separate runs", f"/ {first['members']} runs"]
    repeats = len(first["one_run_process_s"])
    each = "one cold process each" if repeats == 1 else f"medians of {repeats} cold processes"
    commands = "; ".join(dict.fromkeys(command(r) for r in reports))
    caption = f"Seconds, {each}. {sources_caption(reports)} Run by {commands}."
    return caption + "\n\n" + table(header, rows, "lrrrrr")


@renders("sweep_over_one")
def sweep_over_one() -> str:
    """The sweep's wall-clock over one run's, across the jobs."""
    jobs, _ = _sweep_cost()
    return _span([r["sweep_over_one_run"] for r in jobs.values()], _ratio)


@renders("sweep_split")
def sweep_split() -> str:
    """Each job's compile and training seconds, one run against the sweep."""
    jobs, _ = _sweep_cost()
    parts = [
        f"{SWEEP_JOBS[name][0]} compiles in {_seconds(r['one_run_compile_s'])} for one run and "
        f"{_seconds(r['sweep_compile_s'])} for the sweep, and trains in "
        f"{_seconds(r['one_run_train_s'])} and {_seconds(r['sweep_train_s'])} "
        f"({_ratio(r['sweep_train_s'] / r['one_run_train_s'])})"
        for name, r in jobs.items()
    ]
    return "; ".join(parts)


@renders("balance_apg_vs_ppo")
def balance_apg_vs_ppo() -> str:
    """APG against PPO on balance in the training benchmark: env steps and seconds to solved."""
    report = load(TRAIN)
    apg, ppo = (report["results"][k] for k in ("apg_balance", "ppo_balance"))
    return (
        f"{_ratio(apg['solved_env_steps'] / ppo['solved_env_steps'])} fewer env steps "
        f"({_env_steps(ppo['solved_env_steps'])} against "
        f"{_env_steps(apg['solved_env_steps'])}); APG is solved in "
        f"{_seconds(apg['cold_solved_s'])} from the process start, cold, PPO in "
        f"{_seconds(ppo['cold_solved_s'])} ({TRAIN}, medians of {len(apg['runs'])} seeds; "
        f"{where(report)})"
    )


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
