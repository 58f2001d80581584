"""How often the defaults solve (bench/seeds.py) and the PPO swing-up search
(studies/ppo_swingup_sweep.py)."""

from __future__ import annotations

from rendering.core import (
    ROOT,
    _env_steps,
    _never,
    _span,
    command,
    load,
    renders,
    sources_caption,
    table,
    where,
)

SEEDS = "bench/results/seeds.json"
SEEDS_HELDOUT = "bench/results/seeds_heldout.json"


def _checked(relative: str, name: str, pair: dict) -> dict:
    """`pair` of the seeds report at `relative`, refused unless it carries its own
    provenance (seeds.py --update keeps earlier runs' pairs)."""
    if "provenance" not in pair:
        raise ValueError(f"{relative}: pair {name!r} has no provenance: rerun it")
    return pair


def _pairs(relative: str) -> tuple[dict, dict]:
    """(the seeds report at `relative`, its pairs by name, each `_checked`)."""
    report = load(relative)
    return report, {name: _checked(relative, name, p) for name, p in report["pairs"].items()}


def _seeds_pair(relative: str, name: str) -> dict:
    """A seeds report's pair `name` ("SHAC, inverted_double_pendulum_v5"), `_checked`."""
    return _checked(relative, name, load(relative)["pairs"][name])


def _solved_of(aggregate: dict) -> tuple[int, int]:
    """(seeds solved, seeds) of a pair's aggregate."""
    return round(aggregate["solved_fraction"] * aggregate["seeds"]), aggregate["seeds"]


def seeds_table(relative: str = SEEDS) -> str:
    """A seeds report's table: per (agent, task) pair, seeds solved, env steps and seconds
    to solved (median [IQR]; a seed that never meets the bar counts as never) and the final
    return's IQM [95% CI]. Every pair must carry its own provenance (seeds.py --update keeps
    earlier runs' pairs); the caption names the machines and dates they span."""
    report, pairs = _pairs(relative)
    rows, sources = [], []
    for name, pair in pairs.items():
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
                "/".join(map(str, _solved_of(a))),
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
    commands = " and ".join(dict.fromkeys(command(s) for s in sources))
    caption = f"Seeds {seeds[0]}-{seeds[-1]}. {sources_caption(sources)} Run by {commands}."
    return caption + "\n\n" + table(header, rows, "lrrrr")


@renders("seeds")
def seeds_main() -> str:
    return seeds_table(SEEDS)


@renders("seeds_heldout")
def seeds_heldout() -> str:
    return seeds_table(SEEDS_HELDOUT)


@renders("seeds_heldout_summary")
def seeds_heldout_summary() -> str:
    """How many of the held-out pairs solve every seed, and the others' counts."""
    _, pairs = _pairs(SEEDS_HELDOUT)
    counts = {name: _solved_of(p["aggregate"]) for name, p in pairs.items()}
    every = [name for name, (k, n) in counts.items() if k == n]
    text = f"{len(every)} of {len(counts)} pairs solve every seed"
    others = [f"{name} {k}/{n}" for name, (k, n) in counts.items() if k != n]
    return text + (f" ({'; '.join(others)})" if others else "")


@renders("seeds_cartpole_success")
def seeds_cartpole_success() -> str:
    """The range of PPO's CartPole-v1 runs' final success (episodes lasting 500 steps)."""
    runs = _seeds_pair(SEEDS, "PPO, cartpole_v1")["runs"]
    return _span([100 * r["final_success"] for r in runs], lambda v: f"{v:.0f}") + "%"


PPO_SWEEP = "studies/results/ppo_swingup_sweep.json"


@renders("ppo_sweep")
def ppo_sweep() -> str:
    """The PPO swing-up search: its trials, their budget and seconds, its winner, and where
    the tuned default (configs/tuned/ppo_swingup.yaml) ranked in it."""
    import yaml

    report = load(PPO_SWEEP)
    trials, best = report["trials"], report["best"]
    seconds = sorted(t["process_s"] for t in trials)[len(trials) // 2]
    settings = lambda config: ", ".join(
        f"{k.removeprefix('agent.')}={v}" for k, v in config.items()
    )
    tuned = yaml.safe_load((ROOT / "configs" / "tuned" / "ppo_swingup.yaml").read_text())
    value = lambda key: tuned["agent"][key[6:]] if key.startswith("agent.") else tuned[key]
    default = [t for t in trials if all(value(k) == v for k, v in t["config"].items())]
    if not default:
        raise ValueError(f"{PPO_SWEEP}: no trial has configs/tuned/ppo_swingup.yaml's settings")
    rank = sorted(trials, key=lambda t: -t["score"]).index(default[0]) + 1
    reached = lambda t: (
        "never" if t["reference_env_steps"] is None else _env_steps(t["reference_env_steps"])
    )
    text = (
        f"{len(trials)} trials of {_env_steps(report['budget_env_steps'])} env steps, a median "
        f"of {seconds:.0f} s each ({where(report)}). The winner ({settings(best['config'])}) "
        f"scored {best['score']:.0f} and first reached -450 at {reached(best)} env steps"
    )
    if default[0] is best:
        return text + "; it is the tuned default."
    return text + (
        f"; the tuned default ({settings(default[0]['config'])}) ranked {rank} of "
        f"{len(trials)}, at {default[0]['score']:.0f}, reaching -450 at "
        f"{reached(default[0])} env steps."
    )
