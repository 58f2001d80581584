"""rlcart: a massively parallel, differentiable cart-pole world in JAX."""

from rlcart.control import LQR, linearize, lqr, solve_dare
from rlcart.env import Env, EnvState, Task
from rlcart.math import sincos
from rlcart.params import FIELD_NAMES, INTEGRATORS, EnvParams, make_params, validate
from rlcart.physics import CartPoleState, accelerations, energy, physics_step, state_vector
from rlcart.randomize import randomize
from rlcart.sensitivity import Sensitivity, rollout, rollout_sensitivity, step_sensitivity
from rlcart.tasks import get_task, make, register, registered
from rlcart.trajopt import MPC, optimize_forces, quadratic_cost, seed_cost
from rlcart.vec import VecEnv, VecState, make_vec, use_cpu_cores

__all__ = [
    "MPC",
    "Sensitivity",
    "optimize_forces",
    "quadratic_cost",
    "rollout",
    "rollout_sensitivity",
    "seed_cost",
    "step_sensitivity",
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
    "state_vector",
    "use_cpu_cores",
    "validate",
]

from rlcart.gym_adapter import register_gymnasium_envs  # noqa: E402

register_gymnasium_envs()  # gymnasium.make("rlcart/CartPole-v1"), "rlcart/Balance-v0", ...
