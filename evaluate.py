"""Evaluate a trained policy: `python evaluate.py run_dir=runs/...`.

Rebuilds the run from its config.json, restores its last checkpoint and runs a jitted,
deterministic evaluation over `eval_envs` episodes per seed; prints and writes eval.json.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import hydra
import jax
import numpy as np
from omegaconf import DictConfig

import train
from agents import checkpoint
from agents.driver import Trainer


def evaluate_run(run_dir: Path, eval_envs: int = 1024, seed: int = 0) -> dict:
    """Metrics (lists over seeds) of run_dir's last checkpoint."""
    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    if not config_path.is_file():
        raise ValueError(
            f"run_dir={str(run_dir)!r} has no config.json; expected a train.py run directory"
        )
    found = checkpoint.latest(run_dir / "checkpoints")
    if found is None:
        raise ValueError(f"run_dir={str(run_dir)!r} has no checkpoints/ckpt_*.msgpack")
    cfg = json.loads(config_path.read_text())
    cfg.update(eval_envs=eval_envs, progress=False)
    trainer = Trainer(*train.parse_config(cfg))
    state, meta = checkpoint.restore(found, trainer.init_fn()(trainer.seed_keys()))
    keys = jax.vmap(lambda k: jax.random.fold_in(k, seed))(trainer.seed_keys())
    metrics = jax.device_get(trainer.eval_fn()(state, keys))
    return {
        "checkpoint": found.name,
        "env_steps": meta["env_steps"],
        "eval_envs": eval_envs,
        **{k: np.asarray(v).tolist() for k, v in metrics.items()},
    }


@hydra.main(config_path="configs", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    logging.getLogger("jax").setLevel(logging.WARNING)
    try:
        result = evaluate_run(Path(cfg.run_dir), int(cfg.eval_envs), int(cfg.seed))
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    (Path(cfg.run_dir) / "eval.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
