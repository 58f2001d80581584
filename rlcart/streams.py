"""Per-env start streams: a cheap counter-based PRNG, registered as a JAX PRNG impl.

`VecEnv` draws env i's k-th start from `fold_in(key_i, k)`. With JAX's default threefry
(three 20-round Threefry blocks a start) drawing starts costs more than the steps of
short episodes (docs/throughput.md). This impl
evaluates each 32-bit word as two rounds of Wellons' "lowbias32" integer hash (two
multiplies and three xor-shifts, a bijection of uint32) over the key's two words and a
counter: a handful of vectorised integer operations per word, fused into the step.

It is for start states, not for cryptography or for the agents' randomness (those keep
threefry). Because every word is a pure function of (key, counter), `vmap` equals a loop:
a start depends only on its env's key and its episode number, never on the batch around
it or the device count. `tests/test_env.py` checks the starts' uniformity and independence
(across envs, episodes and the four coordinates).

    key = jax.random.wrap_key_data(words_u32x2, impl=rlcart.streams.COUNTER)
    jax.random.uniform(jax.random.fold_in(key, k), (4,))   # as with any JAX key
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend import random as jex_random

_U32 = jnp.uint32
_GOLDEN = 0x9E3779B9  # 2^32 / phi: spreads consecutive counters
_C1, _C2, _C3 = 0x85EBCA6B, 0xC2B2AE35, 0x27D4EB2F  # odd constants (murmur3 / xxhash)


def _mix(x: jax.Array) -> jax.Array:
    """lowbias32: a bijection of uint32 with low avalanche bias."""
    x = x ^ (x >> 16)
    x = x * _U32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * _U32(0x846CA68B)
    return x ^ (x >> 16)


def _words(key: jax.Array, counter: jax.Array) -> jax.Array:
    """One uint32 word per counter value, from both words of `key` [2]: two rounds."""
    c = counter.astype(_U32)
    return _mix(key[0] ^ _mix(key[1] + c * _U32(_GOLDEN) + _U32(_C1)))


def _seed(seed: jax.Array) -> jax.Array:
    s = jnp.asarray(seed).astype(_U32)
    return jnp.stack([_mix(s ^ _U32(_C1)), _mix(_mix(s) + _U32(_C3))])


def _fold_in(key: jax.Array, data: jax.Array) -> jax.Array:
    d = jnp.asarray(data).astype(_U32)
    a = _words(key, d)
    return jnp.stack([a, _mix(a + key[1] + _U32(_C2))])


def _random_bits(key: jax.Array, bit_width: int, shape: tuple[int, ...]) -> jax.Array:
    if bit_width not in (8, 16, 32, 64):
        raise ValueError(f"bit_width={bit_width} is not supported; expected 8, 16, 32 or 64")
    n = math.prod(shape)
    if bit_width == 64:  # float64 draws (jax_enable_x64): two words per value
        hi, lo = (_words(key, 2 * jnp.arange(n, dtype=_U32) + j) for j in (0, 1))
        bits = (hi.astype(jnp.uint64) << 32) | lo.astype(jnp.uint64)
        return bits.reshape(shape)
    bits = _words(key, jnp.arange(n, dtype=_U32)).reshape(shape)
    return bits if bit_width == 32 else bits.astype(np.dtype(f"uint{bit_width}"))


def _split(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    n = math.prod(shape)
    keys = jax.vmap(lambda i: _fold_in(key, i + _U32(_C1)))(jnp.arange(n, dtype=_U32))
    return keys.reshape(*shape, 2)


COUNTER = jex_random.define_prng_impl(
    key_shape=(2,),
    seed=_seed,
    split=_split,
    random_bits=_random_bits,
    fold_in=_fold_in,
    name="rlcart_counter",
    tag="rlc",
)
