"""The training driver: jitted chunks of updates, evaluation, tracking and checkpoints.

`log_every` updates are fused into one jitted `lax.scan` chunk, compiled ahead of time
once; `num_seeds` independent seeds run in one jit with `jax.vmap`. Between chunks the
host writes TensorBoard scalars, evaluates, checkpoints and shows progress. Nothing here
depends on which agent is trained.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tensorboardX import SummaryWriter
from tqdm import tqdm

import rlcart
from agents import checkpoint
from agents.base import AgentSpec, require
from agents.common import evaluate
from agents.video import episode_frames, episode_recorder, image_strip, write_video
from rlcart.vec import device_count


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Run-level settings (top-level keys of configs/config.yaml)."""

    env: str = "balance"  # registered task name
    env_overrides: tuple[tuple[str, Any], ...] = ()  # EnvParams keyword overrides
    randomize: tuple[tuple[str, tuple[float, float]], ...] = ()  # per-env U(low, high) physics
    num_envs: int = 4096  # training envs per seed
    seed: int = 0  # seed k of num_seeds uses seed + k
    num_seeds: int = 1  # independent seeds trained together with vmap
    total_steps: int = 10_000_000  # env steps per seed (rounded up to whole updates)
    log_every: int = 10  # updates per jitted chunk (and per log write)
    eval_every: int = 1  # chunks between evaluations (and one at the end)
    eval_envs: int = 1024  # episodes per evaluation
    checkpoint_every: int = 10  # chunks between checkpoints (and one at the end); 0: end only
    resume: bool = False  # continue from the run directory's last checkpoint
    solved_metric: str = ""  # eval metric that defines "solved" ("" for none)
    solved_threshold: float = 0.0  # solved when solved_metric >= this
    stop_when_solved: bool = False  # end the run at the first solved evaluation
    progress: bool = True  # show a progress bar
    diagnose_horizons: tuple[int, ...] = ()  # log gradient diagnostics at these horizons
    video_every: int = 0  # evaluations between rollout videos (TensorBoard + videos/); 0: none
    devices: Any = None  # None: one device; "all": every device (all processes); or a count

    def validate(self, where: str = "") -> None:
        p = f"{where}." if where else ""
        for name, minimum in (
            ("num_envs", 1),
            ("num_seeds", 1),
            ("total_steps", 1),
            ("log_every", 1),
            ("eval_every", 1),
            ("eval_envs", 1),
            ("checkpoint_every", 0),
            ("video_every", 0),
        ):
            value = getattr(self, name)
            require(value >= minimum, f"{p}{name}", value, f"an integer >= {minimum}")
        require(
            all(h >= 1 for h in self.diagnose_horizons),
            f"{p}diagnose_horizons",
            self.diagnose_horizons,
            "positive integers",
        )
        metrics = ("", "return_mean", "length_mean", "success")
        require(
            self.solved_metric in metrics,
            f"{p}solved_metric",
            self.solved_metric,
            f"one of {', '.join(repr(m) for m in metrics)}",
        )


def _check_devices(config: TrainConfig) -> int:
    """The device count of `config.devices`; ValueError unless the batches divide into it."""
    try:
        count = device_count(config.devices)
    except ValueError as err:
        raise ValueError(f"config.{err}") from None
    for name in ("num_envs", "eval_envs"):
        value = getattr(config, name)
        require(
            value % count == 0,
            f"config.{name}",
            value,
            f"a multiple of the {count} devices of devices={config.devices!r}",
        )
    return count


def _squeeze(tree):
    return jax.tree.map(lambda x: x[0], tree)


def _expand(tree):
    return jax.tree.map(lambda x: x[None], tree)


class Trainer:
    """Builds the agent and its compiled functions for one configuration."""

    def __init__(self, config: TrainConfig, spec: AgentSpec, agent_config):
        self.config = config
        env, self.env_params = rlcart.make(config.env, **dict(config.env_overrides))
        self.device_count = _check_devices(config)
        # The env batch is split across the devices (rlcart.VecEnv's shard_map); parameters
        # and optimiser state stay replicated: they are small, and every device needs all
        # of them for its envs' forward and backward passes. XLA reduces the gradients and
        # metrics (means over envs) across devices inside the jitted update.
        self.venv = rlcart.VecEnv(env, config.num_envs, config.devices)
        self.eval_venv = rlcart.VecEnv(env, config.eval_envs, config.devices)
        # Domain randomisation: each training env keeps its own physics, drawn once from the
        # ranges (checked here, on the host); evaluation uses the nominal parameters.
        self.train_params = self.env_params
        if config.randomize:
            key = jax.random.key(config.seed + 0x0D0)
            self.train_params = rlcart.randomize(
                key, self.env_params, dict(config.randomize), config.num_envs
            )
        steps_per_update = self._probe_steps(spec, agent_config)
        self.num_updates = max(1, math.ceil(config.total_steps / steps_per_update))
        self.num_chunks = math.ceil(self.num_updates / config.log_every)
        self.agent = spec.factory(agent_config, self.venv, self.train_params, self.num_updates)
        self.steps_per_update = self.agent.steps_per_update

    def _probe_steps(self, spec, agent_config) -> int:
        # The factory (and its config checks) runs before anything is compiled.
        return spec.factory(agent_config, self.venv, self.train_params, 1).steps_per_update

    def seed_keys(self):
        seeds = self.config.seed + jnp.arange(self.config.num_seeds)
        return jax.vmap(jax.random.key)(seeds)

    def _per_seed(self, fn):
        """fn over one seed -> the same over a leading [num_seeds] axis (vmap if > 1)."""
        if self.config.num_seeds == 1:
            return lambda *args: _expand(fn(*_squeeze(args)))
        return jax.vmap(fn)

    def init_fn(self):
        return jax.jit(self._per_seed(self.agent.init))

    def chunk_fn(self, shardings=None):
        """jitted state -> (state, metrics) over `log_every` updates; with `shardings` (the
        initial state's), the state keeps them from chunk to chunk (the env batch split
        across devices, the rest replicated)."""

        def chunk(state):
            return jax.lax.scan(
                lambda s, _: self.agent.update(s), state, None, length=self.config.log_every
            )

        if shardings is None:
            return jax.jit(self._per_seed(chunk))
        return jax.jit(
            self._per_seed(chunk), in_shardings=(shardings,), out_shardings=(shardings, None)
        )

    def diagnostics_fn(self):
        """jitted (state, key) -> {tag: value} gradient diagnostics of seed 0's deterministic
        policy (rlcart.diagnostics), differentiating everything `act` takes."""
        from rlcart.diagnostics import gradient_diagnostics

        def run(state, key):
            policy_params = jax.tree.map(lambda x: x[0], self.agent.policy_params(state))
            policy = lambda pp, obs: self.agent.act(pp, obs, key, True)
            found = gradient_diagnostics(
                self.eval_venv,
                self.env_params,
                policy,
                policy_params,
                key,
                self.config.diagnose_horizons,
            )
            return {
                f"{name}_h{h}": value
                for h, values in found.items()
                for name, value in values.items()
            }

        return jax.jit(run)

    def eval_fn(self):
        def run(state, key):
            params = self.agent.policy_params(state)
            return evaluate(self.eval_venv, self.env_params, self.agent.act, params, key)

        return jax.jit(self._per_seed(run))


class _Tracker:
    """TensorBoard writers (one per seed), on the host side of the loop."""

    def __init__(self, run_dir: Path, num_seeds: int, enabled: bool = True):
        base = run_dir / "tensorboard"
        names = [base] if num_seeds == 1 else [base / f"seed_{k}" for k in range(num_seeds)]
        self.writers = [SummaryWriter(str(n)) for n in names] if enabled else []

    def scalars(self, metrics: dict[str, np.ndarray], steps: np.ndarray, prefix: str = ""):
        """metrics: name -> [num_seeds, len(steps)] values, written at `steps`."""
        if not self.writers:
            return
        for name, values in metrics.items():
            values = np.asarray(values).reshape(len(self.writers), -1)
            for writer, row in zip(self.writers, values, strict=True):
                for step, value in zip(steps, row, strict=True):
                    if np.isfinite(value):
                        writer.add_scalar(prefix + name, float(value), int(step))

    def image(self, tag: str, image: np.ndarray, step: int):
        """An [H, W, 3] uint8 image in seed 0's log."""
        if self.writers:
            self.writers[0].add_image(tag, image, int(step), dataformats="HWC")

    def close(self, hparams: dict, final: dict[str, np.ndarray]):
        for k, writer in enumerate(self.writers):
            metrics = {f"hparam/{n}": float(np.asarray(v)[k]) for n, v in final.items()}
            writer.add_hparams(hparams, metrics, name="hparams")
            writer.close()


def _log_rollout(record, trainer: Trainer, tracker: _Tracker, state, key, run_dir: Path, step):
    """Seed 0's deterministic episode (`record`: agents.video.episode_recorder): an image
    strip in TensorBoard (eval/rollout) and a GIF in run_dir/videos/."""
    policy = _squeeze(trainer.agent.policy_params(state))
    states, forces, length = record(policy, jax.random.fold_in(key, step))
    if not tracker.writers:  # not process 0: it recorded (a jitted call spans processes)
        return
    frames = episode_frames(trainer.env_params, states, forces, length)
    tracker.image("eval/rollout", image_strip(frames[:, ::2, ::2]), step)
    write_video(frames, run_dir / "videos" / f"step_{step:012d}.gif", trainer.env_params)


def _compile_all(trainer: Trainer, seed_keys, eval_keys):
    """The initial state and the chunk and evaluation functions compiled ahead of time for
    its shapes and shardings (the env batch split across devices); they cannot recompile."""
    state = trainer.init_fn().lower(seed_keys).compile()(seed_keys)
    shardings = jax.tree.map(lambda leaf: leaf.sharding, state)
    chunk = trainer.chunk_fn(shardings).lower(state).compile()
    return state, chunk, trainer.eval_fn().lower(state, eval_keys).compile()


def policy_checksum(trainer: Trainer, state) -> str:
    """sha256 of every seed's policy parameters: equal across processes of one run."""
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(jax.device_get(trainer.agent.policy_params(state))):
        digest.update(np.ascontiguousarray(leaf).tobytes())
    return digest.hexdigest()


def train(
    config: TrainConfig, spec: AgentSpec, agent_config, run_dir: Path, hparams: dict | None = None
) -> dict:
    """Train and evaluate; write TensorBoard logs, checkpoints and summary.json to
    `run_dir`; return the summary."""
    start = time.perf_counter()
    run_dir = Path(run_dir)
    require(
        not (config.resume and jax.process_count() > 1),
        "config.resume",
        config.resume,
        "false with several processes (a restore onto devices of several processes is not "
        "implemented)",
    )
    trainer = Trainer(config, spec, agent_config)
    ckpt_dir = run_dir / "checkpoints"
    seed_keys = trainer.seed_keys()
    # Each seed's evaluation key follows from its own seed, so a seed evaluates the same
    # alone or among others.
    eval_keys = jax.vmap(lambda k: jax.random.fold_in(k, 0xE7A1))(seed_keys)
    compile_start = time.perf_counter()
    state, chunk, evaluate_ = _compile_all(trainer, seed_keys, eval_keys)
    compile_s = time.perf_counter() - compile_start
    # With several processes (jax.distributed) every process runs the same loop, since each
    # jitted call spans all of them; only process 0 writes logs, videos and checkpoints.
    lead = jax.process_index() == 0
    first_chunk, env_steps_done, elapsed_before = 0, 0, 0.0
    found = checkpoint.latest(ckpt_dir) if config.resume else None
    if config.resume and found is None:
        print(f"resume=true but {ckpt_dir} has no checkpoint: starting afresh")
    if found is not None:
        state, meta = checkpoint.restore(found, state)
        first_chunk, env_steps_done = meta["chunk"] + 1, meta["env_steps"]
        elapsed_before = meta.get("elapsed_s", 0.0)

    diagnose = trainer.diagnostics_fn() if config.diagnose_horizons else None
    record = None
    if config.video_every:
        record = episode_recorder(trainer.venv.env, trainer.env_params, trainer.agent.act)
    tracker = _Tracker(run_dir, config.num_seeds, enabled=lead)
    tracker.scalars(
        {"compile_s": np.full((config.num_seeds, 1), compile_s)},
        np.array([env_steps_done]),
        "perf/",
    )
    total_env_steps = trainer.num_updates * trainer.steps_per_update
    bar = tqdm(
        total=total_env_steps,
        initial=env_steps_done,
        unit="step",
        unit_scale=True,
        disable=not (config.progress and lead),
        dynamic_ncols=True,
    )
    solved_at, final_eval, last_chunk, evaluations = None, None, first_chunk - 1, 0
    train_s = 0.0
    for c in range(first_chunk, trainer.num_chunks):
        t0 = time.perf_counter()
        state, metrics = chunk(state)
        metrics = jax.device_get(metrics)
        dt = time.perf_counter() - t0
        train_s += dt
        last_chunk = c
        updates = c * config.log_every + np.arange(1, config.log_every + 1)
        steps = updates * trainer.steps_per_update
        env_steps_done = int(steps[-1])
        tracker.scalars(metrics, steps)
        rate = config.log_every * trainer.steps_per_update / dt
        tracker.scalars(
            {"env_steps_per_s": np.full((config.num_seeds, 1), rate)}, steps[-1:], "perf/"
        )
        is_last = c == trainer.num_chunks - 1
        ret = np.nanmean(metrics.get("train/episode_return", np.array([np.nan])))
        bar.set_postfix(steps_per_s=f"{rate:.3g}", ret=f"{ret:.4g}")
        bar.update(config.log_every * trainer.steps_per_update)
        if (c + 1) % config.eval_every == 0 or is_last:
            final_eval = jax.device_get(
                evaluate_(
                    state, jax.vmap(jax.random.fold_in)(eval_keys, jnp.full(config.num_seeds, c))
                )
            )
            tracker.scalars({k: v[:, None] for k, v in final_eval.items()}, steps[-1:], "eval/")
            evaluations += 1
            if config.video_every and evaluations % config.video_every == 0:
                _log_rollout(record, trainer, tracker, state, seed_keys[0], run_dir, env_steps_done)
            if diagnose is not None:
                diag = jax.device_get(diagnose(state, jax.random.fold_in(seed_keys[0], c)))
                tracker.scalars(
                    {k: np.full((config.num_seeds, 1), v) for k, v in diag.items()},
                    steps[-1:],
                    "diagnostics/",
                )
            if (
                config.solved_metric
                and solved_at is None
                and np.all(final_eval[config.solved_metric] >= config.solved_threshold)
            ):
                solved_at = {
                    "wall_s": time.perf_counter() - start + elapsed_before,
                    "env_steps": env_steps_done,
                    "chunk": c,
                }
        meta = {
            "chunk": c,
            "env_steps": env_steps_done,
            "elapsed_s": time.perf_counter() - start + elapsed_before,
        }
        stop = config.stop_when_solved and solved_at is not None
        if (config.checkpoint_every and (c + 1) % config.checkpoint_every == 0) or is_last or stop:
            checkpoint.save(ckpt_dir, c, state, meta, write=lead)
        if stop:
            break
    bar.close()
    if final_eval is None:  # resumed after the last chunk: evaluate what was restored
        final_eval = jax.device_get(evaluate_(state, eval_keys))
    summary = {
        "env": config.env,
        "agent": spec.name,
        "num_seeds": config.num_seeds,
        "env_steps": env_steps_done,
        "chunks_run": last_chunk - first_chunk + 1,
        "compile_s": compile_s,
        "train_s": train_s,
        "wall_s": time.perf_counter() - start,
        "env_steps_per_s": (last_chunk - first_chunk + 1)
        * config.log_every
        * trainer.steps_per_update
        / max(train_s, 1e-9),
        "solved": solved_at,
        "final_eval": {k: np.asarray(v).tolist() for k, v in final_eval.items()},
        "devices": trainer.device_count,
        "processes": jax.process_count(),
        "policy_checksum": policy_checksum(trainer, state),
    }
    tracker.close(hparams or {}, final_eval)
    if lead:
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
