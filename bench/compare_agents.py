"""What gradients through physics buy: APG, SHAC and PPO on swing-up and on balance, each
with its tuned defaults (configs/tuned/), several seeds, one cold `train.py` process per
seed (an empty compilation cache: imports and compiles count, as they do for a user).

For each task and agent, medians over seeds of: env steps and wall-clock seconds from the
process's start to the first evaluation that reaches the reference (swing-up: mean return
>= -450, the energy-pumping + LQR controller's; and "solved", the task's bar: for swing-up
also 95% of episodes held upright over the last second, for balance 99% of episodes
lasting 500 steps), or "not within budget"; and the evaluation return and success at a
fixed wall-clock budget from the process start (the last evaluation by then; a run that
ended sooner keeps its final one). Runs go on past solving (stop_when_solved=false) so that
the curves show what follows. One figure per task from plot.py's library: evaluation
return against env steps and against seconds from the process start, mean and min-max band
over the seeds.

    python bench/compare_agents.py [--seeds 0 1 2] [--tasks swingup balance] [--warm]

`--warm` runs each seed as a researcher's next run: with the cache a first run of the same
agent and task (another seed, not measured) left, so that every program loads from the
program store (agents/training/compilation.py); it writes compare_agents_warm.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from machine_info import machine, provenance, write_report

from agents.training.plotting import PlotConfig, load_curve, plot_runs

ROOT = Path(__file__).resolve().parents[1]
AGENTS = ("apg", "shac", "ppo")
LABELS = {"apg": "APG", "shac": "SHAC", "ppo": "PPO"}
# Per task: the reference return, the fixed wall-clock budget (seconds from the process
# start) at which the agents are compared, and the figure.
TASKS = {
    "swingup": {"reference": -450.0, "budget_s": 30.0, "figure": "docs/media/swingup_agents.png"},
    "balance": {"reference": None, "budget_s": 15.0, "figure": "docs/media/balance_agents.png"},
}
PRIME_SEED = 1000  # --warm: the run whose cache the measured seeds use
SOLVED = {"swingup": (("success", 0.95), ("return", -450.0)), "balance": (("success", 0.99),)}


def train(run_dir: Path, agent: str, task: str, seed: int, cache: Path | None = None) -> None:
    """One `train.py` process: with an empty cache_dir of its own, or with `cache`."""
    with tempfile.TemporaryDirectory() as empty:
        cmd = [sys.executable, str(ROOT / "train.py"), f"agent={agent}", f"env={task}"]
        cmd += [f"seed={seed}", "progress=false", "stop_when_solved=false"]
        cmd += [f"cache_dir={cache or empty}", f"run_dir={run_dir}"]
        subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)


def _first(curve, mask) -> tuple[int | None, float | None]:
    hits = [i for i, ok in enumerate(mask) if ok]
    if not hits:
        return None, None
    return int(curve.steps[hits[0]]), float(curve.seconds[hits[0]])


def measure(run_dir: Path, task: str) -> dict:
    """One run's figures, from its event files (seconds from its process's start)."""
    ret = load_curve(run_dir, "eval/return_mean")
    success = load_curve(run_dir, "eval/success").mean
    summary = json.loads((run_dir / "summary.json").read_text())
    values = {"return": ret.mean, "success": success}
    solved = np.all([values[m] >= t for m, t in SOLVED[task]], axis=0)
    row = {"env_steps": summary["env_steps"], "process_s": summary["process_s"]}
    row["solved_env_steps"], row["solved_s"] = _first(ret, solved)
    reference = TASKS[task]["reference"]
    if reference is not None:
        row["reference_env_steps"], row["reference_s"] = _first(ret, ret.mean >= reference)
    by_budget = [i for i, s in enumerate(ret.seconds) if s <= TASKS[task]["budget_s"]]
    at = by_budget[-1] if by_budget else None
    row["budget_return"] = None if at is None else float(ret.mean[at])
    row["budget_success"] = None if at is None else float(success[at])
    row["budget_env_steps"] = None if at is None else int(ret.steps[at])
    row["final_return"], row["final_success"] = float(ret.mean[-1]), float(success[-1])
    row["compile_s"], row["startup_s"] = summary["compile_s"], summary["startup_s"]
    row["env_steps_per_s"] = summary["env_steps_per_s"]
    return row


def _median(rows: list[dict], key: str):
    """The median over seeds, or None (not within budget) if any seed has none."""
    values = [r.get(key) for r in rows]
    return None if not values or None in values else statistics.median(values)


def _fmt(value, spec: str, missing: str = "not within budget") -> str:
    return missing if value is None else format(value, spec)


def compare(task: str, seeds: list[int], keep: Path, warm: bool = False) -> dict:
    """Each agent's runs on `task`, one per seed: cold, or with `warm` from the cache a
    first run (seed PRIME_SEED, not measured) left, as a researcher's next seed runs."""
    results, runs = {}, {}
    for agent in AGENTS:
        rows = []
        cache = keep / task / f"{agent}_cache" if warm else None
        if warm:
            train(keep / task / f"{agent}_prime", agent, task, PRIME_SEED, cache)
        for seed in seeds:
            run_dir = keep / task / f"{agent}_seed{seed}"
            train(run_dir, agent, task, seed, cache)
            rows.append({"seed": seed, **measure(run_dir, task)})
            runs.setdefault(agent, []).append(str(run_dir))
            print(f"{task} {agent} seed {seed}: {rows[-1]}", flush=True)
        keys = [k for k in rows[0] if k != "seed"]
        results[agent] = {
            "command": f"python train.py agent={agent} env={task} stop_when_solved=false",
            "runs": rows,
            **{f"median_{k}": _median(rows, k) for k in keys},
        }
    if not warm:  # the figure is the cold runs'
        figure = ROOT / TASKS[task]["figure"]
        dirs = [d for agent in AGENTS for d in runs[agent]]
        labels = [LABELS[agent] for agent in AGENTS for _ in runs[agent]]
        plot_runs(PlotConfig(tuple(dirs), str(figure), labels=tuple(labels), log_steps=True))
    ratios = {
        f"{a} / PPO, seconds to solved": results[a]["median_solved_s"]
        / results["ppo"]["median_solved_s"]
        for a in ("apg", "shac")
        if results[a]["median_solved_s"] and results["ppo"]["median_solved_s"]
    }
    _print_table(task, results, len(seeds), "warm" if warm else "cold")
    for name, value in ratios.items():
        print(f"{name}: {value:.2f}")
    figure = None if warm else TASKS[task]["figure"]
    return {"budget_s": TASKS[task]["budget_s"], "figure": figure, "ratios": ratios, **results}


def _print_table(task: str, results: dict, num_seeds: int, cache: str) -> None:
    budget = TASKS[task]["budget_s"]
    print(f"\n{task}: medians of {num_seeds} seeds, seconds from the process start ({cache})")
    head = "| agent | to -450: env steps | to -450: s | solved: env steps | solved: s "
    head += f"| at {budget:.0f} s: return | at {budget:.0f} s: success | final return |"
    if TASKS[task]["reference"] is None:
        head = head.replace("| to -450: env steps | to -450: s ", "")
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for agent, r in results.items():
        cells = [LABELS[agent]]
        if TASKS[task]["reference"] is not None:
            cells += [
                _fmt(r["median_reference_env_steps"], ",.0f"),
                _fmt(r["median_reference_s"], ".1f"),
            ]
        cells += [
            _fmt(r["median_solved_env_steps"], ",.0f"),
            _fmt(r["median_solved_s"], ".1f"),
            _fmt(r["median_budget_return"], ".1f", "-"),
            _fmt(r["median_budget_success"], ".3f", "-"),
            _fmt(r["median_final_return"], ".1f"),
        ]
        print("| " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument(
        "--warm", action="store_true", help="each seed with the cache of a first run (a new seed)"
    )
    parser.add_argument("--out", help="default bench/results/compare_agents[_warm].json")
    args = parser.parse_args()
    out = ROOT / (args.out or f"bench/results/compare_agents{'_warm' if args.warm else ''}.json")
    # Tasks run separately keep each other's results (each with its own machine reading).
    report = json.loads(out.read_text()) if out.is_file() else {"tasks": {}}
    with tempfile.TemporaryDirectory() as keep:
        for task in args.tasks:
            found = compare(task, args.seeds, Path(keep), args.warm)
            # Each task's own provenance: a report keeps the tasks of earlier runs.
            entry = {"provenance": provenance(), "machine": machine(), "seeds": args.seeds}
            report["tasks"][task] = {**entry, **found}
    write_report(out, report)


if __name__ == "__main__":
    main()
