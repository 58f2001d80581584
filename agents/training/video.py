"""Videos of a trained policy: one deterministic episode, rendered on the host.

Used by `evaluate.py render=true` (a GIF or MP4 per seed) and by training with
`video_every` (an image strip in TensorBoard and a GIF in the run directory). Every process
of a multi-process run records (a jitted call spans them all); only the first renders.
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import numpy as np

from agents.training.evaluation import record_episode
from rlcart.adapters.render import render, save_video, video_fps

VIDEO_FORMATS = ("gif", "mp4")
GIF_MAX_FPS = 50.0  # browsers slow GIF frames shorter than 20 ms; keep every k-th state


def episode_recorder(env, env_params, act):
    """jitted (policy_params, key) -> (states [T + 1], forces [T], length) of one episode
    (`record_episode`), compiled once for all the videos of a run."""
    return jax.jit(
        lambda policy_params, key: record_episode(env, env_params, act, policy_params, key)
    )


def episode_frames(env_params, states, forces, length, width: int = 480, height: int = 320):
    """uint8 frames [length + 1, H, W, 3] of a recorded episode (the start, then each
    step up to the one that ended it), each showing the force that produced it."""
    states, forces, length = jax.device_get((states, forces, int(length)))
    shown = jax.tree.map(lambda leaf: leaf[: length + 1], states)
    force = np.concatenate([[0.0], forces[:length]])
    return render(env_params, shown, force=force, width=width, height=height)


def write_video(frames: np.ndarray, path: Path, env_params) -> Path:
    """Save frames at the env's real time; a GIF keeps every k-th frame so that it plays at
    no more than GIF_MAX_FPS (still real time)."""
    fps = video_fps(env_params)
    if Path(path).suffix == ".gif" and fps > GIF_MAX_FPS:
        stride = math.ceil(fps / GIF_MAX_FPS)
        frames, fps = frames[::stride], fps / stride
    return save_video(frames, path, fps)


def image_strip(frames: np.ndarray, count: int = 8) -> np.ndarray:
    """`count` frames evenly spaced over the episode, side by side: uint8 [H, count W, 3]."""
    picks = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    return np.concatenate(list(frames[picks]), axis=1)
