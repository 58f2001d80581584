"""A run directory and what is saved in it. It belongs to one run: what may start there, who
may write there, and what a resume may change; every such check runs before anything in the
directory is written.

- A fresh run (resume=false) into a directory that holds another run's checkpoints stops,
  unless overwrite=true, which deletes that run's outputs first.
- A lock file (`.lock`: the writer's host and process id) is held while a run writes; a
  second writer stops with a message naming the holder. A lock whose process is gone (same
  host) is stale and taken over with a warning.
- resume=true compares the new config with the directory's config.json and refuses any
  change outside `RESUMABLE` (keys that change how the run is watched, not what it trains).
- summary.json, eval.json and transfer.json are strict JSON (`strict_report`).

Checkpoints hold the whole agent state (flax msgpack serialization, never pickle). A
checkpoint is one file, `checkpoints/ckpt_<chunk>.msgpack`: a msgpack map of the run's
metadata (JSON text), the serialized state and the state's SHA-256. It is written to a
temporary file, flushed to disk and renamed into place, so a checkpoint is either whole or
absent, whatever moment a kill or a full disk strikes. `latest_checkpoint` returns the newest
checkpoint that parses and whose checksum matches, and names every newer one it had to pass
over. Each checkpoint carries its run's id (`meta["run_id"]`); pruning removes only the same
run's older ones. PRNG key arrays are stored as their raw key data and re-wrapped on restore,
so a resumed run continues with exactly the random stream it would have had.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import socket
import sys
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization
from jax.experimental import multihost_utils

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
CHECKPOINTS_KEPT = 3  # checkpoints of a run kept (the newest)
CHECKPOINT_FORMAT = 1


def claim(config, run_dir: Path) -> None:
    """Stop a fresh run (ValueError) where another run's checkpoints are, unless
    `config.overwrite`, which deletes that run's outputs (RUN_OUTPUTS)."""
    found = checkpoint_files(Path(run_dir) / "checkpoints")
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


def _is_key(leaf) -> bool:
    return isinstance(leaf, jax.Array) and jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def _to_raw(tree):
    return jax.tree.map(lambda x: jax.random.key_data(x) if _is_key(x) else x, tree)


def _on_host(tree):
    """numpy copies of every leaf; arrays split across processes are gathered first (a
    collective: every process must call this)."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    return multihost_utils.process_allgather(tree, tiled=True)


class CheckpointError(ValueError):
    """A checkpoint file that is not a whole, verified checkpoint."""


def _pack(state_bytes: bytes, meta: dict) -> bytes:
    digest = hashlib.sha256(state_bytes).hexdigest()
    record = {
        "format": CHECKPOINT_FORMAT,
        "meta": json.dumps(meta),
        "sha256": digest,
        "state": state_bytes,
    }
    return serialization.msgpack_serialize(record)


def read_checkpoint(path: Path) -> tuple[bytes, dict]:
    """(state bytes, meta) of checkpoint `path`; CheckpointError naming the file and what is
    wrong if it is truncated, corrupt or not a checkpoint."""
    try:
        record = serialization.msgpack_restore(Path(path).read_bytes())
        state_bytes, digest = record["state"], record["sha256"]
        meta = json.loads(record["meta"])
    except OSError as err:
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read: {err}") from None
    except Exception as err:  # msgpack's and the format's errors alike: not a checkpoint
        raise CheckpointError(
            f"checkpoint {str(path)!r} is corrupt or incomplete ({type(err).__name__}: {err})"
        ) from None
    if hashlib.sha256(state_bytes).hexdigest() != digest:
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt (its checksum does not match)")
    return state_bytes, meta


def checkpoint_state(path: Path) -> dict:
    """The saved state of checkpoint `path` as nested dicts of numpy arrays (the state's
    fields by name: e.g. "params", or SHAC's "actor")."""
    return serialization.msgpack_restore(read_checkpoint(path)[0])


def _checkpoint_index(path: Path) -> int | None:
    stem = path.name.removeprefix("ckpt_").removesuffix(".msgpack")
    return int(stem) if stem.isdigit() else None


def checkpoint_files(directory: Path) -> list[Path]:
    """The checkpoint files in `directory`, oldest first (by chunk index)."""
    if not Path(directory).is_dir():
        return []
    found = [p for p in Path(directory).glob("ckpt_*.msgpack") if _checkpoint_index(p) is not None]
    return sorted(found, key=_checkpoint_index)


def save_checkpoint(directory: Path, index: int, state, meta: dict, write: bool = True) -> Path:
    """Write checkpoint `index` atomically (temporary file, fsync, rename); keep the newest
    `CHECKPOINTS_KEPT` of this run (`meta["run_id"]`). With several processes, all call this
    and the one with `write` writes."""
    host = _on_host(_to_raw(state))
    path = Path(directory) / f"ckpt_{index:06d}.msgpack"
    if not write:
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(_pack(serialization.to_bytes(host), meta))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:  # a full disk, a read-only directory, ...
        tmp.unlink(missing_ok=True)
        raise CheckpointError(
            f"could not write checkpoint {str(path)!r}: {err}; the older checkpoints are intact"
        ) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _prune_checkpoints(path.parent, meta.get("run_id"), index)
    return path


def _prune_checkpoints(directory: Path, run_id, newest: int) -> None:
    """Remove this run's checkpoints older than its `CHECKPOINTS_KEPT` newest (up to `newest`)."""
    mine = []
    for p in checkpoint_files(directory):
        if _checkpoint_index(p) > newest:
            continue
        try:
            if read_checkpoint(p)[1].get("run_id") == run_id:
                mine.append(p)
        except CheckpointError:
            continue  # not this run's to remove
    for old in mine[:-CHECKPOINTS_KEPT]:
        old.unlink(missing_ok=True)


def latest_checkpoint(directory: Path) -> Path | None:
    """The newest whole, verified checkpoint in `directory`, or None. Each newer one that
    is corrupt or incomplete is named on stderr, and passed over."""
    for path in reversed(checkpoint_files(directory)):
        try:
            read_checkpoint(path)
        except CheckpointError as err:
            print(f"warning: {err}; using an older checkpoint", file=sys.stderr)
            continue
        return path
    return None


def restore_checkpoint(path: Path, template):
    """(state shaped like `template`, meta) from checkpoint `path`; CheckpointError if the
    file is damaged or its state does not fit `template` (another config)."""
    state_bytes, meta = read_checkpoint(path)
    try:
        raw = serialization.from_bytes(jax.device_get(_to_raw(template)), state_bytes)
    except (ValueError, KeyError, TypeError) as err:
        raise CheckpointError(
            f"checkpoint {str(path)!r} does not fit this config's training state ({err})"
        ) from None

    wrong = [
        f"{jax.tree_util.keystr(where)}: saved {np.shape(r)}, expected {np.shape(t)}"
        for (where, t), r in zip(
            jax.tree_util.tree_flatten_with_path(_to_raw(template))[0],
            jax.tree.leaves(raw),
            strict=True,
        )
        if np.shape(r) != np.shape(t)
    ]
    if wrong:
        raise CheckpointError(
            f"checkpoint {str(path)!r} does not fit this config's training state "
            f"({len(wrong)} arrays of another shape, e.g. {wrong[0]})"
        )

    def rewrap(t, r):
        if _is_key(t):
            return jax.random.wrap_key_data(np.asarray(r), impl=jax.random.key_impl(t))
        return np.asarray(r, dtype=t.dtype) if hasattr(t, "dtype") else r

    state = jax.tree.map(rewrap, template, raw)
    return state, meta
