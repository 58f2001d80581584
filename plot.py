"""Plot learning curves: `python plot.py runs=[runs/a,runs/b] out=curves.png` (+ labels=[APG,PPO],
metric=train/episode_return, spread=std).

Reads each run's TensorBoard event files (agents/plotting.py) and saves one image with the
metric against env steps and against wall-clock seconds; prints one line per run. Bad input
(a missing run directory, one without event files, a metric a run did not log, a label
count that does not match) exits with status 2 and a message, before anything is drawn.
"""

from __future__ import annotations

import logging
import sys
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from agents.base import config_from_dict
from agents.plotting import Curve, PlotConfig, plot_runs


def parse_config(cfg: dict[str, Any]) -> PlotConfig:
    """Plain dict of configs/plot.yaml -> PlotConfig; `runs=runs/a` may name just one run."""
    cfg = {k: v for k, v in cfg.items() if k != "hydra"}
    if cfg.get("runs") in (None, "???"):
        raise ValueError("runs is required, e.g. runs=[runs/a,runs/b]")
    for key in ("runs", "labels"):
        if isinstance(cfg.get(key), str):
            cfg[key] = [cfg[key]]
    return config_from_dict(PlotConfig, cfg, where="plot")


def _one_line(label: str, curve: Curve) -> str:
    seeds = f"mean of {curve.num_seeds} seeds" if curve.num_seeds > 1 else "1 seed"
    return (
        f"{label}: {curve.metric} {curve.mean[-1]:.4g} ({seeds}) at "
        f"{curve.steps[-1]:,} env steps, {curve.seconds[-1]:.1f} s; {curve.steps.size} points"
    )


@hydra.main(config_path="configs", config_name="plot", version_base="1.3")
def main(cfg: DictConfig) -> None:
    logging.getLogger("tensorboard").setLevel(logging.WARNING)  # Hydra sets the root to INFO
    try:
        config = parse_config(OmegaConf.to_container(cfg, resolve=True))
        curves = plot_runs(config)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    for label, curve in curves.items():
        print(_one_line(label, curve))
    print(f"wrote {config.out}")


if __name__ == "__main__":
    main()
