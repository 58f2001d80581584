"""TensorBoard tracking on the host side of the loop: one tensorboardX writer per training
member (a seed, or a sweep's combination and seed).

tensorboardX takes 0.3-0.7 s to import where google-cloud-storage is installed (as flax's
orbax brings it), which it imports for gs:// logs. So it is imported on a thread from the
moment this module is, while the run's other imports, its set-up and its compiles go on;
a Tracker waits for it.
"""

from __future__ import annotations

import importlib
import threading
from pathlib import Path

import numpy as np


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
