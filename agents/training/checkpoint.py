"""Checkpoints of the whole agent state (flax msgpack serialization, never pickle).

A checkpoint is one file, `ckpt_<chunk>.msgpack`: a msgpack map of the run's metadata (JSON
text), the serialized state and the state's SHA-256. It is written to a temporary file,
flushed to disk and renamed into place, so a checkpoint is either whole or absent, whatever
moment a kill or a full disk strikes. `latest` returns the newest checkpoint that parses and
whose checksum matches, and names every newer one it had to pass over. Each checkpoint
carries its run's id (`meta["run_id"]`); pruning removes only the same run's older ones.

PRNG key arrays are stored as their raw key data and re-wrapped on restore, so a resumed
run continues with exactly the random stream it would have had.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import jax
import numpy as np
from flax import serialization
from jax.experimental import multihost_utils

KEEP = 3  # checkpoints of a run kept (the newest)
FORMAT = 1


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
    record = {"format": FORMAT, "meta": json.dumps(meta), "sha256": digest, "state": state_bytes}
    return serialization.msgpack_serialize(record)


def read(path: Path) -> tuple[bytes, dict]:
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


def state_dict(path: Path) -> dict:
    """The saved state of checkpoint `path` as nested dicts of numpy arrays (the state's
    fields by name: e.g. "params", or SHAC's "actor")."""
    return serialization.msgpack_restore(read(path)[0])


def _index(path: Path) -> int | None:
    stem = path.name.removeprefix("ckpt_").removesuffix(".msgpack")
    return int(stem) if stem.isdigit() else None


def files(directory: Path) -> list[Path]:
    """The checkpoint files in `directory`, oldest first (by chunk index)."""
    if not Path(directory).is_dir():
        return []
    found = [p for p in Path(directory).glob("ckpt_*.msgpack") if _index(p) is not None]
    return sorted(found, key=_index)


def save(directory: Path, index: int, state, meta: dict, write: bool = True) -> Path:
    """Write checkpoint `index` atomically (temporary file, fsync, rename); keep the newest
    `KEEP` of this run (`meta["run_id"]`). With several processes, all call this and the one
    with `write` writes."""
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
    _prune(path.parent, meta.get("run_id"), index)
    return path


def _prune(directory: Path, run_id, newest: int) -> None:
    """Remove this run's checkpoints older than its `KEEP` newest (up to `newest`)."""
    mine = []
    for p in files(directory):
        if _index(p) > newest:
            continue
        try:
            if read(p)[1].get("run_id") == run_id:
                mine.append(p)
        except CheckpointError:
            continue  # not this run's to remove
    for old in mine[:-KEEP]:
        old.unlink(missing_ok=True)


def latest(directory: Path) -> Path | None:
    """The newest whole, verified checkpoint in `directory`, or None. Each newer one that
    is corrupt or incomplete is named on stderr, and passed over."""
    for path in reversed(files(directory)):
        try:
            read(path)
        except CheckpointError as err:
            print(f"warning: {err}; using an older checkpoint", file=sys.stderr)
            continue
        return path
    return None


def restore(path: Path, template):
    """(state shaped like `template`, meta) from checkpoint `path`; CheckpointError if the
    file is damaged or its state does not fit `template` (another config)."""
    state_bytes, meta = read(path)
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
