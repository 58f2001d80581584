"""What a run of the suite may vary: every random seed and key it uses, shifted by
`RLCART_TEST_SEED=k` (default 0), and the XLA flags its subprocesses inherit.

A test written as `key(3)`, `rng(3)` or `seed(3)` (or `train.py seed=...` with `seed(0)`)
gets seed 3 + 1000 k, so `RLCART_TEST_SEED=1 make test` runs the whole suite on seeds no
one tuned it on. Tests that assert an outcome of learning or optimisation must pass for any
k; values that do not depend on the seed (a checksum of two runs with the same seed, a
step equal to Gymnasium's from the same start) are compared as before.
"""

from __future__ import annotations

import os

import jax
import numpy as np


def _shift() -> int:
    raw = os.environ.get("RLCART_TEST_SEED", "0")
    if not raw.isdigit():
        raise ValueError(f"RLCART_TEST_SEED={raw!r} is invalid; expected an integer >= 0")
    return int(raw)


SHIFT = _shift()
STRIDE = 1000  # seed k's seeds never meet seed k + 1's (no test uses 1000 seeds)


def seed(n: int = 0) -> int:
    """The suite's seed number n, shifted."""
    return n + STRIDE * SHIFT


def key(n: int = 0) -> jax.Array:
    """jax.random.key(seed(n))."""
    return jax.random.key(seed(n))


def rng(n: int = 0) -> np.random.Generator:
    """np.random.default_rng(seed(n))."""
    return np.random.default_rng(seed(n))


def seed_arg(n: int = 0) -> str:
    """The train.py override `seed=<seed(n)>`."""
    return f"seed={seed(n)}"


# The first line of a `python -c` script the suite runs: the same seeds there (the shift
# comes from the same environment variable, which the subprocess inherits).
PRELUDE = (
    f"import sys; sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r}); "
    "import seeding\n"
)


def xla_flags(*flags: str) -> str:
    """XLA_FLAGS for a subprocess: `flags` after the suite's own (so that a suite run with,
    say, --xla_cpu_max_isa=AVX2 runs its subprocesses with it too)."""
    return " ".join([os.environ.get("XLA_FLAGS", ""), *flags]).strip()
