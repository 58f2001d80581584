"""rlcart: a massively parallel, differentiable cart-pole world in JAX."""

from rlcart.control import LQR, linearize, lqr, solve_dare
from rlcart.env import Env, EnvState, Task
from rlcart.math import sincos
from rlcart.params import FIELD_NAMES, INTEGRATORS, EnvParams, make_params, validate
from rlcart.physics import CartPoleState, accelerations, energy, physics_step
from rlcart.randomize import randomize
from rlcart.tasks import get_task, make, register, registered
from rlcart.vec import VecEnv, VecState, make_vec, use_cpu_cores

__all__ = [
    "LQR",
    "linearize",
    "lqr",
    "solve_dare",
    "FIELD_NAMES",
    "INTEGRATORS",
    "CartPoleState",
    "Env",
    "EnvParams",
    "EnvState",
    "Task",
    "VecEnv",
    "VecState",
    "accelerations",
    "energy",
    "get_task",
    "make",
    "make_params",
    "make_vec",
    "physics_step",
    "randomize",
    "register",
    "registered",
    "sincos",
    "use_cpu_cores",
    "validate",
]
