"""Each seed of multi-seed train.py runs (`num_seeds=N`, the seeds trained side by side in
one process), read from their TensorBoard events: the first evaluation that met the task's
bar (every metric of its `solved` at or above its threshold), with the env steps and the
seconds since the process started, the best success of any evaluation and the last
evaluation's return and success.

A run's summary.json has a solved record only once every seed has met the bar at one
evaluation; this reports each seed's own. A seed's evaluations, and so when it first
meets the bar, do not depend on the others': its keys and its updates are its own.
Seconds are shared by all the seeds of a run (one process trains them all).

    python studies/members.py RUN_DIR ... [--out studies/results/FILE.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agents.training import plotting
from rlcart.tasks import get_task

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench/machine_info.py
from machine_info import machine, write_report  # noqa: E402


def members(run_dir: Path, config: dict) -> list[dict]:
    """One row per seed of `run_dir`, whose config.json is `config`."""
    task = get_task(config["env"]["name"])
    origin = plotting.process_start(run_dir)
    names = dict.fromkeys(["return_mean", "success", *(metric for metric, _ in task.solved)])
    rows = []
    for k, folder in enumerate(plotting.event_dirs(run_dir)):
        read = {name: plotting.read_scalars(folder, f"eval/{name}", origin) for name in names}
        steps, seconds, returns = read["return_mean"]
        met = np.ones(len(steps), bool)
        for metric, threshold in task.solved:
            at, _, values = read[metric]
            if not np.array_equal(at, steps):
                raise ValueError(f"{folder}: eval/{metric} and eval/return_mean differ in steps")
            met &= values >= threshold
        success = read["success"][2]
        first = int(np.argmax(met)) if met.any() else None
        rows.append(
            {
                "seed": config["seed"] + k,
                "solved_env_steps": None if first is None else int(steps[first]),
                "solved_s": None if first is None else float(seconds[first]),
                "best_success": float(success.max()),
                "last_env_steps": int(steps[-1]),
                "last_return": float(returns[-1]),
                "last_success": float(success[-1]),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="train.py run directories")
    parser.add_argument("--out", type=Path, default=None, help="JSON report")
    args = parser.parse_args()
    report = {"machine": machine(), "runs": []}
    for run_dir in args.runs:
        config = json.loads((run_dir / "config.json").read_text())
        rows = members(run_dir, config)
        report["runs"].append(
            {
                "run_dir": str(run_dir),
                "agent": config["agent"]["name"],
                "env": config["env"]["name"],
                "total_steps": config["total_steps"],
                "seeds": rows,
                "solved": sum(r["solved_env_steps"] is not None for r in rows),
            }
        )
        print(f"{run_dir} ({config['agent']['name']} on {config['env']['name']}):")
        print("| seed | solved at (M env steps) | s | best success | last return | last success |")
        print("|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            when, secs = r["solved_env_steps"], r["solved_s"]
            print(
                f"| {r['seed']} | {'-' if when is None else f'{when / 1e6:.2f}'} | "
                f"{'-' if secs is None else f'{secs:.0f}'} | {r['best_success']:.3f} | "
                f"{r['last_return']:.1f} | {r['last_success']:.3f} |"
            )
        print(f"solved: {report['runs'][-1]['solved']} of {len(rows)}")
    if args.out is not None:
        write_report(args.out, report)


if __name__ == "__main__":
    main()
