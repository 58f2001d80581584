"""Evaluate a trained policy: `python evaluate.py run_dir=runs/...`.

Rebuilds the run from its config.json, restores its last checkpoint and runs a jitted,
deterministic evaluation over `eval_envs` episodes per seed; prints and writes eval.json.
With `render=true` it also writes a video of one episode per seed to run_dir/videos/
(`video_format=gif` or `mp4`), at the env's real time. With
`transfer=InvertedPendulum-v5 episodes=100` it runs the policy of an `inverted_pendulum_v5`
run in MuJoCo instead and writes transfer.json. Thin Hydra glue over
agents.training.saved_run.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from agents.training import cli
from agents.training.saved_run import EvaluateConfig, evaluate_run

cli.store("evaluate_schema", EvaluateConfig)


@hydra.main(config_path="configs", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    plain = cli.plain(cfg)
    result = cli.exit_on_error(lambda: evaluate_run(**plain), "jax")
    name = "eval.json" if plain.get("transfer") is None else "transfer.json"
    (Path(plain["run_dir"]) / name).write_text(json.dumps(result, indent=2))
    print(json.dumps(result))
    if result["non_finite_values"]:  # a diverged policy or physics: said, and status 2
        print(
            f"error: {result['non_finite_values']} values of the evaluation are not finite "
            "(null in eval.json); the policy or the physics diverged",
            file=sys.stderr,
        )
        sys.exit(2)


if __name__ == "__main__":
    main()
