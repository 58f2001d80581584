"""The toolbox: what the differentiable world answers beyond RL.

Sensitivity Jacobians (`sensitivity`), trajectory optimisation and MPC (`trajopt`), LQR
(`control`), system identification (`sysid`) and gradient diagnostics (`diagnostics`).
Importing it loads optax.
"""

from rlcart.toolbox import diagnostics, sysid
from rlcart.toolbox.control import LQR, linearize, lqr, solve_dare
from rlcart.toolbox.diagnostics import gradient_diagnostics
from rlcart.toolbox.sensitivity import Sensitivity, rollout, rollout_sensitivity, step_sensitivity
from rlcart.toolbox.sysid import excitation_data, fit, simulate
from rlcart.toolbox.trajopt import MPC, article_cost, optimize_forces, plan_cost, quadratic_cost

__all__ = [
    "LQR",
    "MPC",
    "Sensitivity",
    "article_cost",
    "diagnostics",
    "excitation_data",
    "fit",
    "gradient_diagnostics",
    "linearize",
    "lqr",
    "optimize_forces",
    "plan_cost",
    "quadratic_cost",
    "rollout",
    "rollout_sensitivity",
    "simulate",
    "solve_dare",
    "step_sensitivity",
    "sysid",
]
