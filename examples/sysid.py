"""System identification: recover a cart's masses, pole length and frictions from a few
noisy trajectories, and see what a wrong integrator does to the fit.

    python examples/sysid.py [--small] [--noise 0.01] [--seed 0]
"""

import argparse
import json

import jax

import rlcart
from rlcart.toolbox.sysid import excitation_data, fit

jax.config.update("jax_enable_x64", True)
parser = argparse.ArgumentParser()
parser.add_argument("--small", action="store_true")
parser.add_argument("--noise", type=float, default=0.01)
parser.add_argument(
    "--seed", type=int, default=0, help="the random seed (keys seed, seed + 1, ...)"
)
args = parser.parse_args()
iterations = 1500 if args.small else 3000

_, base = rlcart.make("balance", integrator="rk4", friction_smoothing=0.05)
hidden = base.replace(
    cart_mass=0.7, pole_mass=0.15, pole_half_length=1.5, cart_friction=0.05, pole_friction=0.02
)
observed, forces = excitation_data(hidden, jax.random.key(args.seed), noise=args.noise)
guess = base.replace(
    cart_mass=1.0, pole_mass=0.1, pole_half_length=1.0, cart_friction=0.1, pole_friction=0.01
)
fields = ("cart_mass", "pole_mass", "pole_half_length", "cart_friction", "pole_friction")
results = {}
for label, model in (
    ("rk4 model", guess),
    ("semi-implicit model", guess.replace(integrator="semi_implicit")),
):
    fitted, _ = jax.jit(lambda o, f, m=model: fit(m, o, f, fields, iterations=iterations))(
        observed, forces
    )
    errors = {f: abs(float(getattr(fitted, f)) / float(getattr(hidden, f)) - 1) for f in fields}
    results[label] = errors
    print(
        f"{label}, noise {args.noise}: "
        + ", ".join(
            f"{f} {float(getattr(fitted, f)):.4g} (true {float(getattr(hidden, f)):.4g}, "
            f"{errors[f]:.1%} off)"
            for f in fields
        )
    )
print(json.dumps(results))
