"""The toolbox: what the differentiable world answers beyond RL.

Sensitivity Jacobians (`sensitivity`), trajectory optimisation, iLQR and MPC (`trajopt`), LQR
(`control`), system identification (`sysid`) and gradient diagnostics (`diagnostics`).
Importing it loads optax.
"""

from rlcart.toolbox import diagnostics, sysid
from rlcart.toolbox.control import LQR, linearize, lqr, solve_dare
from rlcart.toolbox.diagnostics import gradient_diagnostics
from rlcart.toolbox.sensitivity import Sensitivity, rollout, rollout_sensitivity, step_sensitivity
from rlcart.toolbox.sysid import excitation_data, fit, simulate
from rlcart.toolbox.trajopt import (
    MPC,
    Plan,
    article_cost,
    ilqr,
    optimize_forces,
    plan_cost,
    quadratic_cost,
    track_plan,
    vector_step,
)

__all__ = [
    "LQR",
    "MPC",
    "Plan",
    "Sensitivity",
    "article_cost",
    "diagnostics",
    "excitation_data",
    "fit",
    "gradient_diagnostics",
    "ilqr",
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
    "track_plan",
    "vector_step",
]
