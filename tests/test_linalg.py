"""No batched LAPACK call in rlcart's programs (rlcart.linalg): jaxlib 0.10's CPU backend can
deadlock when batched LAPACK calls run at once (tests/repro/lapack_deadlock.py). Checked on
the compiled programs, where the calls are: every LAPACK custom call takes one matrix."""

import re

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import seeding
from test_training import _cfg

from agents.networks import MLP
from agents.training.config import parse_config
from agents.training.trainer import Trainer
from rlcart.linalg import unbatched


def _lapack_ranks(hlo: str) -> set[int]:
    """The rank of each LAPACK custom call's first operand in an optimised HLO module."""
    ranks = set()
    for line in hlo.splitlines():
        if 'custom_call_target="lapack_' in line:
            shape = re.search(r"operand_layout_constraints=\{\w+\[([\d,]*)\]", line)
            ranks.add(len(shape.group(1).split(",")))
    return ranks


def test_unbatched_equals_the_batched_call():
    m = jax.random.normal(seeding.key(0), (5, 4, 4))
    norm = unbatched(lambda a: jnp.linalg.norm(a, ord=2))
    np.testing.assert_allclose(jax.vmap(norm)(m), jnp.linalg.norm(m, ord=2, axis=(1, 2)))
    ours = jax.jit(jax.vmap(norm)).lower(m).compile().as_text()
    batched = jax.jit(lambda m: jnp.linalg.norm(m, ord=2, axis=(1, 2))).lower(m).compile()
    assert _lapack_ranks(ours) == {2}  # one [4, 4] matrix per SVD
    assert _lapack_ranks(batched.as_text()) == {3}  # the batched call it avoids


class _FlaxOrthogonal(nn.Module):
    """MLP((8,), 1) written with flax's orthogonal initialiser itself."""

    @nn.compact
    def __call__(self, x):
        x = nn.tanh(nn.Dense(8, kernel_init=nn.initializers.orthogonal(np.sqrt(2)))(x))
        return nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))(x)


def test_init_programs_factorise_one_matrix_at_a_time():
    """Three seeds vmapped: every agent's initial QRs are unbatched, and the weights are
    exactly flax's initialiser's."""
    for agent, env in (("apg", "balance"), ("ppo", "cartpole_v1"), ("shac", "balance")):
        overrides = (f"agent={agent}", f"env={env}", "num_envs=8", "num_seeds=3")
        trainer = Trainer(*parse_config(_cfg(*overrides)))
        hlo = trainer.init_fn().lower(trainer.data, trainer.seed_keys()).compile().as_text()
        assert _lapack_ranks(hlo) == {2}, (agent, _lapack_ranks(hlo))
    keys = jax.random.split(seeding.key(1), 3)
    x = jnp.zeros((1, 4))
    ours = jax.vmap(lambda k: MLP((8,), 1).init(k, x))(keys)
    theirs = jax.vmap(lambda k: _FlaxOrthogonal().init(k, x))(keys)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(theirs), strict=True):
        np.testing.assert_array_equal(a, b)
