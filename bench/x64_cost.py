"""What float64 training (x64=true) costs and changes on the double swing-up, for the agents
that backpropagate through the simulator (APG and SHAC, their tuned defaults).

Cost: each (agent, precision) trains `--steps` env steps as a user runs it (`python
train.py agent=A env=double_swingup x64=...`, one process per run), the four in turn,
`--rounds` times; the training seconds per million env steps (the trainer's `train_s`,
which leaves out the compile and the evaluations) and the compile seconds, medians over
the rounds, and float64's ratio to float32. What it changes: the outcome of whole runs
(`--outcomes RUN_DIR ...`, train.py run directories of these agents on this task, in
either precision): each one's env steps, final evaluation and whether it solved.

    python bench/x64_cost.py [--steps 409600] [--rounds 3] [--outcomes DIR ...]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from machine_info import machine, write_report

ROOT = Path(__file__).resolve().parents[1]
AGENTS = ("apg", "shac")
TASK = "double_swingup"


def timed_run(agent: str, x64: bool, steps: int, run_dir: Path, cache: Path) -> dict:
    """One train.py process of `steps` env steps; its summary's timings."""
    cmd = [sys.executable, str(ROOT / "train.py"), f"agent={agent}", f"env={TASK}"]
    cmd += [f"x64={str(x64).lower()}", f"total_steps={steps}", "stop_when_solved=false"]
    cmd += ["progress=false", f"run_dir={run_dir}", f"cache_dir={cache}"]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {done.stderr[-2000:]}")
    summary = json.loads((run_dir / "summary.json").read_text())
    return {
        "env_steps": summary["env_steps"],
        "train_s": summary["train_s"],
        "compile_s": summary["compile_s"],
        "train_s_per_m_steps": summary["train_s"] / summary["env_steps"] * 1e6,
    }


def outcome(run_dir: Path) -> dict:
    """A whole run's agent, precision, env steps, final evaluation and solved record."""
    config = json.loads((run_dir / "config.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    final = summary["final_eval"]
    return {
        "run_dir": str(run_dir),
        "agent": config["agent"]["name"],
        "seed": config["seed"],
        "x64": bool(config.get("x64", False)),
        "env_steps": summary["env_steps"],
        "train_s": summary["train_s"],
        "return_mean": final["return_mean"][0],
        "success": final["success"][0],
        "solved": summary["solved"] is not None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=409_600)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--outcomes", type=Path, nargs="*", default=[])
    parser.add_argument("--out", default="bench/results/x64_cost.json")
    args = parser.parse_args()
    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for agent in AGENTS:
                for x64 in (False, True):
                    name = f"{agent} {'float64' if x64 else 'float32'}"
                    # One cache per configuration: round 0 compiles, the others load.
                    cache = Path(tmp) / f"cache_{agent}_{x64}"
                    row = timed_run(agent, x64, args.steps, Path(tmp) / f"{name}_{r}", cache)
                    runs.setdefault(name, []).append(row)
                    print(f"round {r} {name}: {row}", flush=True)
    medians = {
        name: {
            "train_s_per_m_steps": statistics.median(r["train_s_per_m_steps"] for r in rows),
            "compile_s_cold": rows[0]["compile_s"],
        }
        for name, rows in runs.items()
    }
    for agent in AGENTS:
        f32, f64 = medians[f"{agent} float32"], medians[f"{agent} float64"]
        f64["ratio"] = f64["train_s_per_m_steps"] / f32["train_s_per_m_steps"]
    outcomes = [outcome(d) for d in args.outcomes]
    print("| run | s per M env steps (median) | compile (cold) | float64 / float32 |")
    print("|---|---|---|---|")
    for name, m in medians.items():
        ratio = f"{m['ratio']:.2f}x" if "ratio" in m else ""
        print(f"| {name} | {m['train_s_per_m_steps']:.1f} | {m['compile_s_cold']:.1f} | {ratio} |")
    for o in outcomes:
        where = f"{o['agent']} seed {o['seed']} x64={o['x64']}: {o['env_steps']:,} env steps"
        print(f"{where}, return {o['return_mean']:.1f}, success {o['success']:.3f}")
    report = {
        "machine": machine(),
        "task": TASK,
        "steps": args.steps,
        "rounds": args.rounds,
        "runs": runs,
        "medians": medians,
        "outcomes": outcomes,
    }
    write_report(ROOT / args.out, report)


if __name__ == "__main__":
    main()
