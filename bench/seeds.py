"""How often each default solves: every (agent, task) pair the README offers, trained with its
tuned defaults (configs/tuned/) on many seeds, reported the way RL papers report (Agarwal
et al. 2021, with their `rliable`).

Each run is `python train.py agent=A env=T seed=S` as a user runs it, one process per
seed; each pair's first seed compiles into an empty compilation cache (cold) and the
others load their programs from it, as a user's second run does. Per pair: the fraction
of seeds solved (the task's bar at some evaluation), median and interquartile range of
env steps and of seconds from the process start to solved (an unsolved seed counts as
never: a quartile it reaches is reported as null), and the interquartile mean of the final
evaluation's return with a 95% stratified-bootstrap interval. "Final" is the last
evaluation: where the defaults stop when solved (stop_when_solved=true), the first one
that met the bar. The figure: a performance profile over the final evaluations' success
(the fraction of episodes that met the task's own criterion, a score in [0, 1] every task
defines), with 95% bootstrap bands, and the fraction of seeds solved against env steps
(scipy's empirical CDF, unsolved seeds censored). `--task-figure TASK` draws one task's
agents side by side, against env steps and against seconds.

    python bench/seeds.py [--seeds 0 1 ... 9] [--pairs apg:balance ...] [--set key=value ...]
    python bench/seeds.py --pairs apg:swingup --update   # rerun one pair, keep the others
    python bench/seeds.py --replot bench/results/seeds.json   # table and figure only
    python bench/seeds.py --replot bench/results/seeds.json --task-figure TASK  # and TASK's
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine_info import machine, provenance, write_report

ROOT = Path(__file__).resolve().parents[1]
# Every pair the README offers (train.py's tuned defaults: configs/tuned/<agent>_<task>.yaml).
PAIRS = (
    ("apg", "balance"),
    ("apg", "swingup"),
    ("apg", "inverted_pendulum_v5"),
    ("apg", "inverted_double_pendulum_v5"),
    ("ppo", "balance"),
    ("ppo", "cartpole_v1"),
    ("ppo", "swingup"),
    ("ppo", "inverted_double_pendulum_v5"),
    ("ppo", "double_swingup"),
    ("shac", "balance"),
    ("shac", "swingup"),
    ("shac", "inverted_pendulum_v5"),
    ("shac", "inverted_double_pendulum_v5"),
    ("sapo", "balance"),
    ("sapo", "swingup"),
    ("sapo", "inverted_pendulum_v5"),
    ("sapo", "inverted_double_pendulum_v5"),
    ("sapo", "double_swingup"),
    ("gippo", "balance"),
    ("gippo", "swingup"),
    ("gippo", "inverted_pendulum_v5"),
    ("gippo", "inverted_double_pendulum_v5"),
    ("gippo", "double_swingup"),
)
LABELS = {"apg": "APG", "ppo": "PPO", "shac": "SHAC", "sapo": "SAPO", "gippo": "GI-PPO"}


def train(agent: str, task: str, seed: int, run_dir: Path, cache: Path, extra, timeout_s):
    """One train.py process; its row (seed, solved, steps and seconds to solved, final
    evaluation, the cache's outcome per program) or the reason it has none."""
    cmd = [sys.executable, str(ROOT / "train.py"), f"agent={agent}", f"env={task}"]
    cmd += [f"seed={seed}", "progress=false", f"cache_dir={cache}", f"run_dir={run_dir}", *extra]
    start = time.perf_counter()
    try:
        done = subprocess.run(
            cmd, capture_output=True, text=True, cwd=ROOT, timeout=timeout_s, check=False
        )
    except subprocess.TimeoutExpired:
        return {"seed": seed, "error": f"no result within {timeout_s} s", "solved": False}
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        return {"seed": seed, "error": done.stderr[-1500:], "solved": False}
    summary = json.loads((run_dir / "summary.json").read_text())
    solved = summary["solved"]
    return {
        "seed": seed,
        "solved": solved is not None,
        "solved_env_steps": None if solved is None else solved["env_steps"],
        "solved_s": None if solved is None else solved["process_s"],
        "final_return": summary["final_eval"]["return_mean"][0],
        "final_success": summary["final_eval"]["success"][0],
        "env_steps": summary["env_steps"],
        "process_s": seconds,
        "compile_s": summary["compile_s"],
        "cache": {name: p["cache"] for name, p in summary["programs"].items()},
    }


def _quartiles(rows: list[dict], key: str) -> dict:
    """Median and interquartile range over every seed, an unsolved one counting as never
    (inf): a quartile at inf is reported as None."""
    values = np.array([np.inf if r.get(key) is None else r[key] for r in rows], float)
    with np.errstate(invalid="ignore"):  # inf - inf between two unsolved seeds
        q25, q50, q75 = np.percentile(values, [25, 50, 75])
    finite = lambda v: float(v) if np.isfinite(v) else None
    return {"median": finite(q50), "q25": finite(q25), "q75": finite(q75)}


def aggregate(rows: list[dict]) -> dict:
    """A pair's figures over its seeds (rliable for the IQM and its interval)."""
    from rliable import library as rly
    from rliable import metrics

    finals = np.array([r.get("final_return", np.nan) for r in rows], float)
    point, interval = {}, {}
    if np.isfinite(finals).all():
        iqm = lambda scores: np.array([metrics.aggregate_iqm(scores)])
        point, interval = rly.get_interval_estimates(
            {"pair": finals[:, None]}, iqm, reps=20_000, random_state=np.random.RandomState(0)
        )
    return {
        "seeds": len(rows),
        "solved_fraction": float(np.mean([r["solved"] for r in rows])),
        "env_steps_to_solved": _quartiles(rows, "solved_env_steps"),
        "seconds_to_solved": _quartiles(rows, "solved_s"),
        "final_return_iqm": float(point["pair"][0]) if point else None,
        "final_return_iqm_ci95": [float(v) for v in interval["pair"][:, 0]] if point else None,
        "errors": sum("error" in r for r in rows),
    }


def _solved_curve(ax, pair: dict, key: str, budget_key: str, label: str, **style) -> None:
    """The fraction of the pair's seeds solved against `key` (solved_env_steps or
    solved_s), a seed that never solved censored at its run's `budget_key`
    (scipy.stats.ecdf, Kaplan-Meier)."""
    from scipy import stats

    steps = [r.get(key) for r in pair["runs"]]
    budget = max(r.get(budget_key, 1) for r in pair["runs"])
    solved = [s for s in steps if s is not None]
    if not solved:  # no seed solved: nothing to estimate but zero
        ax.plot([1, budget], [0, 0], label=label, **style)
        return
    censored = [budget for s in steps if s is None]
    found = stats.ecdf(stats.CensoredData(uncensored=solved, right=censored)).cdf
    x = np.concatenate([found.quantiles[:1], found.quantiles])  # 0 before the first
    y = np.concatenate([[0.0], found.probabilities])
    ax.step(x, y, where="post", label=label, **style)


def task_figure(results: dict, task: str, path: Path) -> None:
    """One task's agents side by side: the fraction of seeds solved against env steps
    (left) and against seconds from the process start (right)."""
    from matplotlib.figure import Figure

    pairs = {LABELS[p["agent"]]: p for p in results.values() if p["task"] == task}
    if not pairs:
        raise SystemExit(f"--task-figure {task!r}: the report has no pair on it")
    fig = Figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    styles = {"APG": "-", "PPO": "--", "SHAC": ":"}
    for ax, key, budget, xlabel in (
        (axes[0], "solved_env_steps", "env_steps", "env steps per seed"),
        (axes[1], "solved_s", "process_s", "seconds from the process start"),
    ):
        for agent, pair in sorted(pairs.items()):
            label = f"{agent} ({len(pair['runs'])} seeds)"
            _solved_curve(ax, pair, key, budget, label, linestyle=styles.get(agent), lw=2)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of seeds solved")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{task}: when each seed first met the task's bar (tuned defaults)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def figure(results: dict, path: Path) -> None:
    """Left: rliable's performance profile of each agent over its tasks' final success;
    right: the fraction of seeds solved against env steps, per pair (scipy.stats.ecdf)."""
    from matplotlib.figure import Figure
    from rliable import library as rly
    from rliable import plot_utils

    fig = Figure(figsize=(12, 4.5))
    left, right = fig.subplots(1, 2)
    scores = {}
    for pair in results.values():
        agent = LABELS[pair["agent"]]
        success = [r.get("final_success", 0.0) for r in pair["runs"]]
        scores.setdefault(agent, []).append(success)
    scores = {a: np.array(s, float).T for a, s in scores.items()}  # [seeds, tasks]
    taus = np.linspace(0.0, 1.0, 101)
    profiles, bands = rly.create_performance_profile(scores, taus, reps=2000)
    plot_utils.plot_performance_profiles(
        profiles,
        taus,
        performance_profile_cis=bands,
        ax=left,
        xlabel=r"final evaluation success $\tau$ (fraction of episodes)",
        ylabel=r"fraction of runs with success $> \tau$",
        linestyles=dict(zip(profiles, ("-", "--", ":", "-."), strict=False)),
    )
    left.legend(loc="lower left", fontsize=8)  # the profiles' lines, not their bands
    left.set_title("performance profile, each agent over its tasks", fontsize=10)
    for name, pair in results.items():
        _solved_curve(right, pair, "solved_env_steps", "env_steps", name)
    right.set_xscale("log")
    right.set_xlabel("env steps per seed")
    right.set_ylabel("fraction of seeds solved")
    right.set_ylim(-0.02, 1.02)
    right.legend(fontsize=7, loc="lower right")
    right.set_title("when each seed first met the task's bar", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _fmt(value, spec: str) -> str:
    return "never" if value is None else format(value, spec)


def print_table(results: dict) -> None:
    print(
        "\n| agent, task | solved | env steps to solved: median [IQR] | seconds to solved: "
        "median [IQR] | final return: IQM [95% CI] |\n|---|---:|---:|---:|---:|"
    )
    for name, pair in results.items():
        a = pair["aggregate"]
        steps, secs = a["env_steps_to_solved"], a["seconds_to_solved"]
        ci = a["final_return_iqm_ci95"]
        ret = "-" if ci is None else f"{a['final_return_iqm']:.1f} [{ci[0]:.1f}, {ci[1]:.1f}]"
        print(
            f"| {name} | {round(a['solved_fraction'] * a['seeds'])}/{a['seeds']} | "
            f"{_fmt(steps['median'], ',.0f')} [{_fmt(steps['q25'], ',.0f')}, "
            f"{_fmt(steps['q75'], ',.0f')}] | {_fmt(secs['median'], '.1f')} "
            f"[{_fmt(secs['q25'], '.1f')}, {_fmt(secs['q75'], '.1f')}] | {ret} |"
        )


def _pair(text: str) -> tuple[str, str]:
    agent, _, task = text.partition(":")
    if (agent, task) not in PAIRS:
        offered = ", ".join(f"{a}:{t}" for a, t in PAIRS)
        raise argparse.ArgumentTypeError(f"--pairs {text!r} is invalid; expected one of {offered}")
    return agent, task


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--pairs", type=_pair, nargs="+", default=list(PAIRS))
    parser.add_argument("--set", nargs="*", default=[], help="extra train.py overrides")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per run")
    parser.add_argument("--out", default="bench/results/seeds.json")
    parser.add_argument("--figure", default="docs/media/seeds.png")
    parser.add_argument("--keep", default=None, help="keep the run directories here")
    parser.add_argument(
        "--update", action="store_true", help="replace only the pairs run in --out's report"
    )
    parser.add_argument(
        "--replot", default=None, help="only redraw the table and figure of this JSON"
    )
    parser.add_argument(
        "--task-figure",
        nargs="+",
        default=[],
        metavar="TASK",
        help="also draw docs/media/seeds_TASK.png: that task's agents side by side",
    )
    args = parser.parse_args()
    if args.replot:
        results = json.loads(Path(args.replot).read_text())["pairs"]
        print_table(results)
        figure(results, ROOT / args.figure)
        print(f"wrote {args.figure}")
        for task in args.task_figure:
            task_figure(results, task, ROOT / "docs" / "media" / f"seeds_{task}.png")
            print(f"wrote docs/media/seeds_{task}.png")
        return
    if args.timeout <= 0:
        parser.error(f"--timeout {args.timeout} is invalid; expected a number of seconds > 0")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        keep = Path(args.keep or tmp)
        for agent, task in args.pairs:
            name = f"{LABELS[agent]}, {task}"
            cache = Path(tmp) / f"cache_{agent}_{task}"  # empty: the first seed is cold
            rows = []
            for seed in args.seeds:
                run_dir = keep / f"{agent}_{task}" / f"seed{seed}"
                rows.append(train(agent, task, seed, run_dir, cache, args.set, args.timeout))
                print(f"{name} seed {seed}: {rows[-1]}", flush=True)
            command = f"python train.py agent={agent} env={task} seed=S " + " ".join(args.set)
            results[name] = {"agent": agent, "task": task, "command": command.strip()}
            # Each pair's own provenance: --update keeps the pairs of earlier runs.
            results[name]["provenance"] = provenance()
            results[name].update(runs=rows, aggregate=aggregate(rows))
    out = ROOT / args.out
    if args.update and out.exists():  # the other pairs as their last run left them
        kept = json.loads(out.read_text())
        if kept["seeds"] != args.seeds:
            parser.error(f"--update: {out} has seeds {kept['seeds']}, not {args.seeds}")
        results = {**kept["pairs"], **results}
        results = {
            f"{LABELS[a]}, {t}": results[f"{LABELS[a]}, {t}"]
            for a, t in PAIRS
            if f"{LABELS[a]}, {t}" in results
        }
    print_table(results)
    figure(results, ROOT / args.figure)
    print(f"wrote {args.figure}")
    for task in args.task_figure:
        task_figure(results, task, ROOT / "docs" / "media" / f"seeds_{task}.png")
        print(f"wrote docs/media/seeds_{task}.png")
    report = {"machine": machine(), "seeds": args.seeds, "set": args.set, "pairs": results}
    write_report(out, report)


if __name__ == "__main__":
    main()
