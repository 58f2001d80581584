"""Train an agent: `python train.py agent=apg num_envs=4096` (Hydra overrides).

Thin Hydra glue: the composed config becomes a plain dict once, here, and the library
(agents.training) turns it into frozen dataclasses; bad values stop the run before anything
is compiled. `python train.py --cfg job` prints every key with its default.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from agents.training import cli
from agents.training.config import start_runtime
from agents.training.trainer import run, summary_line

cli.store_train_schemas()


@hydra.main(config_path="configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = cli.run_dir(cfg)

    def job():
        plain = cli.plain(cfg)
        start_runtime(plain)
        return run(plain, run_dir)

    summary = cli.exit_on_error(job, "jax")
    print(summary_line(summary))
    if summary["processes"] > 1:  # identical in every process: they train one model together
        print(f"policy checksum: {summary['policy_checksum']}")
    print(f"run directory: {run_dir}")


if __name__ == "__main__":
    main()
