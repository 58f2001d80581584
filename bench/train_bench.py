"""Training benchmark: time to a solved threshold for APG and PPO, each with its tuned
defaults, run exactly as a user runs them (`python train.py ...`, one process per run).

Reports per run: the process's wall-clock time, the driver's compile time, env steps/s
while training, and the wall-clock time (from the start of training, compile included) and
env steps at the first evaluation that meets the task's solved threshold (balance: 99% of
1,024 evaluation episodes last 500 steps; cartpole_v1: mean evaluation return >= 475), and
for balance the trained policy's quadratic cost as a ratio to LQR's on the same starts.
Medians over `--seeds`. PureJaxRL's figure is the reference measured on this machine
(REFERENCES.md: its default PPO on gymnax CartPole-v1, 4.9 s compile + 3.4 s run).

    python bench/train_bench.py [--seeds 0 1 2]
    python bench/train_bench.py --runs --figure docs/media/balance_apg_vs_ppo.png

`--figure` also trains APG and PPO on balance with the same settings, three seeds each
(vmapped in one process, `num_seeds=3`) and without stopping at the solved threshold, and
draws their evaluation curves with plot.py's library (agents/training/plotting.py).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from agents.training.plotting import PlotConfig, plot_runs
from agents.training.saved_run import evaluate_run

ROOT = Path(__file__).resolve().parents[1]
PUREJAXRL_CARTPOLE_S = 4.9 + 3.4

RUNS = {
    "apg_balance": ["agent=apg", "env=balance", "num_envs=4096"],
    # The same on every device (on a CPU: one per core), the env batch split across them.
    "apg_balance_all_devices": ["agent=apg", "env=balance", "num_envs=4096", "devices=all"],
    "ppo_balance": ["agent=ppo", "env=balance"],
    "ppo_cartpole_v1": ["agent=ppo", "env=cartpole_v1"],
}


def _train_py(run_dir: Path, *overrides: str) -> None:
    """`python train.py overrides... progress=false run_dir=...`, as a user runs it."""
    cmd = [sys.executable, str(ROOT / "train.py"), *overrides, "progress=false"]
    subprocess.run(
        [*cmd, f"run_dir={run_dir}"], check=True, capture_output=True, text=True, cwd=ROOT
    )


def run_once(overrides: list[str], seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        start = time.perf_counter()
        _train_py(run_dir, *overrides, f"seed={seed}")
        process_s = time.perf_counter() - start
        summary = json.loads((run_dir / "summary.json").read_text())
        lqr = {}
        if "env=balance" in overrides:  # the quadratic cost of the policy against LQR's
            lqr = evaluate_run(run_dir)
    solved = summary["solved"] or {}
    return {
        "seed": seed,
        "process_s": process_s,
        "compile_s": summary["compile_s"],
        "train_s": summary["train_s"],
        "env_steps_per_s": summary["env_steps_per_s"],
        "env_steps": summary["env_steps"],
        "solved_s": solved.get("wall_s"),
        "solved_env_steps": solved.get("env_steps"),
        "final_eval": summary["final_eval"],
        "cost_ratio_to_lqr": lqr.get("cost_ratio_to_lqr"),
    }


def _median(rows, key):
    values = [r[key] for r in rows if r[key] is not None]
    return statistics.median(values) if len(values) == len(rows) else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--runs", nargs="*", default=list(RUNS))
    parser.add_argument("--out", default="bench/results/train_bench.json")
    parser.add_argument("--figure", help="also save the APG-against-PPO learning curves here")
    args = parser.parse_args()
    if args.figure:
        learning_curves(Path(args.figure))
    if not args.runs:
        return

    results = {}
    for name in args.runs:
        rows = [run_once(RUNS[name], seed) for seed in args.seeds]
        for r in rows:
            print(
                f"{name:16s} seed {r['seed']}: solved at {r['solved_s']} s / "
                f"{r['solved_env_steps']} steps; process {r['process_s']:.1f} s",
                flush=True,
            )
        results[name] = {
            "command": "python train.py " + " ".join(RUNS[name]),
            "runs": rows,
            **{
                f"median_{k}": _median(rows, k)
                for k in (
                    "process_s",
                    "compile_s",
                    "env_steps_per_s",
                    "solved_s",
                    "solved_env_steps",
                    "cost_ratio_to_lqr",
                )
            },
            "solved_all": all(r["solved_s"] is not None for r in rows),
        }
    _print_table(results, len(args.seeds))
    ratios = _ratios(results)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "results": results,
                "ratios": ratios,
                "purejaxrl_cartpole_reference_s": PUREJAXRL_CARTPOLE_S,
            },
            indent=2,
        )
    )
    print(f"wrote {out}")


def learning_curves(out: Path) -> None:
    """APG and PPO on balance, 3 seeds each, the full budget; their curves to `out`."""
    with tempfile.TemporaryDirectory() as tmp:
        dirs = []
        for name in ("apg_balance", "ppo_balance"):
            run_dir = Path(tmp) / name
            _train_py(run_dir, *RUNS[name], "num_seeds=3", "stop_when_solved=false")
            dirs.append(str(run_dir))
        config = PlotConfig(tuple(dirs), str(out), labels=("APG", "PPO"), log_steps=True)
        for label, curve in plot_runs(config).items():
            print(f"{label}: eval return {curve.mean[-1]:.1f} at {curve.steps[-1]:,} steps")
    print(f"wrote {out}")


def _fmt(value, spec):
    return format(value, spec) if value is not None else "-"


def _print_table(results, seeds):
    print(f"\nmedians over {seeds} seeds (2-core CPU); 'solved' times include compile")
    print(
        f"{'run':24s} {'solved s':>9s} {'solved steps':>13s} {'process s':>9s} "
        f"{'compile s':>9s} {'M steps/s':>9s} {'cost/LQR':>9s}"
    )
    for name, r in results.items():
        steps_s = r["median_env_steps_per_s"]
        print(
            f"{name:24s} {_fmt(r['median_solved_s'], '9.1f')} "
            f"{_fmt(r['median_solved_env_steps'], '13,.0f')} {r['median_process_s']:9.1f} "
            f"{r['median_compile_s']:9.1f} {_fmt(steps_s and steps_s / 1e6, '9.2f')} "
            f"{_fmt(r['median_cost_ratio_to_lqr'], '9.1f')}"
        )
    ppo_cp = results.get("ppo_cartpole_v1")
    if ppo_cp and ppo_cp["median_solved_s"] is not None:
        print(
            f"PPO cartpole_v1 to 475: {ppo_cp['median_solved_s']:.1f} s vs PureJaxRL's "
            f"default run {PUREJAXRL_CARTPOLE_S:.1f} s (REFERENCES.md, same machine)"
        )
    for key, value in _ratios(results).items():
        print(f"{key}: {value:.2f}x")


def _ratios(results):
    apg, ppo = results.get("apg_balance"), results.get("ppo_balance")
    if not (apg and ppo and apg["median_solved_s"] and ppo["median_solved_s"]):
        return {}
    return {
        "balance: PPO time / APG time to solved": ppo["median_solved_s"] / apg["median_solved_s"],
        "balance: PPO env steps / APG env steps to solved": ppo["median_solved_env_steps"]
        / apg["median_solved_env_steps"],
    }


if __name__ == "__main__":
    main()
