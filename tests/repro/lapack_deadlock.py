"""A minimal reproduction, for jaxlib's issue tracker, of the CPU deadlock that
`rlcart/linalg.py` works around: two batched QR factorisations running at once can leave
every thread of XLA's intra-op pool waiting.

Each LAPACK FFI kernel (here `lapack_sgeqrf_ffi`, under `jax.nn.initializers.orthogonal`)
runs on a pool thread, splits its batch of matrices over the same pool
(`jax::ParallelBatchMap`) and blocks in `absl::BlockingCounter::Wait` until the pieces are
done; when every pool thread is such a waiter, no thread runs the pieces. With jaxlib
0.10.2 on a 2-core machine it hangs within a few hundred iterations (`gdb -p PID -batch -ex
'thread apply all bt'` shows both `tf_XLAEigen` threads in `BlockingCounter::Wait` under
`ParallelBatchMap`); with `--rlcart` (each QR through `rlcart.linalg.unbatched`) it runs to
the end. docs/training.md has the runs and jax's fix.

    XLA_FLAGS=--xla_force_host_platform_device_count=2 \
        python tests/repro/lapack_deadlock.py [N] [--rlcart]

Prints one line per 200 iterations; a hang stops the lines (kill it, or use `timeout`).
"""

import sys
import time

import jax

init = jax.nn.initializers.orthogonal()
qr_one = lambda key: init(key, (64, 64))  # noqa: E731
if "--rlcart" in sys.argv:
    from rlcart.linalg import unbatched

    qr_one = unbatched(qr_one)
qr = jax.jit(jax.vmap(qr_one))  # one batched QR per call
devices = jax.devices()
iterations = int(next((a for a in sys.argv[1:] if a.isdigit()), 2000))
print(jax.__version__, devices, flush=True)
for i in range(iterations):
    keys = jax.random.split(jax.random.key(i), 3)
    # The same program on every device at once: each device's QR on a pool thread.
    outs = [qr(jax.device_put(keys, d)) for d in devices]
    t0 = time.time()
    jax.block_until_ready(outs)
    if i % 200 == 0:
        print(i, f"{time.time() - t0:.4f} s", flush=True)
print(f"{iterations} iterations, no deadlock")
