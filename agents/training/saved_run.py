"""A saved run: rebuild a train.py run directory's trainer from its config.json, restore its
last checkpoint, evaluate it (evaluate.py), render it, compare it with LQR."""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import jax
import numpy as np

from agents.hparams import from_dict, hp, require
from agents.training import run_directory
from agents.training.compilation import use_compilation_cache
from agents.training.config import default_cache_dir, parse_config
from agents.training.evaluation import balance_cost, lqr_act
from agents.training.reporting import VIDEO_FORMATS, episode_frames, write_video
from agents.training.trainer import Trainer
from rlcart.adapters.mujoco import TARGETS


@dataclasses.dataclass(frozen=True)
class EvaluateConfig:
    """What evaluate.py does (its command-line keys)."""

    run_dir: str  # a train.py run directory (with config.json and checkpoints/)
    eval_envs: int = hp(1024, ge=1)  # episodes per seed, from the task's reset distribution
    seed: int = 0  # evaluation key
    render: bool = False  # also write a video of one episode per seed to run_dir/videos/
    video_format: str = hp("gif", choices=VIDEO_FORMATS)  # gif or mp4 (H.264)
    cache_dir: str | None = default_cache_dir()  # JAX's persistent compilation cache; None: off
    # Run the policy in another simulator instead (transfer.json): "InvertedPendulum-v5"
    # (MuJoCo, for runs of inverted_pendulum_v5) or "InvertedDoublePendulum-v5" (for runs
    # of inverted_double_pendulum_v5), `episodes` episodes per seed.
    transfer: str | None = hp(None, choices=(None, *TARGETS))
    episodes: int = hp(100, ge=1)


def load_run(run_dir: Path, **changes):
    """(trainer, state, meta) of run_dir's last checkpoint, the trainer rebuilt from its
    config.json with the top-level `changes` (e.g. eval_envs=256); ValueError naming
    run_dir if it is not a train.py run directory with a checkpoint."""
    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"run_dir={str(run_dir)!r} is a file; expected a train.py run directory")
    if not config_path.is_file():
        raise ValueError(
            f"run_dir={str(run_dir)!r} has no config.json; expected a train.py run directory"
        )
    found = run_directory.latest_checkpoint(run_dir / "checkpoints")
    if found is None:
        raise ValueError(f"run_dir={str(run_dir)!r} has no checkpoints/ckpt_*.msgpack")
    cfg = json.loads(config_path.read_text())
    cfg.update(progress=False, **changes)
    train_config, spec, agent_config = parse_config(cfg)
    use_compilation_cache(train_config.cache_dir)  # before the first program, however small
    trainer = Trainer(train_config, spec, agent_config)
    initial = trainer.init_fn()(trainer.data, trainer.seed_keys())
    state, meta = run_directory.restore_checkpoint(found, initial)
    return trainer, state, dict(meta, checkpoint=found.name)


def evaluate_run(run_dir: Path | str, **keys) -> dict:
    """Metrics (lists over seeds, or a sweep's members, named in `members`) of the run's
    last checkpoint, strict JSON (a non-finite
    value is None, and `non_finite_values` counts them); for a task that compares
    with LQR, seed 0's balance cost against LQR's; with `render`, a video of one
    deterministic episode per seed in run_dir/videos/. `keys` are EvaluateConfig's others,
    checked before anything is built."""
    config = from_dict(EvaluateConfig, {"run_dir": str(run_dir), **keys}, "evaluate")
    with jax.enable_x64(saved_x64(Path(config.run_dir))):  # in the precision it trained in
        return _evaluate(config)


def saved_x64(run_dir: Path) -> bool:
    """Whether the run in `run_dir` trained in float64 (its config.json's `x64`); False
    where it has no config.json (load_run then says what is missing)."""
    path = Path(run_dir) / "config.json"
    return bool(path.is_file() and json.loads(path.read_text()).get("x64", False))


def _evaluate(config: EvaluateConfig) -> dict:
    run_dir = Path(config.run_dir)
    trainer, state, meta = load_run(run_dir, eval_envs=config.eval_envs, cache_dir=config.cache_dir)
    if config.transfer is not None:
        return transfer_run(trainer, state, meta, config)
    keys = jax.vmap(lambda k: jax.random.fold_in(k, config.seed))(trainer.seed_keys())
    metrics = jax.device_get(trainer.eval_fn()(trainer.data, state, keys))
    result = {
        "checkpoint": meta["checkpoint"],
        "env_steps": meta["env_steps"],
        "eval_envs": config.eval_envs,
        **member_names(trainer),
        **{k: np.asarray(v).tolist() for k, v in metrics.items()},
    }
    if trainer.task.compare_lqr:
        result.update(lqr_comparison(trainer, state, jax.random.fold_in(keys[0], 1)))
    if config.render:
        videos = render_videos(trainer, state, keys, run_dir / "videos", config.video_format)
        result["videos"] = videos
    return run_directory.strict_report(result)


def member_names(trainer: Trainer) -> dict:
    """{"members": ["learning_rate=0.001 seed 0", ...]} naming what each entry of a
    sweep's metric lists trained; {} without a sweep (the lists are over seeds)."""
    if not trainer.config.sweep:
        return {}
    return {
        "members": [
            f"{trainer.combination_name(combination)} seed {seed}"
            for combination, seed in trainer.members
        ]
    }


def render_videos(trainer: Trainer, state, keys, out_dir: Path, video_format: str) -> list[str]:
    """One episode per member (seed, or a sweep's combination and seed) from its evaluation
    key, written to out_dir; the paths."""
    record = functools.partial(trainer.record_fn(), trainer.data)
    paths = []
    for k, (combination, seed) in enumerate(trainer.members):
        policy = trainer.member_policy(state, k)
        states, forces, length = record(policy, jax.random.fold_in(keys[k], 2))
        frames = episode_frames(trainer.env_params, states, forces, length)
        name = trainer.combination_name(combination) + "_" if combination else ""
        path = out_dir / f"{trainer.config.env}_{name}seed{seed}.{video_format}"
        paths.append(str(write_video(frames, path, trainer.env_params)))
        print(f"wrote {path} ({int(length)} steps)")
    return paths


def lqr_comparison(trainer: Trainer, state, key) -> dict:
    """Seed 0's quadratic balance cost (Q = I, R = 1, until termination) against LQR's on
    the same starts."""
    venv, params = trainer.eval_venv, trainer.env_params
    policy = trainer.member_policy(state)
    cost = float(balance_cost(venv, params, trainer.agent.act, policy, key))
    lqr_cost = float(balance_cost(venv, params, *lqr_act(venv.env, params), key))
    return {"cost": cost, "lqr_cost": lqr_cost, "cost_ratio_to_lqr": cost / lqr_cost}


def transfer_run(trainer: Trainer, state, meta: dict, config: EvaluateConfig) -> dict:
    """Each member's deterministic policy run in `config.transfer`'s simulator (MuJoCo's
    InvertedPendulum-v5 or InvertedDoublePendulum-v5 through Gymnasium:
    rlcart.adapters.mujoco.run_policy), `episodes`
    episodes from its reset distribution (Gymnasium seeds config.seed, config.seed + 1, ...):
    success (the fraction lasting its 1,000 steps), return_mean (its own rewards) and
    max_abs_x (the largest |cart position| of any episode: whether the policy reaches the
    slider's limit, |x| = 1) as lists over members, strict JSON."""
    from rlcart.adapters.mujoco import run_policy

    task = TARGETS[config.transfer]
    require(
        trainer.config.env == task,
        "evaluate.transfer",
        config.transfer,
        f"a target of the run's task; {config.transfer} is modelled by env={task}, and this "
        f"run trained env={trainer.config.env}",
    )
    act = jax.jit(trainer.agent.act, static_argnums=3)
    key = jax.random.key(config.seed)
    results = []
    for k in range(trainer.num_members):
        policy = trainer.member_policy(state, k)
        found = run_policy(
            lambda obs, policy=policy: act(policy, obs, key, True),
            config.episodes,
            config.seed,
            config.transfer,
        )
        results.append(found)
        print(
            f"member {k}: success {found['success']:.3f}, return {found['return_mean']:.1f}, "
            f"largest |x| {found['max_abs_x_max']:.3f} m"
        )
    out = {
        "target": config.transfer,
        "checkpoint": meta["checkpoint"],
        "env_steps": meta["env_steps"],
        "episodes": config.episodes,
        "seed": config.seed,
        **member_names(trainer),
        **{
            k: [r[k] for r in results]
            for k in ("success", "return_mean", "return_std", "length_mean")
        },
        "max_abs_x": [r["max_abs_x_max"] for r in results],
    }
    return run_directory.strict_report(out)
