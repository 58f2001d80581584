"""Videos of a trained policy: one deterministic episode, rendered on the host.

Episodes are recorded by `Trainer.record_fn` (agents.training.driver). Used by
`evaluate.py render=true` (a GIF or MP4 per seed) and by training with
`video_every` (a video in TensorBoard, eval/rollout, and a GIF in the run directory). Every process
of a multi-process run records (a jitted call spans them all); only the first renders.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import jax
import numpy as np

from rlcart.adapters.render import render, save_video, video_fps

VIDEO_FORMATS = ("gif", "mp4")
GIF_MAX_FPS = 50.0  # browsers slow GIF frames shorter than 20 ms; keep every k-th state
# TensorBoard's eval/rollout: a GIF encoded by tensorboardX (add_video, through moviepy),
# whose encoding takes about 20 ms per 480 x 320 frame here, so it keeps fewer frames.
TENSORBOARD_MAX_FPS = 25.0


def episode_frames(env_params, states, forces, length, width: int = 480, height: int = 320):
    """uint8 frames [length + 1, H, W, 3] of a recorded episode (the start, then each
    step up to the one that ended it), each showing the force that produced it."""
    states, forces, length = jax.device_get((states, forces, int(length)))
    shown = jax.tree.map(lambda leaf: leaf[: length + 1], states)
    force = np.concatenate([[0.0], forces[:length]])
    return render(env_params, shown, force=force, width=width, height=height)


def real_time(frames: np.ndarray, env_params, max_fps: float) -> tuple[np.ndarray, float]:
    """(frames, fps) that play the episode at the env's real time: every k-th frame, k the
    smallest that keeps fps <= max_fps."""
    fps = video_fps(env_params)
    stride = max(1, math.ceil(fps / max_fps))
    return frames[::stride], fps / stride


def write_video(frames: np.ndarray, path: Path, env_params) -> Path:
    """Save frames at the env's real time; a GIF keeps every k-th frame so that it plays at
    no more than GIF_MAX_FPS (still real time)."""
    if Path(path).suffix == ".gif":
        frames, fps = real_time(frames, env_params, GIF_MAX_FPS)
    else:
        fps = video_fps(env_params)
    return save_video(frames, path, fps)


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
