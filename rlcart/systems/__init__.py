"""Mechanical systems: what an env steps (`rlcart.env.Task.system`).

A `System` names a system's parameters (a pytree whose float fields are differentiable
leaves and whose integrator, substeps and episode length are static), the env state that
carries its physical state and the episode clock, and its step. Env, VecEnv, the tasks and
the training driver reach the physics only through it, so a new system is one more module
and a `System`.

Each system is one module with the same shape: its parameters class, its physical state,
its env state (the physical state's fields and `time`), its `step`, its `SYSTEM`, and its
tasks, registered when the module is imported:

- `rlcart.systems.cartpole`: Gymnasium's analytic cart-pole (`CartPoleParams`); the tasks
  balance, swingup, cartpole_v1 and inverted_pendulum_v5.
- `rlcart.systems.double_pendulum`: two poles on a cart, the model of MuJoCo's
  InvertedDoublePendulum-v5 (`DoublePendulumParams`); the tasks
  inverted_double_pendulum_v5 and double_swingup.

Both integrate with `rlcart.systems.integrators` (Euler, semi-implicit Euler, RK4), and both
MuJoCo models use `rlcart.systems.slider_limit`, MuJoCo's soft slider limit in closed form.
A system from another package has the same shape and registers its tasks through the
`rlcart.tasks` entry point (`rlcart.tasks`; docs/adding_a_system.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from typing import Any

import jax
import numpy as np

from rlcart.systems.integrators import INTEGRATORS

Params = Any  # a system's parameters: an instance of its `System.params_cls`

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
      vector: (env_state) -> [..., n] its coordinates and velocities (the state vector of
        the system's LQR and linearisation).
      from_vector: (x [..., n]) -> the physical state (`state_cls.from_physics` takes it).
      drawing_sizes: (params) -> what `rlcart.render` draws of the system's size, as a
        cart with up to two poles: {"pole_length", "pole2_length" (0: one pole),
        "force_max" (the force an arrow of full length stands for), "x_limit" (inf: no
        limit drawn)}, each (value, the name an error gives it); None: not drawable.
      drawing_pose: (state) -> (batch shape, {"x", "theta", "theta2"}): the cart's
        position and the poles' absolute angles, each (value, the name an error gives it).
    """

    name: str
    params_cls: type
    state_cls: type
    step: Callable[[Any, Any, Any], Any]
    size: Callable[[Any], Any]
    validate: Callable[[Any], Any]
    vector: Callable[[Any], Any]
    from_vector: Callable[[Any], Any]
    drawing_sizes: Callable[[Any], dict] | None = None
    drawing_pose: Callable[[Any], tuple[tuple, dict]] | None = None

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
        check_names(names, self.field_names, what or f"{self.params_cls.__name__} field")

    def make_params(self, base=None, **overrides):
        """`base` (default: the nominal constants) with keyword overrides, validated."""
        self.check_field_names(overrides)
        return self.validate((self.params_cls() if base is None else base).replace(**overrides))


def check_names(names, fields: Iterable[str], what: str) -> None:
    """Raise ValueError naming every name in `names` that is not in `fields`."""
    fields = tuple(fields)
    unknown = sorted(set(names) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown {what} {', '.join(repr(n) for n in unknown)}; "
            f"valid fields are: {', '.join(fields)}"
        )


def _concrete_floats(prefix: str, value) -> list[float] | None:
    """The value's elements as floats, or None when it is a tracer (inside jit)."""
    if isinstance(value, jax.core.Tracer):
        return None
    if isinstance(value, str | bytes | bool | list | tuple | dict):
        raise ValueError(
            f"{prefix}={value!r} is invalid; expected a number, or an array of one "
            "value per env (jnp.asarray([...]))"
        )
    try:
        return [float(v) for v in np.asarray(value, dtype=np.float64).ravel()]
    except (TypeError, ValueError) as err:
        raise ValueError(f"{prefix} must be a number, got {value!r}") from err


def check_values(params, *, positive=(), non_negative=(), optional=()):
    """Check a system's parameters on the host, raising ValueError that names the field:
    `integrator` one of INTEGRATORS, `substeps` and `max_steps` integers >= 1, every float
    field finite, those in `positive` > 0 and in `non_negative` >= 0; None is accepted for
    the fields in `optional` (an absent term) and refused for the others. Tracers (inside
    jit, grad or vmap) are skipped. Returns `params`."""
    cls = type(params).__name__
    if params.integrator not in INTEGRATORS:
        raise ValueError(
            f"{cls}.integrator={params.integrator!r} is unknown; "
            f"valid integrators are: {', '.join(INTEGRATORS)}"
        )
    for name in ("substeps", "max_steps"):
        value = getattr(params, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{cls}.{name}={value!r} is invalid; expected an integer >= 1")
    # As the programs will see them: in float32 (float64 with JAX's x64 mode on), where a
    # value such as 1e39 becomes inf and 1e-50 becomes 0.
    dtype = jax.dtypes.canonicalize_dtype(np.float64)
    for field in dataclasses.fields(params):
        name, value = field.name, getattr(params, field.name)
        if not field.metadata.get("pytree_node", True) or (value is None and name in optional):
            continue
        if value is None:
            raise ValueError(f"{cls}.{name}=None is invalid; expected a number")
        for given in _concrete_floats(f"{cls}.{name}", value) or ():
            if not math.isfinite(given):
                raise ValueError(f"{cls}.{name}={given!r} is not finite; expected a finite number")
            with np.errstate(over="ignore"):
                v = float(np.asarray(given, dtype))
            if not math.isfinite(v):
                raise ValueError(
                    f"{cls}.{name}={given!r} is not finite in {dtype.name}, the dtype the "
                    f"programs compute in; expected a magnitude below {np.finfo(dtype).max:.3g}"
                )
            if name in positive and v <= 0 < given:
                raise ValueError(
                    f"{cls}.{name}={given!r} is 0 in {dtype.name}, the dtype the programs "
                    f"compute in; expected a value of at least {np.finfo(dtype).tiny:.3g}"
                )
            if name in positive and v <= 0:
                raise ValueError(f"{cls}.{name}={given!r} is invalid; expected a value > 0")
            if name in non_negative and v < 0:
                raise ValueError(f"{cls}.{name}={given!r} is invalid; expected a value >= 0")
    return params
