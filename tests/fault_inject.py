"""Run train.py with one fault struck during its Nth checkpoint write, or paused in its
Nth chunk (a test helper, run as a subprocess by tests/test_faults.py):

    python tests/fault_inject.py POINT N train.py-overrides...

POINT is where the process is killed with SIGKILL inside run_directory.save_checkpoint:
`open` (as the temporary file is opened), `write` (half the bytes written), `fsync` (all
written, not yet flushed to disk), `rename` (before the rename into place), `renamed` (after
it, before pruning) or `prune` (the same run's oldest checkpoint just removed); or `enospc`:
the write fails as on a full disk; or `pause`: the Nth chunk this process runs, once
computed, prints PAUSED on stdout and waits for SIGINT or SIGTERM before it returns, so that
a signal is sure to come while the run is training.
"""

from __future__ import annotations

import builtins
import errno
import os
import pathlib
import runpy
import signal
import sys
import time
import types
from pathlib import Path

POINTS = ("open", "write", "fsync", "rename", "renamed", "prune", "enospc", "pause")
PAUSED = "PAUSED"
PAUSE_LIMIT_S = 300  # a pause no signal ends fails the run rather than hanging the suite
ROOT = Path(__file__).resolve().parents[1]


def _kill() -> None:
    sys.stdout.flush()
    os.kill(os.getpid(), signal.SIGKILL)


class _Torn:
    """A file whose write stops the process half-way (or fails: no space left)."""

    def __init__(self, f, point: str):
        self._f, self._point = f, point

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()

    def write(self, data: bytes) -> int:
        if self._point == "enospc":
            self._f.write(data[: len(data) // 3])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._f.write(data[: len(data) // 2])
        self._f.flush()
        _kill()

    def __getattr__(self, name):
        return getattr(self._f, name)


def _pause_in_chunk(nth: int) -> None:
    """Make the `nth` chunk this process runs wait, once computed, for a signal."""
    from agents.training import supervision, trainer

    chunks, received = 0, []
    real_chunk, real_handle = trainer._train_chunk, supervision.Signals._handle

    def handle(self, signum, frame):
        received.append(signum)
        return real_handle(self, signum, frame)

    def train_chunk(*args, **kwargs):
        nonlocal chunks
        state = real_chunk(*args, **kwargs)
        chunks += 1
        if chunks == nth:
            print(PAUSED, flush=True)
            deadline = time.monotonic() + PAUSE_LIMIT_S
            while not received:
                if time.monotonic() > deadline:
                    raise SystemExit(f"fault_inject: no signal within {PAUSE_LIMIT_S} s")
                time.sleep(0.01)
        return state

    supervision.Signals._handle = handle
    trainer._train_chunk = train_chunk


def _run_train_py(overrides: list[str]) -> None:
    sys.argv = [str(ROOT / "train.py"), *overrides]
    runpy.run_path(str(ROOT / "train.py"), run_name="__main__")


def main() -> None:
    from agents.training import run_directory

    point, nth, overrides = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
    if point not in POINTS:
        raise SystemExit(f"POINT={point!r}; expected one of {', '.join(POINTS)}")
    if point == "pause":
        _pause_in_chunk(nth)
        _run_train_py(overrides)
        return
    saves = 0
    real_save, real_open = run_directory.save_checkpoint, builtins.open
    real_fsync, real_replace, real_unlink = os.fsync, os.replace, pathlib.Path.unlink

    def save(*args, **kwargs):
        nonlocal saves
        saves += 1
        return real_save(*args, **kwargs)

    def struck() -> bool:
        return saves == nth

    def open_(file, mode="r", *args, **kwargs):
        if struck() and str(file).endswith(".tmp") and point == "open":
            _kill()
        f = real_open(file, mode, *args, **kwargs)
        if struck() and str(file).endswith(".tmp") and point in ("write", "enospc"):
            return _Torn(f, point)
        return f

    def fsync(fd):
        if struck() and point == "fsync":
            _kill()
        return real_fsync(fd)

    def replace(src, dst):
        if struck() and point == "rename":
            _kill()
        real_replace(src, dst)
        if struck() and point == "renamed":
            _kill()

    def unlink(self, missing_ok=False):
        real_unlink(self, missing_ok=missing_ok)
        if struck() and point == "prune" and self.suffix == ".msgpack":
            _kill()

    run_directory.save_checkpoint = save
    # The module's own name for open (its checkpoint writes alone use it): no other file is
    # touched.
    run_directory.open = open_
    run_directory.os = types.SimpleNamespace(**{**vars(os), "fsync": fsync, "replace": replace})
    pathlib.Path.unlink = unlink
    _run_train_py(overrides)


if __name__ == "__main__":
    # This checkout's agents and rlcart, which train.py run from the checkout imports: the
    # script's own folder (tests/) comes first on sys.path, and an installed rlcart may point
    # at another checkout.
    sys.path.insert(0, str(ROOT))
    main()
