"""gymnax-style spaces, so that code written against gymnax's interface runs on rlcart's
envs unchanged (PureJaxRL, rejax, Stoix): `env.action_space(params)` and
`env.observation_space(params)` return these, without gymnax as a dependency.

They follow `gymnax.environments.spaces`: `Discrete(n)` has `.n`, `.shape == ()`,
`.dtype`; `Box(low, high, shape, dtype)` has `.low`, `.high`, `.shape`, `.dtype`; both
have `.sample(key)` (jittable) and `.contains(x)` (a traced bool). Where gymnax is
installed, `action_space` and `observation_space` return gymnax's own classes instead, so
that gymnax-based code that checks `isinstance(space, gymnax...spaces.Box)` (PureJaxRL's
wrappers do) runs unchanged; gymnax is imported only then, never by `import rlcart`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class Discrete:
    """The integers 0..n-1."""

    n: int
    shape: tuple[int, ...] = ()
    dtype: Any = jnp.int32

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.randint(key, self.shape, 0, self.n).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        return jnp.logical_and(x >= 0, x < self.n) & (jnp.floor(x) == x)


@dataclasses.dataclass(frozen=True)
class Box:
    """Arrays of `shape` with low <= x <= high elementwise (bounds may be inf)."""

    low: Any
    high: Any
    shape: tuple[int, ...]
    dtype: Any = jnp.float32

    def sample(self, key: jax.Array) -> jax.Array:
        # A uniform draw over an unbounded side means nothing (gymnax's would be inf or
        # NaN): an infinite bound is sampled as +-1e6.
        low = jnp.where(jnp.isfinite(self.low), self.low, -1e6)
        high = jnp.where(jnp.isfinite(self.high), self.high, 1e6)
        return jax.random.uniform(key, self.shape, self.dtype, low, high)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        return jnp.all(x >= self.low) & jnp.all(x <= self.high)


def observation_high(task, params) -> np.ndarray:
    """[obs_size] float32 symmetric bound of a task's observation: `task.obs_high(params)`,
    inf where the task sets none (every component when `obs_high` is None)."""
    bound = task.obs_high
    return np.array(bound(params) if bound else [np.inf] * task.obs_size, np.float32)


def _classes():
    """(Discrete, Box): gymnax's where it is installed, else this module's."""
    try:
        from gymnax.environments import spaces as gymnax_spaces
    except ImportError:
        return Discrete, Box
    return gymnax_spaces.Discrete, gymnax_spaces.Box


def observation_space(task, params):
    """Box [obs_size] float32 bounded by `observation_high`."""
    high = observation_high(task, params)
    return _classes()[1](-high, high, high.shape, jnp.float32)


def action_space(task):
    """Discrete(num_actions) for a discrete task, else Box(-1, 1, (1,))."""
    discrete, box = _classes()
    if task.num_actions > 0:
        return discrete(task.num_actions)
    return box(-1.0, 1.0, (1,), jnp.float32)
