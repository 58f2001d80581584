"""TensorBoard tracking on the host side of the loop: one tensorboardX writer per seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tensorboardX import SummaryWriter
from tensorboardX.summary import hparams as hparams_summary


class Tracker:
    """TensorBoard writers (one per seed; none when `enabled` is False, e.g. on every
    process but the first)."""

    def __init__(
        self, run_dir: Path, num_seeds: int, enabled: bool = True, purge_step: int | None = None
    ):
        """`purge_step`: TensorBoard drops the events at and after it already in the log (a
        resumed run's, logged after its checkpoint by the process that was stopped)."""
        base = Path(run_dir) / "tensorboard"
        names = [base] if num_seeds == 1 else [base / f"seed_{k}" for k in range(num_seeds)]
        self.writers = (
            [SummaryWriter(str(n), purge_step=purge_step) for n in names] if enabled else []
        )

    def scalars(self, metrics: dict[str, np.ndarray], steps: np.ndarray, prefix: str = ""):
        """metrics: name -> [num_seeds, len(steps)] values, written at `steps`."""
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
        """One value, the same for every seed, at `step`."""
        self.scalars({name: np.full((len(self.writers), 1), value)}, np.array([step]))

    def image(self, tag: str, image: np.ndarray, step: int):
        """An [H, W, 3] uint8 image in seed 0's log."""
        if self.writers:
            self.writers[0].add_image(tag, image, int(step), dataformats="HWC")

    def flush(self) -> None:
        """Write every queued event to disk (before a checkpoint, so that a kill after it
        loses no event at or before the checkpoint's step)."""
        for writer in self.writers:
            writer.flush()

    def close(
        self,
        hparams: dict,
        final: dict[str, np.ndarray],
        step: int,
        seeds: list[int] | None = None,
        schema: dict | None = None,
    ):
        """Write each seed's hparams session into its own run (no sub-run): its
        `hparams` plus the seed it used (`seeds[k]`), and the final metrics as
        `hparam/<name>` scalars at `step`. The experiment's columns are `schema`'s keys
        (every agent's fields, so runs of different agents share one table), else the
        run's own."""
        for k, writer in enumerate(self.writers):
            values = {n: float(np.asarray(v)[k]) for n, v in final.items()}
            # A non-finite final value is left out (the run's non_finite_values tag counts it).
            metrics = {f"hparam/{n}": v for n, v in values.items() if np.isfinite(v)}
            session = {**hparams, **({"seed": seeds[k]} if seeds else {})}
            columns = {**(schema or {}), **session}
            experiment, _, _ = hparams_summary(columns, metrics)
            _, start, end = hparams_summary(session, metrics)
            events = writer._get_file_writer()
            for summary in (experiment, start, end):
                events.add_summary(summary)
            for name, value in metrics.items():
                writer.add_scalar(name, value, int(step))
            writer.close()
