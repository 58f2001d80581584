"""What a run reports, on the host side of the loop: its TensorBoard events, one
tensorboardX writer per training member, a seed or a sweep's combination and seed
(`Tracker`); the evaluations between chunks, with the solved check, gradient diagnostics
and rollout videos (`Evaluations`, on the programs `Trainer` builds); and the videos of a
trained policy (`episode_frames`, `write_video`), which evaluate.py's `render=true` writes
too.

tensorboardX takes 0.3-0.7 s to import where google-cloud-storage is installed (as flax's
orbax brings it), which it imports for gs:// logs. So it is imported on a thread from the
moment this module is, while the run's other imports, its set-up and its compiles go on;
a Tracker waits for it.

A video is one deterministic episode (`Trainer.record_fn`), rendered on the host: a video in
TensorBoard (eval/rollout) and a GIF in the run directory every `video_every` evaluations,
or a GIF or MP4 per seed from evaluate.py. Every process of a multi-process run records (a
jitted call spans them all); only the first renders. Rendering loads PIL, which only videos
need: `rlcart.render` imports it on first use.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import math
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import rlcart
from agents.training.compilation import Compiler
from agents.training.supervision import Progress

VIDEO_FORMATS = ("gif", "mp4")
GIF_MAX_FPS = 50.0  # browsers slow GIF frames shorter than 20 ms; keep every k-th state
# TensorBoard's eval/rollout: a GIF encoded by tensorboardX (add_video, through moviepy),
# whose encoding takes about 20 ms per 480 x 320 frame here, so it keeps fewer frames.
TENSORBOARD_MAX_FPS = 25.0


def _import_tensorboardx() -> None:
    importlib.import_module("tensorboardX")


# Not a daemon: a process that ends early (a refused run directory, a bad key) waits for the
# import at exit instead of killing the thread inside a C extension's import (glibc aborts:
# "FATAL: exception not rethrown", status -6).
_IMPORTING = threading.Thread(target=_import_tensorboardx, name="import-tensorboardX")
_IMPORTING.start()


def _tensorboardx(module: str = "tensorboardX"):
    _IMPORTING.join()
    return importlib.import_module(module)  # raises here if the thread's import failed


class Tracker:
    """TensorBoard writers, one per training member (a seed, or a sweep's combination and
    seed) in its own folder; none when `enabled` is False (e.g. on every process but the
    first)."""

    def __init__(self, dirs: list[Path], enabled: bool = True, purge_step: int | None = None):
        """`dirs`: each member's event folder. `purge_step`: TensorBoard drops the events at
        and after it already in the log (a resumed run's, logged after its checkpoint by
        the process that was stopped)."""
        self._dirs = list(dirs) if enabled else []
        writer = _tensorboardx().SummaryWriter if self._dirs else None
        self.writers = [writer(str(d), purge_step=purge_step) for d in self._dirs]

    def scalars(self, metrics: dict[str, np.ndarray], steps: np.ndarray, prefix: str = ""):
        """metrics: name -> [members, len(steps)] values, written at `steps`."""
        if not self.writers:
            return
        dropped = np.zeros(len(self.writers), int)
        for name, values in metrics.items():
            values = np.asarray(values).reshape(len(self.writers), -1)
            for k, (writer, row) in enumerate(zip(self.writers, values, strict=True)):
                for step, value in zip(steps, row, strict=True):
                    if np.isfinite(value):
                        writer.add_scalar(prefix + name, float(value), int(step))
                    else:  # TensorBoard cannot show it: counted instead, visibly
                        dropped[k] += 1
        for writer, count in zip(self.writers, dropped, strict=True):
            if count:
                tag = f"{prefix or 'train/'}non_finite_values"
                writer.add_scalar(tag, float(count), int(steps[-1]))

    def scalar_once(self, name: str, value: float, step: int) -> None:
        """One value, the same for every member, at `step`."""
        self.scalars({name: np.full((len(self.writers), 1), value)}, np.array([step]))

    def image(self, tag: str, image: np.ndarray, step: int):
        """An [H, W, 3] uint8 image in member 0's log."""
        if self.writers:
            self.writers[0].add_image(tag, image, int(step), dataformats="HWC")

    def video(self, tag: str, frames: np.ndarray, fps: float, step: int) -> None:
        """uint8 frames [T, H, W, 3] as a video (an animated GIF in TensorBoard's Images
        tab) in member 0's log; tensorboardX's add_video, which encodes it with moviepy."""
        if self.writers:
            clip = np.transpose(frames, (0, 3, 1, 2))[None]  # [1, T, 3, H, W]
            self.writers[0].add_video(tag, clip, int(step), fps=fps)

    def flush(self) -> None:
        """Write every queued event to disk (before a checkpoint, so that a kill after it
        loses no event at or before the checkpoint's step)."""
        for writer in self.writers:
            writer.flush()

    def close(self, sessions: list[dict], final: dict[str, np.ndarray], step: int, schema: dict):
        """Write each member's hparams session into its own run (no sub-run):
        `sessions[k]` (its hyperparameters, seed included), and the final metrics as
        `hparam/<name>` scalars at `step`. The experiment's columns are `schema`'s keys
        (every agent's fields, so runs of different agents share one table) and the
        session's."""
        hparams_summary = _tensorboardx("tensorboardX.summary").hparams
        for k, writer in enumerate(self.writers):
            values = {n: float(np.asarray(v)[k]) for n, v in final.items()}
            # A non-finite final value is left out (the run's non_finite_values tag counts it).
            metrics = {f"hparam/{n}": v for n, v in values.items() if np.isfinite(v)}
            experiment, _, _ = hparams_summary({**schema, **sessions[k]}, metrics)
            _, start, end = hparams_summary(sessions[k], metrics)
            events = writer._get_file_writer()
            for summary in (experiment, start, end):
                events.add_summary(summary)
            for name, value in metrics.items():
                writer.add_scalar(name, value, int(step))
            writer.close()


class Evaluations:
    """After every `eval_every` chunks: the evaluation (TensorBoard eval/), the solved check,
    and when asked a rollout video and gradient diagnostics."""

    def __init__(self, trainer, evaluate, run_dir: Path, seed_keys, state, programs, store=None):
        """Compiles (or loads from `store`) the diagnostics and video programs that
        `trainer.config` (a `Trainer`'s) asks for."""
        self.trainer, self.evaluate, self.tracker = trainer, evaluate, None
        self.run_dir, self.seed_keys = run_dir, seed_keys
        config, key = trainer.config, seed_keys[0]
        self.diagnose = self.record = None
        data, compiler = trainer.data, Compiler(store, programs)
        if config.diagnose_horizons:
            args = (data, state, seed_keys, jnp.int32(0))
            compiled = compiler.program("diagnostics", trainer.diagnostics_fn(), *args)
            self.diagnose = functools.partial(compiled, data)
        if config.video_every:
            args = (data, trainer.member_policy(state), key)
            compiled = compiler.program("record_episode", trainer.record_fn(), *args)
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
        policy = self.trainer.member_policy(state)
        states, forces, length = self.record(policy, jax.random.fold_in(self.seed_keys[0], step))
        if not self.tracker.writers:  # not process 0: it recorded (a jitted call spans processes)
            return
        params = self.trainer.env_params
        frames = episode_frames(params, states, forces, length)
        if tensorboard_video_possible():
            clip, fps = real_time(frames, params, TENSORBOARD_MAX_FPS)
            self.tracker.video("eval/rollout", clip, fps, step)
        else:
            self.tracker.image("eval/rollout", image_grid(frames), step)
        write_video(frames, self.run_dir / "videos" / f"step_{step:012d}.gif", params)


def episode_frames(env_params, states, forces, length, width: int = 480, height: int = 320):
    """uint8 frames [length + 1, H, W, 3] of a recorded episode (the start, then each
    step up to the one that ended it), each showing the force that produced it."""
    states, forces, length = jax.device_get((states, forces, int(length)))
    shown = jax.tree.map(lambda leaf: leaf[: length + 1], states)
    force = np.concatenate([[0.0], forces[:length]])
    return rlcart.render.render(env_params, shown, force=force, width=width, height=height)


def real_time(frames: np.ndarray, env_params, max_fps: float) -> tuple[np.ndarray, float]:
    """(frames, fps) that play the episode at the env's real time: every k-th frame, k the
    smallest that keeps fps <= max_fps."""
    fps = rlcart.render.video_fps(env_params)
    stride = max(1, math.ceil(fps / max_fps))
    return frames[::stride], fps / stride


def write_video(frames: np.ndarray, path: Path, env_params) -> Path:
    """Save frames at the env's real time; a GIF keeps every k-th frame so that it plays at
    no more than GIF_MAX_FPS (still real time)."""
    if Path(path).suffix == ".gif":
        frames, fps = real_time(frames, env_params, GIF_MAX_FPS)
    else:
        fps = rlcart.render.video_fps(env_params)
    return rlcart.render.save_video(frames, path, fps)


def tensorboard_video_possible() -> bool:
    """Whether tensorboardX can encode a video: its add_video needs moviepy."""
    return importlib.util.find_spec("moviepy") is not None


def image_grid(frames: np.ndarray, rows: int = 2, columns: int = 3) -> np.ndarray:
    """`rows * columns` full-size frames evenly spaced over the episode (each labelled with
    its step by the renderer), row by row: uint8 [rows H, columns W, 3]: TensorBoard's
    eval/rollout where no video can be encoded (no moviepy)."""
    count = rows * columns
    picks = np.linspace(0, len(frames) - 1, count).round().astype(int)
    chosen = frames[picks]
    return np.concatenate(
        [
            np.concatenate(list(chosen[r * columns : (r + 1) * columns]), axis=1)
            for r in range(rows)
        ],
        axis=0,
    )
