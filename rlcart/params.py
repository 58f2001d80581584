"""Physical parameters of the cart-pole world, as a pytree.

Every float field is a leaf: it can be differentiated (system identification), vmapped
(domain randomisation) or swept without a recompile. Fields that fix the shape of the
computation (the integrator, the number of substeps, the episode length) are static.
Derived quantities (total mass, the rod's inertia) are computed in the step, never stored.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from flax import struct

from rlcart.systems import check_names, check_values, slider_limit
from rlcart.systems.integrators import INTEGRATORS  # noqa: F401 - its name here too (rlcart.INTEGRATORS)

# Fields that must be strictly positive, and fields that must be >= 0.
_POSITIVE = (
    "cart_mass",
    "pole_mass",
    "pole_half_length",
    "dt",
    "x_limit",
    "theta_limit",
    *slider_limit.POSITIVE,
)
_NON_NEGATIVE = (
    "gravity",
    "pole_inertia",
    "cart_friction",
    "cart_damping",
    "pole_friction",
    "force_max",
    "track_stiffness",
    "track_damping",
    "friction_smoothing",
    *(name for name in slider_limit.FIELDS if name not in slider_limit.POSITIVE),
)


@struct.dataclass
class EnvParams:
    """Physics and task constants. Defaults are Gymnasium's CartPole-v1.

    The pole's centre of mass is `pole_half_length` from the pivot. `pole_inertia` is its
    inertia about the centre of mass; `None` means a uniform rod (m l^2 / 3), which follows
    `pole_mass` and `pole_half_length` when either changes.

    Optional physics terms (`pole_inertia`, `pole_tilt`, `cart_friction`, `cart_damping`,
    `pole_friction`, `track_stiffness`, `track_damping`, and the slider limit's `limit_*`)
    are `None` by default: the term is absent (for the tilt, friction, damping and wall
    terms exactly as if the coefficient were 0) and costs nothing. A number
    switches the term on and makes it a differentiable leaf; 0.0 gives the same trajectory as
    `None`, so system identification can start from 0.0.
    """

    gravity: Any = 9.8
    cart_mass: Any = 1.0
    pole_mass: Any = 0.1
    pole_half_length: Any = 0.5
    pole_inertia: Any = None
    # Angle (rad) of the pole's centre of mass off its axis, in the direction of theta: the
    # pole balances at theta = -pole_tilt (MuJoCo's InvertedPendulum-v5: 0.5 mm in 0.3 m).
    pole_tilt: Any = None
    cart_friction: Any = None  # Coulomb coefficient of the cart on the track (Florian 2007)
    cart_damping: Any = None  # viscous damping of the cart on the track, N s/m
    pole_friction: Any = None  # viscous coefficient at the pivot, N m s
    # Velocity scale (m/s) of the smooth sign tanh(v / eps) in the Coulomb term. Stick phases
    # are stiff at rate ~ mu g / eps: keep eps above about mu * g * dt / 2 for stability.
    friction_smoothing: Any = 0.01
    force_max: Any = 10.0  # newtons for an action of magnitude 1
    dt: Any = 0.02  # seconds per env step (all substeps together)
    x_limit: Any = 2.4  # termination (or soft wall) position, metres
    theta_limit: Any = 12 * 2 * math.pi / 360  # termination angle, radians
    track_stiffness: Any = None  # soft wall beyond |x| > x_limit, N/m
    track_damping: Any = None  # soft wall damping per metre of penetration, N s/m^2
    # MuJoCo's soft slider limit at +-x_limit (rlcart.systems.slider_limit: the margin,
    # solref (timeconst, dampratio), solimp (d0, dwidth, width, midpoint, power) and the
    # slider's dof_invweight0): on when these are numbers, all of them; None: off.
    limit_margin: Any = None
    limit_timeconst: Any = None
    limit_dampratio: Any = None
    limit_d0: Any = None
    limit_dwidth: Any = None
    limit_width: Any = None
    limit_midpoint: Any = None
    limit_power: Any = None
    limit_invweight: Any = None
    integrator: str = struct.field(pytree_node=False, default="euler")
    substeps: int = struct.field(pytree_node=False, default=1)
    max_steps: int = struct.field(pytree_node=False, default=500)


FIELD_NAMES = tuple(f.name for f in dataclasses.fields(EnvParams))
# The fields that fix the computation's shape: not leaves, so never traced or randomized.
STATIC_FIELDS = tuple(
    f.name for f in dataclasses.fields(EnvParams) if not f.metadata.get("pytree_node", True)
)


def check_field_names(names, what: str = "EnvParams field") -> None:
    """Raise ValueError naming any name that is not an EnvParams field."""
    check_names(names, FIELD_NAMES, what)


def validate(params: EnvParams) -> EnvParams:
    """Check every concrete value of `params`; raise ValueError naming the bad field.

    Values that are tracers (inside `jit`, `grad` or `vmap`) are skipped: validation is for
    the host, before anything is compiled. None is an absent term, for every field.
    """
    limit = {name: getattr(params, name) for name in slider_limit.FIELDS}
    if any(v is not None for v in limit.values()) and any(v is None for v in limit.values()):
        unset = [name for name, v in limit.items() if v is None]
        raise ValueError(
            f"EnvParams.{unset[0]}=None while other limit_* fields are set; the slider "
            f"limit needs all of {', '.join(slider_limit.FIELDS)} as numbers, or all None"
        )
    return check_values(
        params, positive=_POSITIVE, non_negative=_NON_NEGATIVE, optional=FIELD_NAMES
    )


def make_params(base: EnvParams | None = None, **overrides) -> EnvParams:
    """`base` (default: Gymnasium's constants) with keyword overrides, validated."""
    check_field_names(overrides)
    params = (base or EnvParams()).replace(**overrides)
    return validate(params)
