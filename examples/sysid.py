"""System identification: recover a cart's masses, pole length and frictions from a few
noisy trajectories, and see what a wrong integrator does to the fit.

    python examples/sysid.py [--small] [--noise 0.01]
"""

import argparse
import json

import jax
import jax.numpy as jnp

import rlcart
from rlcart.sysid import fit, simulate

jax.config.update("jax_enable_x64", True)
parser = argparse.ArgumentParser()
parser.add_argument("--small", action="store_true")
parser.add_argument("--noise", type=float, default=0.01)
args = parser.parse_args()
iterations = 1500 if args.small else 3000

_, base = rlcart.make("balance", integrator="rk4", friction_smoothing=0.05)
hidden = base.replace(
    cart_mass=0.7, pole_mass=0.15, pole_half_length=1.5, cart_friction=0.05, pole_friction=0.02
)
k1, k2, k3, k4 = jax.random.split(jax.random.key(0), 4)
starts = jnp.stack(
    [
        jax.random.uniform(k1, (4,), minval=-0.5, maxval=0.5),
        jnp.zeros(4),
        jnp.pi + jax.random.uniform(k2, (4,), minval=-1, maxval=1),
        jnp.zeros(4),
    ],
    1,
)
t = jnp.arange(400) * base.dt
freq = jax.random.uniform(k3, (4, 3), minval=0.3, maxval=2.0)
forces = 6.0 * (
    jnp.sin(2 * jnp.pi * freq[:, :1] * t)
    + jnp.sin(2 * jnp.pi * freq[:, 1:2] * t + 1)
    + 0.5 * jnp.sin(2 * jnp.pi * freq[:, 2:] * t + 2)
)
clean = jax.vmap(lambda s, f: jnp.concatenate([s[None], simulate(hidden, s, f)]))(starts, forces)
observed = clean + args.noise * jax.random.normal(k4, clean.shape)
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
