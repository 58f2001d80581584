"""rlcart: a massively parallel, differentiable cart-pole world in JAX.

`import rlcart` loads the core (the systems and their tasks, the functional and batched envs,
domain randomisation, closed-loop rollouts): the cart-pole's names (`CartPoleParams`,
`CartPoleState`, `physics_step`, ...) are `rlcart.systems.cartpole`'s, the double
pendulum's are in `rlcart.systems.double_pendulum`. The toolbox (`rlcart.toolbox`: sensitivity,
trajectory optimisation and MPC, LQR, system identification, gradient diagnostics) and the
adapters (`rlcart.adapters`: Gymnasium, rendering) need optax, gymnasium or PIL; their names
below resolve on first use, so `rlcart.lqr`, `rlcart.sysid.fit` and
`rlcart.render.render` work without importing anything by hand.

Every task's Gymnasium id (`Task.gym_id`: `rlcart/CartPole-v1`, `rlcart/Balance-v0`, ...) is
registered by `import rlcart.adapters.gym`, and by `import rlcart` when gymnasium is already
imported (so `gymnasium.make("rlcart:rlcart/CartPole-v1")` works too).
"""

import importlib
import sys
import warnings

from rlcart import native
from rlcart.closed_loop import Trajectory, policy_rollout
from rlcart.env import Env, Task
from rlcart.math import sincos
from rlcart.randomize import randomize
from rlcart.systems import System
from rlcart.systems.cartpole import (
    FIELD_NAMES,
    STATIC_FIELDS,
    CartPoleEnvState,
    CartPoleParams,
    CartPoleState,
    accelerations,
    energy,
    state_vector,
    validate,
)
from rlcart.systems.cartpole import SYSTEM as CARTPOLE
from rlcart.systems.cartpole import step as physics_step
from rlcart.systems.double_pendulum import SYSTEM as DOUBLE_PENDULUM
from rlcart.systems.double_pendulum import DoublePendulumParams
from rlcart.systems.integrators import INTEGRATORS
from rlcart.tasks import get_task, make, register, registered
from rlcart.vec import VecEnv, VecState, make_vec, use_cpu_cores

make_params = CARTPOLE.make_params

# Names of earlier releases: still importable, with a warning naming today's.
_RENAMED = {"EnvParams": "CartPoleParams", "EnvState": "CartPoleEnvState"}

# Toolbox and adapter names, resolved on first use: name -> the module that defines it.
_LAZY_NAMES = {
    "LQR": "rlcart.toolbox.control",
    "linearize": "rlcart.toolbox.control",
    "lqr": "rlcart.toolbox.control",
    "solve_dare": "rlcart.toolbox.control",
    "MPC": "rlcart.toolbox.trajopt",
    "article_cost": "rlcart.toolbox.trajopt",
    "optimize_forces": "rlcart.toolbox.trajopt",
    "quadratic_cost": "rlcart.toolbox.trajopt",
    "ilqr": "rlcart.toolbox.trajopt",
    "Plan": "rlcart.toolbox.trajopt",
    "track_plan": "rlcart.toolbox.trajopt",
    "vector_step": "rlcart.toolbox.trajopt",
    "Sensitivity": "rlcart.toolbox.sensitivity",
    "rollout": "rlcart.toolbox.sensitivity",
    "rollout_sensitivity": "rlcart.toolbox.sensitivity",
    "step_sensitivity": "rlcart.toolbox.sensitivity",
}
# Submodules reachable as attributes: name -> the module.
_LAZY_MODULES = {
    "toolbox": "rlcart.toolbox",
    "adapters": "rlcart.adapters",
    "diagnostics": "rlcart.toolbox.diagnostics",
    "sysid": "rlcart.toolbox.sysid",
    "render": "rlcart.adapters.render",
}

__all__ = [
    "CARTPOLE",
    "DOUBLE_PENDULUM",
    "FIELD_NAMES",
    "INTEGRATORS",
    "STATIC_FIELDS",
    "CartPoleEnvState",
    "CartPoleParams",
    "CartPoleState",
    "DoublePendulumParams",
    "Env",
    "System",
    "Task",
    "Trajectory",
    "VecEnv",
    "VecState",
    "accelerations",
    "energy",
    "get_task",
    "make",
    "make_params",
    "make_vec",
    "physics_step",
    "policy_rollout",
    "randomize",
    "register",
    "registered",
    "sincos",
    "state_vector",
    "use_cpu_cores",
    "validate",
    *_LAZY_NAMES,
    *_LAZY_MODULES,
]


def __getattr__(name: str):
    """A toolbox or adapter name, imported on first use (PEP 562); a renamed name, with a
    DeprecationWarning."""
    if name in _RENAMED:
        warnings.warn(
            f"rlcart.{name} is now rlcart.{_RENAMED[name]}", DeprecationWarning, stacklevel=2
        )
        return globals()[_RENAMED[name]]
    if name in _LAZY_MODULES:
        value = importlib.import_module(_LAZY_MODULES[name])
    elif name in _LAZY_NAMES:
        value = getattr(importlib.import_module(_LAZY_NAMES[name]), name)
    else:
        raise AttributeError(f"module 'rlcart' has no attribute {name!r}")
    globals()[name] = value  # later look-ups find it without calling this
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


# The native step's one-time build, if `make setup` has not done it on this machine: at the
# first import, not inside the first training run (rlcart.native.prebuild).
native.prebuild()

# Register the Gymnasium ids where gymnasium is already loaded (cheap then), so that
# `import gymnasium; import rlcart` and gymnasium.make("rlcart:rlcart/CartPole-v1") work.
if "gymnasium" in sys.modules:
    importlib.import_module("rlcart.adapters.gym")
