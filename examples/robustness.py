"""Domain randomisation: APG on balance trained on nominal physics and on randomised pole
mass and length, then both evaluated over a grid of pole masses and lengths.

    python examples/robustness.py [--small] [--out docs/robustness.png] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import jax
import numpy as np

from agents.training.evaluation import format_table, robustness_grid, save_heatmap
from agents.training.saved_run import load_run
from agents.training.trainer import run

MASSES = [0.05, 0.1, 0.3, 0.6, 1.0]
LENGTHS = [0.3, 0.6, 1.0, 2.0, 3.0]


def config(randomize: dict, small: bool, seed: int) -> dict:
    return {
        "seed": seed,
        "agent": {"name": "apg"},
        "env": {"name": "balance", "overrides": {}, "randomize": randomize},
        "num_envs": 1024 if small else 4096,
        "total_steps": (12 if small else 16) * 1_024_000,
        "log_every": 5,
        "eval_envs": 256,
        "progress": False,
    }


def train_and_grid(cfg: dict, run_dir: Path) -> dict:
    run(cfg, run_dir)
    trainer, state, _ = load_run(run_dir)
    grid = {"pole_mass": MASSES, "pole_half_length": LENGTHS}
    return robustness_grid(trainer, state, grid, jax.random.key(cfg["seed"] + 123))


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--small", action="store_true", help="a reduced run for CI")
    parser.add_argument("--out", default="docs/robustness.png")
    parser.add_argument("--seed", type=int, default=0, help="the random seed of both runs")
    args = parser.parse_args()
    ranges = {"pole_mass": [0.05, 1.0], "pole_half_length": [0.3, 3.0]}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, randomize in (("nominal", {}), ("randomised", ranges)):
            results[name] = train_and_grid(
                config(randomize, args.small, args.seed), Path(tmp) / name
            )
            print(f"\n{name} physics in training")
            print(format_table(results[name]))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for name, result in results.items():
        save_heatmap(
            result,
            out.with_name(f"{out.stem}_{name}{out.suffix}"),
            title=f"APG, {name} training: success",
        )
    summary = {
        name: {
            "mean_success": float(np.mean(r["success"])),
            "min_success": float(np.min(r["success"])),
            "cells_above_0.99": int(np.sum(r["success"] >= 0.99)),
        }
        for name, r in results.items()
    }
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
