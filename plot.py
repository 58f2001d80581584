"""Plot learning curves: `python plot.py runs=[runs/a,runs/b] out=curves.png` (+ labels=[APG,PPO],
metric=train/episode_return, spread=std).

Reads each run's TensorBoard event files (agents.training.plotting) and saves one image with
the metric against env steps and against wall-clock seconds; prints one line per run. Bad
input (a missing run directory, one without event files, a metric a run did not log, a
label count that does not match) exits with status 2 and a message, before anything is
drawn. Thin Hydra glue.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from agents.training import cli
from agents.training.plotting import PlotConfig, plot_config, plot_runs

cli.store("plot_schema", PlotConfig)


@hydra.main(config_path="configs", config_name="plot", version_base="1.3")
def main(cfg: DictConfig) -> None:
    def job():
        config = plot_config(cli.plain(cfg))
        return config, plot_runs(config)

    config, curves = cli.exit_on_error(job, "tensorboard")
    for label, curve in curves.items():
        print(curve.describe(label))
    print(f"wrote {config.out}")


if __name__ == "__main__":
    main()
