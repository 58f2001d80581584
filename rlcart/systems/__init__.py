"""Mechanical systems: what an env steps (`rlcart.env.Task.system`).

A `System` names a system's parameters (a pytree whose float fields are differentiable
leaves and whose integrator, substeps and episode length are static), the env state that
carries its physical state and the episode clock, and its step. Env, VecEnv, the tasks and
the training driver reach the physics only through it, so a new system is one more module
and a `System`.

- The cart-pole (`rlcart.env.CARTPOLE`): `rlcart.params.EnvParams`, `rlcart.physics`,
  `rlcart.env.EnvState`.
- `rlcart.systems.double_pendulum`: two poles on a cart, the model of MuJoCo's
  InvertedDoublePendulum-v5 (Gymnasium), with Euler, semi-implicit Euler and RK4
  (`rlcart.systems.integrators`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

_BY_PARAMS: dict[type, System] = {}


def system_of(params) -> System:
    """The system whose parameters `params` are; ValueError for anything else."""
    system = _BY_PARAMS.get(type(params))
    if system is None:
        known = ", ".join(cls.__name__ for cls in _BY_PARAMS)
        raise ValueError(f"params is {type(params).__name__}; expected one of: {known}")
    return system


@dataclasses.dataclass(frozen=True)
class System:
    """What an env needs of a mechanical system. Every function is pure and per env.

    Attributes:
      name: e.g. "cartpole".
      params_cls: its parameters' class (a flax struct dataclass; defaults: the system's
        nominal constants; a static `max_steps` field is the episode length).
      state_cls: the env state's class: `state_cls.from_physics(physical, time=0)`, and
        `.physics()`, `.time`, `.replace(...)` on an instance; its fields are arrays.
      step: (params, env_state, force) -> the env state `params.dt` later under `force`
        newtons, its `time` unchanged.
      size: (env_state) -> the sum of the coordinates' and velocities' magnitudes, which
        says when an integration has diverged (`rlcart.env.DIVERGED_AT`).
      validate: (params) -> params, raising ValueError that names a bad field.
    """

    name: str
    params_cls: type
    state_cls: type
    step: Callable[[Any, Any, Any], Any]
    size: Callable[[Any], Any]
    validate: Callable[[Any], Any]

    def __post_init__(self):
        _BY_PARAMS[self.params_cls] = self

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self.params_cls))

    @property
    def static_fields(self) -> tuple[str, ...]:
        """The fields that fix the computation's shape (not leaves: never traced)."""
        return tuple(
            f.name
            for f in dataclasses.fields(self.params_cls)
            if not f.metadata.get("pytree_node", True)
        )

    def check_field_names(self, names, what: str | None = None) -> None:
        """Raise ValueError naming every name in `names` that is not a parameter."""
        unknown = sorted(set(names) - set(self.field_names))
        if unknown:
            what = what or f"{self.params_cls.__name__} field"
            raise ValueError(
                f"unknown {what} {', '.join(repr(n) for n in unknown)}; "
                f"valid fields are: {', '.join(self.field_names)}"
            )

    def make_params(self, base=None, **overrides):
        """`base` (default: the nominal constants) with keyword overrides, validated."""
        self.check_field_names(overrides)
        return self.validate((self.params_cls() if base is None else base).replace(**overrides))
