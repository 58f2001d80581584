"""What the agents that mix simulator gradients with sampled ones chose during training, from
train.py runs' TensorBoard logs: GI-PPO's alpha and the size of its action gradients, SAPO's
temperature and entropy, mixed SHAC's analytic weight and the two estimates' variances,
beside every run's evaluation success, against env steps.

    python studies/mixing.py RUN_DIR ... [--names NAME ...] [--out studies/results/mixing.json]
        [--figure docs/media/mixing.png]

`--names` labels the runs in the figure (one per run; by default the agent, SHAC's gradient
option and x64).

Each run's series are its logged values (a point per update for the training tags, per
evaluation for eval/*), thinned to at most `--points` evenly spaced ones.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))  # bench/machine_info.py
from machine_info import machine, write_report  # noqa: E402

# What each agent's mechanism logs (agents/algorithms/*.py), by the label a run gets.
MECHANISM = {
    "gippo": ("train/alpha", "train/action_grad_norm", "train/out_of_clip"),
    "sapo": ("train/alpha", "train/entropy"),
    "shac mixed": (
        "train/analytic_weight",
        "train/analytic_variance",
        "train/likelihood_variance",
    ),
}
OUTCOME = ("eval/success", "eval/return_mean")


def label(config: dict) -> str:
    """A run's agent, with SHAC's gradient option and x64 when set."""
    agent = config["agent"]
    name = agent["name"]
    if name == "shac" and agent.get("gradient", "analytic") == "mixed":
        name = "shac mixed"
    return name + (" x64" if config.get("x64") else "")


def series(run_dir: Path, points: int, name: str | None = None) -> dict:
    """The run's label, seed, config and thinned series of its mechanism's and outcome's tags."""
    from agents.training.plotting import event_dirs, read_scalars

    config = json.loads((run_dir / "config.json").read_text())
    kind = label(config)
    event_dir = event_dirs(run_dir)[0]
    out = {}
    for tag in MECHANISM.get(kind.removesuffix(" x64"), ()) + OUTCOME:
        steps, _, values = read_scalars(event_dir, tag)
        keep = np.unique(np.linspace(0, len(steps) - 1, min(points, len(steps))).astype(int))
        out[tag] = {"env_steps": steps[keep].tolist(), "values": values[keep].tolist()}
    return {
        "run_dir": str(run_dir),
        "kind": kind,
        "label": name or kind,
        "seed": config["seed"],
        "series": out,
    }


def figure(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    for run in runs:
        s, name = run["series"], f"{run['label']} (seed {run['seed']})"
        curve = s["eval/success"]
        axes[0].plot(np.array(curve["env_steps"]) / 1e6, curve["values"], label=name)
        steps = lambda tag, s=s: np.array(s[tag]["env_steps"]) / 1e6  # noqa: E731
        if run["kind"].startswith("gippo"):
            axes[1].semilogy(
                steps("train/alpha"), s["train/alpha"]["values"], label=f"{name}: alpha"
            )
            axes[1].semilogy(
                steps("train/action_grad_norm"), s["train/action_grad_norm"]["values"], "--",
                label=f"{name}: RMS dA/du",
            )  # fmt: skip
        if run["kind"].startswith("sapo"):
            axes[2].semilogy(steps("train/alpha"), s["train/alpha"]["values"], label=name)
        if run["kind"].startswith("shac mixed"):
            weight = s["train/analytic_weight"]["values"]
            axes[3].plot(steps("train/analytic_weight"), weight, label=name)
    titles = (
        "evaluation success",
        "GI-PPO: alpha, RMS of dA/du",
        "SAPO: temperature",
        "SHAC mixed: analytic weight",
    )
    for ax, title in zip(axes, titles, strict=True):
        ax.set_title(title)
        ax.set_xlabel("env steps (M)")
        if ax.lines:
            ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--names", nargs="*", default=None)
    parser.add_argument("--points", type=int, default=100)
    parser.add_argument("--out", default="studies/results/mixing.json")
    parser.add_argument("--figure", default="docs/media/mixing.png")
    args = parser.parse_args()
    names = args.names or [None] * len(args.runs)
    if len(names) != len(args.runs):
        parser.error(f"--names gives {len(names)} names for {len(args.runs)} runs")
    runs = [series(r, args.points, n) for r, n in zip(args.runs, names, strict=True)]
    for run in runs:
        success = run["series"]["eval/success"]
        best = max(success["values"])
        print(f"{run['label']} seed {run['seed']}: best success {best:.3f}, last "
              f"{success['values'][-1]:.3f} at {success['env_steps'][-1]:,} env steps")  # fmt: skip
    write_report(ROOT / args.out, {"machine": machine(), "runs": runs})
    figure(runs, ROOT / args.figure)


if __name__ == "__main__":
    main()
