"""The agent plug-in API: an agent is a small bundle of pure functions, built by a factory
from its typed config and registered by name.

    @register_agent("my_agent", MyConfig)
    def make_my_agent(config: MyConfig, venv: rlcart.VecEnv, env_params, total_steps) -> Agent:
        ...

The built-in algorithms register themselves when the `agents` package is imported (one
module each in `agents/algorithms/`). Third-party packages register theirs by importing a
module that uses the decorator, or through the entry-point group `rlcart.agents` (each
entry point names such a module), loaded once by the first `get_agent` or
`registered_agents`. The trainer (agents.training.trainer) only ever calls an `Agent`'s
functions; it never looks at the agent's name.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any

import jax

from agents.hparams import register_pytree

ENTRY_POINT_GROUP = "rlcart.agents"


@dataclasses.dataclass(frozen=True)
class Agent:
    """What the trainer needs from an agent; every function is pure and jittable.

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
    """Decorator registering `factory(config, venv, env_params, total_steps) -> Agent` under
    `name`; `total_steps` is the run's env-step budget (for schedules: the trainer calls
    `update` ceil(total_steps / steps_per_update) times). `config_cls` becomes a pytree
    (agents.hparams.register_pytree): inside the programs the factory gets the config with
    its data fields as traced values."""

    def decorate(factory):
        if name in _AGENTS and not overwrite and _AGENTS[name].factory is not factory:
            raise ValueError(f"agent {name!r} is already registered; pass overwrite=True")
        _AGENTS[name] = AgentSpec(name, register_pytree(config_cls), factory)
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
    _load_entry_points()
    return tuple(sorted(_AGENTS))


def get_agent(name: str) -> AgentSpec:
    """The registered agent `name`; ValueError listing the valid names otherwise."""
    names = registered_agents()
    if name not in _AGENTS:
        raise ValueError(f"unknown agent {name!r}; registered agents are: {', '.join(names)}")
    return _AGENTS[name]
