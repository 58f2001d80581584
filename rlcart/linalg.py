"""LAPACK calls that cannot hang jaxlib's CPU backend.

jaxlib 0.10.0 to 0.11.0 split a batched LAPACK call (a QR, an SVD, ... over a leading batch
axis) into pieces on XLA's intra-op thread pool and block the pool thread that runs the call
until the pieces are done (`jax::ParallelBatchMap` in `jaxlib/cpu/lapack_kernels.cc`). When
every pool thread is such a waiter, no thread is left to run the pieces, and the process
waits for good with every XLA thread idle: on a 2-core machine, two devices each running
a batched QR at once are enough (`tests/repro/lapack_deadlock.py` reproduces it in a few
hundred calls; so did `train.py agent=shac env=balance num_seeds=3 devices=all`, whose
orthogonal initialisation is a QR vmapped over the seeds). jax's main branch turned the
parallel path off in open-source builds after 0.11.0 (docs/training.md), but Python 3.11's
newest jaxlib is 0.10.2.

`unbatched(fn)` makes `jax.vmap` of `fn` a loop of unbatched calls
(`jax.custom_batching.sequential_vmap`): a batch of one runs inline on its thread, with
nothing to wait for. rlcart routes the batched LAPACK calls of its programs through it (the
networks' orthogonal initialisation, the Jacobian norms of the gradient diagnostics). It
is for values, not gradients: `sequential_vmap` does not differentiate.
"""

from __future__ import annotations

from collections.abc import Callable

from jax import custom_batching


def unbatched(fn: Callable) -> Callable:
    """`fn`, whose vmap is a loop of unbatched calls (see the module docstring)."""
    return custom_batching.sequential_vmap(fn)
