"""Domain randomisation: a batch of physics parameters drawn from per-field ranges."""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp

from rlcart.systems import Params, system_of


def _check_ranges(params, ranges: Mapping[str, tuple[float, float]]) -> None:
    system = system_of(params)
    system.check_field_names(ranges, "randomized field")
    for name, bounds in ranges.items():
        if name in system.static_fields:
            raise ValueError(
                f"randomize: {name!r} is static (it fixes the computation's shape) and cannot "
                "be randomized; randomize a float field instead"
            )
        try:
            low, high = (float(b) for b in bounds)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"randomize: range for {name!r} is {bounds!r}; expected a pair (low, high)"
            ) from err
        if not low <= high:
            raise ValueError(f"randomize: range for {name!r} is [{low}, {high}]; need low <= high")
        for value in (low, high):  # the same checks as a single value of this field
            system.validate(params.replace(**{name: value}))


def randomize(
    key: jax.Array,
    params: Params,
    ranges: Mapping[str, tuple[float, float]],
    num_envs: int,
) -> Params:
    """`params` (any system's parameters) with each field in `ranges`
    drawn per env from U(low, high).

    Returns parameters in which every leaf has shape [num_envs]: the fields in `ranges`
    drawn, the others repeated. Quantities derived from the parameters (total mass, the
    rod's inertia when `pole_inertia` is None) are computed in the step, so they always
    follow. Use with `VecEnv` or `jax.vmap(env.step, in_axes=(0, 0, 0, 0))`.
    """
    if not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"randomize: num_envs={num_envs!r} is invalid; expected an integer >= 1")
    _check_ranges(params, ranges)
    keys = jax.random.split(key, max(len(ranges), 1))
    drawn = {
        name: jax.random.uniform(k, (num_envs,), minval=low, maxval=high)
        for k, (name, (low, high)) in zip(keys, sorted(ranges.items()), strict=False)
    }
    batch = jax.tree.map(lambda leaf: jnp.broadcast_to(jnp.asarray(leaf), (num_envs,)), params)
    return batch.replace(**drawn)
