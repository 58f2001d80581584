"""A run directory belongs to one run: what may start there, who may write there, and what a
resume may change. Every check here runs before anything in the directory is written.

- A fresh run (resume=false) into a directory that holds another run's checkpoints stops,
  unless overwrite=true, which deletes that run's outputs first.
- A lock file (`.lock`: the writer's host and process id) is held while a run writes; a
  second writer stops with a message naming the holder. A lock whose process is gone (same
  host) is stale and taken over with a warning.
- resume=true compares the new config with the directory's config.json and refuses any
  change outside `RESUMABLE` (keys that change how the run is watched, not what it trains).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import sys
from pathlib import Path
from typing import Any

import jax

from agents.training import checkpoint

# What a previous run left in a run directory, deleted by overwrite=true.
RUN_OUTPUTS = ("checkpoints", "tensorboard", "videos", "summary.json", "config.json")
# Top-level keys a resume may change: evaluation, checkpoint, logging and device settings.
RESUMABLE = (
    "resume",
    "overwrite",
    "progress",
    "eval_every",
    "eval_envs",
    "checkpoint_every",
    "stop_when_solved",
    "stop_success",
    "video_every",
    "diagnose_horizons",
    "cache_dir",
    "devices",
    "stall_warning_s",
)
LOCK = ".lock"


def claim(config, run_dir: Path) -> None:
    """Stop a fresh run (ValueError) where another run's checkpoints are, unless
    `config.overwrite`, which deletes that run's outputs (RUN_OUTPUTS)."""
    found = checkpoint.files(Path(run_dir) / "checkpoints")
    if config.resume or not found:
        return
    if not config.overwrite:
        raise ValueError(
            f"run_dir={str(run_dir)!r} already holds a run's checkpoints ({found[-1].name}); "
            "pass resume=true to continue it, overwrite=true to delete it and start afresh, "
            "or choose another run_dir"
        )
    if jax.process_index() != 0:  # process 0 alone writes (and deletes)
        return
    for name in RUN_OUTPUTS:
        path = Path(run_dir) / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)


def _flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(tree, dict):
        return {prefix: tree}
    out = {}
    for key, value in tree.items():
        out.update(_flat(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def check_resume(saved: dict, cfg: dict, run_dir: Path) -> None:
    """ValueError naming every key whose value differs between the run's saved config
    (config.json) and the resuming `cfg`, but the RESUMABLE ones."""
    old, new = _flat(saved), _flat(cfg)
    changed = sorted(
        (k for k in set(old) | set(new) if k not in RESUMABLE and old.get(k) != new.get(k)),
        key=lambda k: (k not in ("agent.name", "env.name"), k),  # another agent or task first
    )
    if changed:
        shown = ", ".join(f"{k} ({old.get(k)!r} -> {new.get(k)!r})" for k in changed[:4])
        more = f" and {len(changed) - 4} more" if len(changed) > 4 else ""
        raise ValueError(
            f"resume=true in {str(run_dir)!r} with a changed config: {shown}{more}; a resume "
            f"may change only {', '.join(RESUMABLE)} (start another run_dir for the rest)"
        )


def saved_config(run_dir: Path) -> dict | None:
    """The run's config.json, or None if it has none; ValueError if it is not JSON."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError as err:
        raise ValueError(f"{str(path)!r} is not valid JSON ({err})") from None


def usable(run_dir: Path, key: str = "run_dir") -> None:
    """Create `run_dir` if needed; ValueError (one line, naming `key`) if it or a folder
    above it is a file, or it cannot be created or written."""
    path = Path(run_dir)
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        what = "is a file" if existing == path else f"is inside a file ({str(existing)!r})"
        raise ValueError(f"{key}={str(path)!r} {what}; expected a directory (or a new path)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"{key}={str(path)!r} cannot be created: {err.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ValueError(f"{key}={str(path)!r} is not writable")


def strict_json(value) -> tuple[Any, int]:
    """(`value` with every non-finite float replaced by None (strict JSON), how many were)."""
    if isinstance(value, dict):
        pairs = {k: strict_json(v) for k, v in value.items()}
        return {k: v for k, (v, _) in pairs.items()}, sum(n for _, n in pairs.values())
    if isinstance(value, list | tuple):
        pairs = [strict_json(v) for v in value]
        return [v for v, _ in pairs], sum(n for _, n in pairs)
    if isinstance(value, float) and not math.isfinite(value):
        return None, 1
    return value, 0


def strict_report(data: dict) -> dict:
    """`data` as strict JSON (each non-finite float written as None) with
    `non_finite_values` counting them: what summary.json, eval.json and transfer.json hold."""
    strict, count = strict_json(data)
    return {**strict, "non_finite_values": count}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


class Lock:
    """`run_dir/.lock` held by this process while it writes the run (a context manager;
    re-entering it in the same process is a no-op)."""

    _held: set[Path] = set()

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir).resolve() / LOCK
        self.owner = False

    def __enter__(self) -> Lock:
        if self.path in Lock._held:
            return self
        usable(self.path.parent)
        me = {"host": socket.gethostname(), "pid": os.getpid()}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                gone = holder.get("host") == me["host"] and not _alive(int(holder.get("pid", -1)))
                if not holder or gone:  # empty: its writer died before it wrote itself in
                    print(
                        f"warning: {self.path} was left by process {holder.get('pid')}, which "
                        "is gone (or it is empty); taking it over",
                        file=sys.stderr,
                    )
                    self.path.unlink(missing_ok=True)
                    continue
                raise ValueError(
                    f"run_dir={str(self.path.parent)!r} is in use by process "
                    f"{holder.get('pid')} on {holder.get('host')} ({self.path}); wait for it to "
                    "end, or delete the lock file if that process is gone"
                ) from None
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            Lock._held.add(self.path)
            self.owner = True
            return self
        raise ValueError(f"could not take {self.path}")

    def _holder(self) -> dict:
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return {}

    def __exit__(self, *exc) -> None:
        if self.owner:
            Lock._held.discard(self.path)
            self.path.unlink(missing_ok=True)


class Interrupted(Exception):
    """A run stopped by SIGINT or SIGTERM after a chunk, its checkpoint and summary written;
    `exit_code` is the shell's convention (128 + the signal's number)."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code
