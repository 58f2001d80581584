"""Checkpoints of the whole agent state (flax msgpack serialization, never pickle).

PRNG key arrays are stored as their raw key data and re-wrapped on restore, so a resumed
run continues with exactly the random stream it would have had.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax
import numpy as np
from flax import serialization
from jax.experimental import multihost_utils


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


def save(directory: Path, index: int, state, meta: dict, write: bool = True) -> Path:
    """Write checkpoint `index` atomically (temporary file, then rename); keep the last 3.
    With several processes, all call this and the one with `write` writes."""
    host = _on_host(_to_raw(state))
    path = directory / f"ckpt_{index:06d}.msgpack"
    if not write:
        return path
    directory.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(serialization.to_bytes(host))
    os.replace(tmp, path)
    meta_path = path.with_suffix(".json")
    meta_path.write_text(json.dumps(meta, indent=2))
    for old in sorted(directory.glob("ckpt_*.msgpack"))[:-3]:
        old.unlink()
        old.with_suffix(".json").unlink(missing_ok=True)
    return path


def latest(directory: Path) -> Path | None:
    """The newest checkpoint in `directory`, or None."""
    found = sorted(directory.glob("ckpt_*.msgpack")) if directory.is_dir() else []
    return found[-1] if found else None


def restore(path: Path, template):
    """(state shaped like `template`, meta) from checkpoint `path`."""
    raw = serialization.from_bytes(jax.device_get(_to_raw(template)), path.read_bytes())

    def rewrap(t, r):
        if _is_key(t):
            return jax.random.wrap_key_data(np.asarray(r), impl=jax.random.key_impl(t))
        return np.asarray(r, dtype=t.dtype) if hasattr(t, "dtype") else r

    state = jax.tree.map(rewrap, template, raw)
    meta = json.loads(path.with_suffix(".json").read_text())
    return state, meta
