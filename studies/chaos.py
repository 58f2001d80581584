"""How fast gradients through the dynamics grow with the horizon, on the single and the
double pendulum: the dynamics' side of "where gradients through chaos stop helping"
(studies/gradient_horizons.py measures the policy gradient's).

For each system (CartPole-v1's cart-pole, 20 ms steps; the double pendulum of MuJoCo's
InvertedDoublePendulum-v5, 50 ms steps) and each controller (none: zero force, the poles
fall and swing; LQR: the discrete LQR of the linearised model, Q = I), from starts near
upright (the tasks' own reset distributions), float64:

- the spectral norm of the closed-loop state Jacobian d x_H / d x_0 after H steps (jax.jacfwd
  through H steps of the physics and the controller), median and 10th-90th percentiles over
  the starts;
- the finite-time Lyapunov exponent log(norm) / (H dt), 1/s: a positive limit is chaos (or
  instability), a negative one a contracting closed loop.

    python studies/chaos.py [--starts 64] [--out studies/results/chaos.json]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import rlcart  # noqa: E402
from rlcart.systems import double_pendulum as dp  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench/machine_info.py
from machine_info import machine, write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HORIZONS = (1, 5, 10, 20, 50, 100, 200, 400)


def single_pole():
    """(step(x [4], u) -> x', dt, LQR gain [4], starts sampler) for CartPole-v1's physics."""
    _, params = rlcart.make("cartpole_v1")
    gain = rlcart.lqr(params).gain[0]

    def step(x, u):
        state = rlcart.CartPoleState(*x)
        return rlcart.state_vector(rlcart.physics_step(params, state, u))

    def starts(key, n):
        return jax.random.uniform(key, (n, 4), jnp.float64, -0.05, 0.05)

    return step, float(params.dt), gain, starts


def double_pole():
    """The same for the double pendulum (x = [q, v], u newtons on the slider)."""
    params = dp.DoublePendulumParams()
    gain = dp.lqr(params)[0][0]

    def step(x, u):
        state = dp.step(params, dp.DoublePendulumState.at(x[:3], x[3:]), u)
        return dp.state_vector(state)

    def starts(key, n):
        return jax.vmap(lambda k: dp.state_vector(dp.sample_start(k, params)))(
            jax.random.split(key, n)
        )

    return step, float(params.dt), gain, starts


def jacobian_norms(step, gain, x0, controlled: bool):
    """Spectral norms [len(HORIZONS), N] of d x_H / d x_0 from each start x0 [N, n]: one
    scan carries the state and its Jacobian, J_{t+1} = (df/dx - df/du K) J_t."""
    n = x0.shape[-1]

    def closed_loop(x):
        u = -(gain @ x) if controlled else jnp.zeros((), x.dtype)
        return step(x, u)

    def body(carry, _):
        x, jac = carry
        return (closed_loop(x), jax.jacfwd(closed_loop)(x) @ jac), jac

    def one(x):
        (_, last), jacs = jax.lax.scan(body, (x, jnp.eye(n, dtype=x.dtype)), None, max(HORIZONS))
        jacs = jnp.concatenate([jacs[1:], last[None]])  # after 1, 2, ..., max steps
        return jacs[jnp.asarray(HORIZONS) - 1]

    jacs = np.asarray(jax.jit(jax.vmap(one))(x0))  # [N, horizons, n, n]
    return np.linalg.norm(jacs, ord=2, axis=(2, 3)).T


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=64)
    parser.add_argument("--out", default="studies/results/chaos.json")
    args = parser.parse_args()
    results = {}
    for system, build in (("single pole", single_pole), ("double pendulum", double_pole)):
        step, dt, gain, starts = build()
        x0 = starts(jax.random.key(0), args.starts)
        for controller in ("none", "lqr"):
            rows = {}
            all_norms = jacobian_norms(step, gain, x0, controller == "lqr")
            for horizon, norms in zip(HORIZONS, all_norms, strict=True):
                finite = norms[np.isfinite(norms)]
                median = float(np.median(finite)) if finite.size else math.inf
                rows[horizon] = {
                    "seconds": horizon * dt,
                    "median": median,
                    "p10": float(np.percentile(finite, 10)) if finite.size else None,
                    "p90": float(np.percentile(finite, 90)) if finite.size else None,
                    "non_finite": int(norms.size - finite.size),
                    "lyapunov_per_s": math.log(median) / (horizon * dt)
                    if 0 < median < math.inf
                    else None,
                }
            results[f"{system}, {controller}"] = {"dt": dt, "horizons": rows}
    print(f"spectral norm of d x_H / d x_0, median over {args.starts} starts (float64)")
    print(f"{'system, controller':26} " + " ".join(f"{h:>9}" for h in HORIZONS))
    for name, r in results.items():
        cells = " ".join(f"{r['horizons'][h]['median']:9.2e}" for h in HORIZONS)
        print(f"{name:26} {cells}")
    print("finite-time Lyapunov exponent log(norm) / (H dt), 1/s, at the longest horizon:")
    for name, r in results.items():
        last = r["horizons"][HORIZONS[-1]]
        value = last["lyapunov_per_s"]
        print(f"  {name:26} {'-' if value is None else f'{value:+.2f}'} over {last['seconds']:g} s")
    write_report(ROOT / args.out, {"machine": machine(), "starts": args.starts, "results": results})


if __name__ == "__main__":
    main()
