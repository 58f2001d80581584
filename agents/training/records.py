"""Evaluation and records between chunks: the evaluation (TensorBoard eval/), the solved
check, gradient diagnostics and rollout videos, each on the programs `Trainer` builds."""

from __future__ import annotations

import functools
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from agents.training.programs import compile_program
from agents.training.progress import Progress
from agents.training.trainer import Trainer, first_seed


class Evaluations:
    """After every `eval_every` chunks: the evaluation (TensorBoard eval/), the solved check,
    and when asked a rollout video and gradient diagnostics."""

    def __init__(
        self, trainer: Trainer, evaluate, run_dir: Path, seed_keys, state, programs, store=None
    ):
        """Compiles (or loads from `store`) the diagnostics and video programs that
        `trainer.config` asks for."""
        self.trainer, self.evaluate, self.tracker = trainer, evaluate, None
        self.run_dir, self.seed_keys = run_dir, seed_keys
        config, key = trainer.config, seed_keys[0]
        self.diagnose = self.record = self.video = None
        data = trainer.data
        if config.diagnose_horizons:
            args = (data, state, seed_keys, jnp.int32(0))
            compiled = compile_program(
                trainer.diagnostics_fn(), programs, "diagnostics", *args, store=store
            )
            self.diagnose = functools.partial(compiled, data)
        if config.video_every:
            # Imported here, not at the top: rendering loads PIL, which only videos need.
            from agents.training import video

            self.video = video
            policy = first_seed(trainer.agent.policy_params(state))
            args = (data, policy, key)
            compiled = compile_program(
                trainer.record_fn(), programs, "record_episode", *args, store=store
            )
            self.record = functools.partial(compiled, data)

    def __call__(self, state, chunk: int, progress: Progress) -> None:
        start = time.perf_counter()
        self._evaluate(state, chunk, progress)
        progress.eval_s += time.perf_counter() - start

    def _evaluate(self, state, chunk: int, progress: Progress) -> None:
        config, step = self.trainer.config, progress.env_steps
        result = jax.device_get(self.evaluate(state, self.seed_keys, jnp.int32(chunk)))
        self.tracker.scalars({k: v[:, None] for k, v in result.items()}, np.array([step]), "eval/")
        progress.final_eval = result
        progress.evaluations += 1
        if config.video_every and progress.evaluations % config.video_every == 0:
            self._log_rollout(state, step)
        if self.diagnose is not None:
            found = self.diagnose(state, self.seed_keys, jnp.int32(chunk))
            for name, value in jax.device_get(found).items():
                self.tracker.scalar_once(f"diagnostics/{name}", value, step)
        solved = self.trainer.task.solved
        if not solved:
            return
        # [combinations, seeds]: a combination is solved when all its seeds meet the bar.
        seeds = config.num_seeds
        met = np.ones((len(self.trainer.combinations), seeds), bool)
        for metric, threshold in solved:
            met &= np.asarray(result[metric]).reshape(-1, seeds) >= threshold
        when = {
            "wall_s": progress.elapsed(),
            "process_s": progress.since_process_start(),
            "env_steps": step,
            "chunk": chunk,
        }
        if config.sweep:
            found = progress.solved_combinations or [None] * len(met)
            progress.solved_combinations = [
                old if old is not None or not row.all() else when
                for old, row in zip(found, met, strict=True)
            ]
        if progress.solved_at is None and met.all():
            progress.solved_at = when

    def final(self, state, chunk: int) -> dict:
        """The evaluation of a run resumed after its last chunk (nothing left to train): the
        one its last chunk had."""
        return jax.device_get(self.evaluate(state, self.seed_keys, jnp.int32(chunk)))

    def _log_rollout(self, state, step: int) -> None:
        """Seed 0's deterministic episode: a video in TensorBoard (eval/rollout; a 2 x 3 grid
        of frames instead where no video can be encoded) and a GIF in run_dir/videos/."""
        policy = first_seed(self.trainer.agent.policy_params(state))
        states, forces, length = self.record(policy, jax.random.fold_in(self.seed_keys[0], step))
        if not self.tracker.writers:  # not process 0: it recorded (a jitted call spans processes)
            return
        params, video = self.trainer.env_params, self.video
        frames = video.episode_frames(params, states, forces, length)
        if video.tensorboard_video_possible():
            clip, fps = video.real_time(frames, params, video.TENSORBOARD_MAX_FPS)
            self.tracker.video("eval/rollout", clip, fps, step)
        else:
            self.tracker.image("eval/rollout", video.image_grid(frames), step)
        video.write_video(frames, self.run_dir / "videos" / f"step_{step:012d}.gif", params)
