"""PPO on swing-up, tuned in good faith: a greedy staged sweep, one `train.py` process per
trial, each trial the same env-step budget and seed. Each stage varies one group of keys
around the best config so far (the first stage from a start that follows PureJaxRL's
continuous practice: normalised observations, scaled rewards, no entropy bonus) and keeps
the winner, scored by the mean evaluation return of the trial's last three evaluations
(1,024 episodes each). What it finds is `configs/tuned/ppo_swingup.yaml`.

    python studies/ppo_swingup_sweep.py [--budget 5000000] [--out PATH.json]

Prints a table per stage and writes every trial (overrides, final and best evaluation, the
first env steps and seconds from the process start at which the evaluation return reached
the -450 reference) as JSON.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from agents.training.plotting import load_curve

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench/machine_info.py
from machine_info import machine, write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# Energy pumping (Astrom & Furuta, Automatica 2000) with an LQR catch, on swing-up's starts.
REFERENCE = -450.0

START = {
    "num_envs": 64,
    "agent.num_steps": 128,
    "agent.learning_rate": 3e-4,
    "agent.reward_scale": 0.1,
    "agent.gamma": 0.99,
    "agent.ent_coef": 0.0,
    "agent.normalize_obs": True,
    "agent.anneal_lr": True,
}
# Each stage: a list of changes to try against the best so far (which is kept in the running).
STAGES = {
    "learning rate x reward scale": [
        {"agent.learning_rate": lr, "agent.reward_scale": scale}
        for lr in (3e-4, 1e-3, 3e-3)
        for scale in (0.1, 0.01)
    ],
    "envs x steps": [
        {"num_envs": envs, "agent.num_steps": steps}
        for envs, steps in ((16, 128), (256, 32), (1024, 16), (256, 128))
    ],
    "gamma": [{"agent.gamma": g} for g in (0.95, 0.995)],
    "normalisation and entropy": [
        {"agent.normalize_obs": False},
        {"agent.ent_coef": 0.01},
        {"agent.anneal_lr": False},
    ],
}


def _overrides(config: dict, budget: int) -> list[str]:
    updates = budget // (config["num_envs"] * config["agent.num_steps"])
    log_every = max(1, updates // 20)  # about 20 evaluations per trial
    args = [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in config.items()]
    return ["agent=ppo", "env=swingup", f"total_steps={budget}", f"log_every={log_every}", *args]


def trial(config: dict, budget: int, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [sys.executable, str(ROOT / "train.py"), *_overrides(config, budget)]
        cmd += [f"seed={seed}", "progress=false", "stop_when_solved=false", f"run_dir={run_dir}"]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
        process_s = time.perf_counter() - start
        curve = load_curve(run_dir, "eval/return_mean")
        success = load_curve(run_dir, "eval/success")
        summary = json.loads((run_dir / "summary.json").read_text())
    values = curve.mean
    reached = [i for i, v in enumerate(values) if v >= REFERENCE]
    return {
        "config": config,
        "score": float(values[-3:].mean()),
        "final_return": float(values[-1]),
        "final_success": float(success.mean[-1]),
        "best_return": float(values.max()),
        "reference_env_steps": int(curve.steps[reached[0]]) if reached else None,
        "reference_s": float(curve.seconds[reached[0]]) if reached else None,
        "process_s": process_s,
        "env_steps_per_s": summary["env_steps_per_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--budget", type=int, default=5_000_000, help="env steps per trial")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="studies/results/ppo_swingup_sweep.json")
    args = parser.parse_args()
    best = trial(START, args.budget, args.seed)
    trials = [best]
    print(f"start: score {best['score']:.1f}  {START}", flush=True)
    for stage, changes in STAGES.items():
        print(f"\n## {stage}")
        print(f"{'score':>8} {'final':>8} {'success':>7} {'to -450':>10} {'M steps/s':>9}  change")
        for change in changes:
            config = {**best["config"], **change}
            if config == best["config"]:
                continue
            found = trial(config, args.budget, args.seed)
            trials.append({**found, "stage": stage})
            steps = found["reference_env_steps"]
            print(
                f"{found['score']:8.1f} {found['final_return']:8.1f} {found['final_success']:7.3f}"
                f" {f'{steps:,}' if steps else 'no':>10} {found['env_steps_per_s'] / 1e6:9.3f}"
                f"  {change}",
                flush=True,
            )
            if found["score"] > best["score"]:
                best = found
        print(f"best after {stage}: score {best['score']:.1f}  {best['config']}")
    report = {
        "machine": machine(),
        "budget_env_steps": args.budget,
        "seed": args.seed,
        "best": best,
        "trials": trials,
    }
    write_report(Path(args.out), report)


if __name__ == "__main__":
    main()
