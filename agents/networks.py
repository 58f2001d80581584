"""Shared flax (linen) networks and distrax action distributions."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from rlcart.linalg import unbatched


def orthogonal(scale: float):
    """flax's orthogonal initialiser, one matrix per call under vmap (a QR vmapped over
    seeds can hang jaxlib's CPU backend: rlcart.linalg)."""
    init = nn.initializers.orthogonal(scale)

    def unbatched_init(key, shape, dtype=jnp.float32):
        return unbatched(lambda k: init(k, shape, dtype))(key)

    return unbatched_init


def default_float():
    """float32, or float64 in JAX's x64 mode (config.x64): the parameters' dtype, which flax
    would otherwise keep at float32 whatever the mode."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


class MLP(nn.Module):
    """A tanh MLP with orthogonal initialisation: [..., in] -> [..., out]; with
    `layer_norm`, each hidden layer's output is normalised before its activation."""

    hidden: Sequence[int]
    out: int
    out_scale: float = 1.0
    activation: str = "tanh"
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act, dtype = getattr(nn, self.activation), default_float()
        for width in self.hidden:
            x = nn.Dense(width, kernel_init=orthogonal(np.sqrt(2)), param_dtype=dtype)(x)
            x = act(nn.LayerNorm(param_dtype=dtype)(x) if self.layer_norm else x)
        return nn.Dense(self.out, kernel_init=orthogonal(self.out_scale), param_dtype=dtype)(x)


class ActorCritic(nn.Module):
    """Separate policy and value MLPs. Returns (policy output [..., A], value [...]).

    The policy output is logits for `num_actions > 0`, else the mean of a Gaussian over the
    pre-squash action (one dimension); its log-std is a learned parameter.
    """

    hidden: Sequence[int]
    num_actions: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        width = max(self.num_actions, 1)
        out = MLP(self.hidden, width, out_scale=0.01, name="policy")(obs)
        value = MLP(self.hidden, 1, out_scale=1.0, name="value")(obs)[..., 0]
        log_std = self.param("log_std", nn.initializers.zeros, (width,))
        return out, value, log_std


def action_distribution(out: jax.Array, log_std: jax.Array, num_actions: int):
    """The policy's distrax distribution: Categorical over `num_actions`, or for a
    continuous action a diagonal Normal over the pre-squash value u, whose tanh is the env
    action in [-1, 1]. PPO keeps u: the tanh's Jacobian depends on u alone, so it
    cancels in the probability ratio, and the Normal's entropy is analytic. Batch shape
    [...]; continuous events have shape [1]."""
    # Imported here, not at the top: distrax (TensorFlow Probability's JAX substrate) takes
    # about a second to import, and only agents with a stochastic policy need it.
    import distrax

    if num_actions > 0:
        return distrax.Categorical(logits=out)
    return distrax.MultivariateNormalDiag(out, jnp.exp(log_std) * jnp.ones_like(out))
