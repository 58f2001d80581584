"""Evaluate a trained policy: `python evaluate.py run_dir=runs/...`.

Rebuilds the run from its config.json, restores its last checkpoint and runs a jitted,
deterministic evaluation over `eval_envs` episodes per seed; prints and writes eval.json.
With `render=true` it also writes a video of one episode per seed to run_dir/videos/
(`video_format=gif` or `mp4`), at the env's real time.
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
from agents.common import lqr_act, quadratic_cost
from agents.driver import Trainer
from agents.video import check_format, episode_frames, episode_recorder, write_video


def evaluate_run(
    run_dir: Path,
    eval_envs: int = 1024,
    seed: int = 0,
    render: bool = False,
    video_format: str = "gif",
) -> dict:
    """Metrics (lists over seeds) of run_dir's last checkpoint; with `render`, also a video
    of one deterministic episode per seed in run_dir/videos/."""
    run_dir = Path(run_dir)
    if not isinstance(render, bool):
        raise ValueError(f"render={render!r} is invalid; expected true or false")
    check_format(video_format)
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
    result = {
        "checkpoint": found.name,
        "env_steps": meta["env_steps"],
        "eval_envs": eval_envs,
        **{k: np.asarray(v).tolist() for k, v in metrics.items()},
    }
    if trainer.config.env == "balance":
        result.update(lqr_comparison(trainer, state, jax.random.fold_in(keys[0], 1)))
    if render:
        result["videos"] = render_videos(trainer, state, keys, run_dir / "videos", video_format)
    return result


def render_videos(trainer: Trainer, state, keys, out_dir: Path, video_format: str) -> list[str]:
    """One episode per seed from its evaluation key, written to out_dir; the paths."""
    record = episode_recorder(trainer.venv.env, trainer.env_params, trainer.agent.act)
    policies = trainer.agent.policy_params(state)
    paths = []
    for k in range(trainer.config.num_seeds):
        policy = jax.tree.map(lambda x, k=k: x[k], policies)
        states, forces, length = record(policy, jax.random.fold_in(keys[k], 2))
        frames = episode_frames(trainer.env_params, states, forces, length)
        path = out_dir / f"{trainer.config.env}_seed{trainer.config.seed + k}.{video_format}"
        paths.append(str(write_video(frames, path, trainer.env_params)))
        print(f"wrote {path} ({int(length)} steps)")
    return paths


def lqr_comparison(trainer: Trainer, state, key) -> dict:
    """Seed 0's quadratic balance cost (Q = I, R = 1, until termination) against LQR's on
    the same starts."""
    venv, params = trainer.eval_venv, trainer.env_params
    policy = jax.tree.map(lambda x: x[0], trainer.agent.policy_params(state))
    cost = float(quadratic_cost(venv, params, trainer.agent.act, policy, key))
    lqr_cost = float(quadratic_cost(venv, params, *lqr_act(params), key))
    return {"cost": cost, "lqr_cost": lqr_cost, "cost_ratio_to_lqr": cost / lqr_cost}


@hydra.main(config_path="configs", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    logging.getLogger("jax").setLevel(logging.WARNING)
    try:
        result = evaluate_run(
            Path(cfg.run_dir),
            int(cfg.eval_envs),
            int(cfg.seed),
            cfg.render,
            cfg.video_format,
        )
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    (Path(cfg.run_dir) / "eval.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
