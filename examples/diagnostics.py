"""Which APG horizon can a policy's gradient survive? Gradient diagnostics on `balance` for
a random-init APG actor, a too-weak linear policy and LQR, horizons 8 to 512 (float64).

    python examples/diagnostics.py [--small]

For each policy: the gradient norm of the mean H-step return, its signal-to-noise ratio
across envs, and the closed-loop Jacobian norm |d x_H / d x_0|. The Jacobian's growth rate
between H = 32 and 128 (0.32 s to 1.28 s, while a falling pole is still within the linear
range) is compared with the closed-loop linearisation's unstable rate,
log|max eig(A + B dpi/dx)| / dt. Past that the pole has fallen (the termination limits are
lifted here) and the swinging pendulum's Jacobian grows more slowly.
"""

import argparse
import json

import jax

jax.config.update("jax_enable_x64", True)  # e^(rate t) over 512 steps needs the range

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import rlcart  # noqa: E402
from agents.algorithms.apg import APGConfig, make_actor  # noqa: E402
from agents.parts import ObsNorm  # noqa: E402
from rlcart.toolbox.diagnostics import gradient_diagnostics  # noqa: E402

parser = argparse.ArgumentParser()
parser.add_argument("--small", action="store_true")
parser.add_argument(
    "--seed", type=int, default=0, help="the random seed (keys seed, seed + 1, ...)"
)
args = parser.parse_args()
horizons = (32, 128) if args.small else (8, 16, 32, 64, 128, 256, 512)
num_envs = 8 if args.small else 64

# Wide limits: the diagnostics follow the dynamics, not the episode's termination rules.
venv, params = rlcart.make_vec("balance", num_envs, theta_limit=100.0, x_limit=1e6)
network, act = make_actor(APGConfig())
actor_params = (network.init(jax.random.key(args.seed), jnp.zeros((1, 4))), ObsNorm.identity(4))
policies = {
    "random-init APG actor": (lambda p, obs: act(p, obs, None, True), actor_params),
    "too-weak linear": (lambda w, obs: jnp.tanh(obs @ w)[:, None], jnp.array([0, 0, 0.05, 0.0])),
    "LQR": (
        lambda w, obs: jnp.tanh(obs @ w)[:, None],
        -rlcart.lqr(params).gain[0] / params.force_max,
    ),
}


def predicted_rate(policy, policy_params) -> float:
    """The closed loop's unstable rate about upright, 1/s (<= 0: stable)."""
    a, b = rlcart.linearize(params)
    gain = jax.jacfwd(lambda x: policy(policy_params, x[None])[0, 0])(jnp.zeros(4))
    closed = a + params.force_max * b @ gain[None, :]
    return float(np.log(np.abs(np.linalg.eigvals(closed)).max()) / params.dt)


a, _ = rlcart.linearize(params)
open_loop = float(np.log(np.abs(np.linalg.eigvals(a)).max()) / params.dt)
print(f"balance, open loop: unstable rate {open_loop:.2f} 1/s")
results = {"open_loop_rate": open_loop}
for name, (policy, policy_params) in policies.items():
    found = gradient_diagnostics(
        venv, params, policy, policy_params, jax.random.key(args.seed + 1), horizons
    )
    print(f"\n{name}\n     H  grad norm       SNR  |dx_H/dx_0|")
    for h in horizons:
        m = {k: float(v) for k, v in found[h].items()}
        print(f"{h:6d} {m['grad_norm']:10.3g} {m['snr']:9.3g} {m['jacobian_norm']:12.3g}")
    h0, h1 = 32, 128  # while the pole is still near upright, where the linearisation holds
    ratio = float(found[h1]["jacobian_norm"] / found[h0]["jacobian_norm"])
    measured = float(np.log(ratio) / ((h1 - h0) * params.dt))
    predicted = predicted_rate(policy, policy_params)
    print(
        f"  Jacobian growth between H = {h0} and {h1}: {measured:.2f} 1/s; "
        f"closed-loop linearisation: {predicted:.2f} 1/s"
    )
    results[name] = {
        "measured_rate": measured,
        "predicted_rate": predicted,
        "jacobian_norm": {h: float(found[h]["jacobian_norm"]) for h in horizons},
        "grad_norm": {h: float(found[h]["grad_norm"]) for h in horizons},
    }
print(json.dumps(results))
