"""The agent plug-in API: an agent is a small bundle of pure functions, built by a factory
from its typed config and registered by name.

    @register_agent("my_agent", MyConfig)
    def make_my_agent(config: MyConfig, env: rlcart.VecEnv, env_params, num_updates) -> Agent:
        ...

Third-party packages register theirs by importing a module that uses the decorator, or
through the entry-point group `rlcart.agents` (each entry point names such a module or a
factory decorated in it); `get_agent` loads the group on first miss. The training driver
only ever calls an `Agent`'s functions; it never looks at the agent's name.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable, Mapping
from importlib.metadata import entry_points
from typing import Any

import jax

ENTRY_POINT_GROUP = "rlcart.agents"


@dataclasses.dataclass(frozen=True)
class Agent:
    """What the driver needs from an agent; every function is pure and jittable.

    Attributes:
      init: key -> agent state (a pytree: parameters, optimiser and env state, ...).
      update: state -> (state, metrics): one training step (rollout, gradient, update);
        metrics is a flat dict of scalar arrays.
      act: (policy_params, obs [N, obs_size], key, deterministic) -> actions [N, ...] for
        `VecEnv.step`.
      policy_params: state -> the parameters `act` takes (what evaluation and checkpoints
        of a policy need).
      steps_per_update: env steps one `update` consumes (num_envs * horizon).
    """

    init: Callable[[jax.Array], Any]
    update: Callable[[Any], tuple[Any, dict[str, jax.Array]]]
    act: Callable[[Any, jax.Array, jax.Array, bool], jax.Array]
    policy_params: Callable[[Any], Any]
    steps_per_update: int


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    name: str
    config_cls: type
    factory: Callable[..., Agent]


_AGENTS: dict[str, AgentSpec] = {}
_entry_points_loaded = False


def register_agent(name: str, config_cls: type, *, overwrite: bool = False):
    """Decorator registering `factory(config, venv, env_params, num_updates) -> Agent` under
    `name`; `num_updates` is how many times the driver will call `update` (for schedules)."""

    def decorate(factory):
        if name in _AGENTS and not overwrite and _AGENTS[name].factory is not factory:
            raise ValueError(f"agent {name!r} is already registered")
        _AGENTS[name] = AgentSpec(name, config_cls, factory)
        return factory

    return decorate


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        ep.load()  # importing the module runs its @register_agent


def registered_agents() -> tuple[str, ...]:
    """Names of all registered agents (built-in, imported and entry points), sorted."""
    import agents.apg  # noqa: F401  (built-ins register on import)
    import agents.ppo  # noqa: F401

    _load_entry_points()
    return tuple(sorted(_AGENTS))


def get_agent(name: str) -> AgentSpec:
    """The registered agent `name`; ValueError listing the valid names otherwise."""
    names = registered_agents()
    if name not in _AGENTS:
        raise ValueError(f"unknown agent {name!r}; registered agents are: {', '.join(names)}")
    return _AGENTS[name]


# --- typed configs ----------------------------------------------------------------------


def config_from_dict(cls: type, values: Mapping[str, Any], where: str):
    """`cls(**values)` for a dataclass config, with the values cast to the field types and
    a ValueError that names `where.key`, the value and what is accepted otherwise."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown key {where}.{unknown[0]}; valid keys are: {', '.join(sorted(fields))}"
        )
    hints = typing.get_type_hints(cls)
    cast = {k: _cast(hints[k], v, f"{where}.{k}") for k, v in values.items()}
    config = cls(**cast)
    if hasattr(config, "validate"):
        config.validate(where)
    return config


def _cast(hint, value, key):
    origin = typing.get_origin(hint)
    try:
        if hint is bool:
            if not isinstance(value, bool):
                raise TypeError
            return value
        if hint is int:
            if isinstance(value, bool) or float(value) != int(value):
                raise TypeError
            return int(value)
        if hint is float:
            value = float(value)
            if not math.isfinite(value):
                raise TypeError
            return value
        if origin is tuple:
            args = typing.get_args(hint)
            if isinstance(value, str | bytes):
                raise TypeError
            value = tuple(value)
            if len(args) == 2 and args[1] is Ellipsis:  # tuple[X, ...]
                return tuple(_cast(args[0], v, key) for v in value)
            if len(args) != len(value):
                raise TypeError
            return tuple(_cast(a, v, key) for a, v in zip(args, value, strict=True))
        if hint is str:
            if not isinstance(value, str):
                raise TypeError
        return value
    except (TypeError, ValueError):
        name = getattr(hint, "__name__", str(hint))
        raise ValueError(f"{key}={value!r} is invalid; expected a finite {name}") from None


def require(condition: bool, key: str, value, accepted: str) -> None:
    """Raise ValueError('key=value is invalid; expected accepted') unless `condition`."""
    if not condition:
        raise ValueError(f"{key}={value!r} is invalid; expected {accepted}")
