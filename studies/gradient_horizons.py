"""Where gradients through chaos stop helping: the policy gradient of the H-step return
against the horizon H on the single pole (`balance`, 10 ms steps) and the double pendulum
(`inverted_double_pendulum_v5`, MuJoCo's InvertedDoublePendulum-v5, 50 ms steps), float64,
with the closed loop's finite-time Lyapunov exponent beside it.

Two policies per system:
- "untrained MLP": APG's actor (agents.algorithms.apg.make_actor, its default widths) at
  its initialisation, a fresh one per seed. APG and SHAC start from it, and it does not
  hold the poles up.
- "LQR": a = tanh(-K x / scale) with K the system's discrete LQR gain about upright
  (rlcart.lqr, rlcart.systems.double_pendulum.lqr). It holds the poles up, as a trained
  policy does.

For each seed s (the policy's initialisation and N starts from the task's reset, key s),
rlcart.toolbox.gradient_diagnostics gives, per horizon H, the norm of the mean over the N
starts of the gradient of the H-step return in the policy's parameters, its signal-to-noise
ratio across the starts, and the mean spectral norm of the closed-loop state Jacobian
d x_H / d x_0. Reported: the median over seeds and the 10th to 90th percentile band, and
the finite-time Lyapunov exponent log(|d x_H / d x_0|) / (H dt). Terminations and the
cart-pole's limits are lifted, so that the measurements follow the dynamics, not the
episode rules.

SHAC's window (32 steps) and APG's (100) are marked in the figure: a gradient is usable
over a window where its SNR stays near or above 1 and its norm does not grow
exponentially.

    python studies/gradient_horizons.py [--seeds 8] [--envs 32] [--figure PATH.png]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # e^(rate t) over 25 s needs float64's range

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import rlcart  # noqa: E402
from agents.algorithms.apg import APGConfig, make_actor  # noqa: E402
from agents.algorithms.shac import SHACConfig  # noqa: E402
from agents.parts import ObsNorm  # noqa: E402
from rlcart.systems import double_pendulum as dp  # noqa: E402
from rlcart.toolbox.diagnostics import gradient_diagnostics  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench/machine_info.py
from machine_info import machine, write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HORIZONS = (1, 2, 4, 8, 16, 32, 64, 128, 256, 512)
WINDOWS = {"SHAC": SHACConfig().horizon, "APG": APGConfig().horizon}


def single_pole(num_envs: int):
    """(venv, params, LQR policy, its parameters): `balance` with the limits lifted."""
    venv, params = rlcart.make_vec("balance", num_envs, theta_limit=100.0, x_limit=1e6)
    gain = -rlcart.lqr(params).gain[0] / params.force_max
    return venv, params, lambda w, obs: jnp.tanh(obs @ w)[:, None], gain


def _dp_state(obs):
    """The state vector [N, 6] from the double pendulum's observation [N, 9] (x, the sines
    and cosines of both hinges, the velocities)."""
    angles = jnp.arctan2(obs[:, 1:3], obs[:, 3:5])
    return jnp.concatenate([obs[:, :1], angles, obs[:, 5:8]], axis=1)


def double_pole(num_envs: int):
    """The same for the double pendulum (its episodes' termination never stops a rollout
    here: gradient_diagnostics sums every step's reward)."""
    venv, params = rlcart.make_vec("inverted_double_pendulum_v5", num_envs)
    gain = -dp.lqr(params)[0][0] / dp.GEAR
    return venv, params, lambda w, obs: jnp.tanh(_dp_state(obs) @ w)[:, None], gain


SYSTEMS = {"single pole (balance)": single_pole, "double pendulum": double_pole}


def measurer(venv, params, policy, horizons):
    """(policy_params, seed) -> {H: {grad_norm, snr, jacobian_norm}}: one jitted program
    (compiled at the first seed, reused by the others)."""
    program = jax.jit(lambda pp, key: gradient_diagnostics(venv, params, policy, pp, key, horizons))

    def measure(policy_params, seed: int) -> dict:
        found = program(policy_params, jax.random.key(seed))
        return {h: {k: float(v) for k, v in m.items()} for h, m in found.items()}

    return measure


def summarise(per_seed: list[dict], dt: float, horizons) -> dict:
    """Per horizon: medians and 10th-90th percentiles over seeds, and the exponent."""
    rows = {}
    for h in horizons:
        row = {"steps": h, "seconds": h * dt}
        for key in ("grad_norm", "snr", "jacobian_norm"):
            values = np.array([m[h][key] for m in per_seed])
            finite = values[np.isfinite(values)]
            row[key] = {
                "median": float(np.median(finite)) if finite.size else math.inf,
                "p10": float(np.percentile(finite, 10)) if finite.size else None,
                "p90": float(np.percentile(finite, 90)) if finite.size else None,
                "non_finite": int(values.size - finite.size),
            }
        jac = row["jacobian_norm"]["median"]
        row["lyapunov_per_s"] = math.log(jac) / (h * dt) if 0 < jac < math.inf else None
        rows[h] = row
    return rows


def run(seeds: int, num_envs: int, horizons=HORIZONS) -> dict:
    network, act = make_actor(APGConfig())
    results = {}
    for system, build in SYSTEMS.items():
        venv, params, lqr_policy, gain = build(num_envs)
        obs_size = venv.env.obs_size
        dt = float(params.dt)

        def mlp(seed, obs_size=obs_size):
            init = network.init(jax.random.key(10_000 + seed), jnp.zeros((1, obs_size)))
            return init, ObsNorm.identity(obs_size)

        policies = {
            "untrained MLP": (lambda p, obs: act(p, obs, None, True), mlp),
            "LQR": (lqr_policy, lambda seed, gain=gain: gain),
        }
        for name, (policy, make_params) in policies.items():
            start = time.perf_counter()
            measure = measurer(venv, params, policy, horizons)
            per_seed = [measure(make_params(seed), seed) for seed in range(seeds)]
            rows = summarise(per_seed, dt, horizons)
            results[f"{system}, {name}"] = {
                "system": system,
                "policy": name,
                "dt": dt,
                "windows_s": {agent: steps * dt for agent, steps in WINDOWS.items()},
                "horizons": rows,
                "seconds": time.perf_counter() - start,
            }
            print(f"{system}, {name}: {time.perf_counter() - start:.0f} s", flush=True)
    return results


def print_table(results: dict, seeds: int, num_envs: int, horizons=HORIZONS) -> None:
    print(
        f"\nmedians over {seeds} seeds of {num_envs} starts each (float64); SNR across the starts"
    )
    head = " ".join(f"{h:>9}" for h in horizons)
    for name, r in results.items():
        print(f"\n{name} (dt {r['dt']:g} s)\n{'H (steps)':>22} {head}")
        for key, label in (
            ("grad_norm", "|grad|"),
            ("snr", "SNR"),
            ("jacobian_norm", "|dx_H/dx_0|"),
        ):
            cells = " ".join(f"{r['horizons'][h][key]['median']:9.2e}" for h in horizons)
            print(f"{label:>22} {cells}")
        cells = " ".join(
            "        -" if (v := r["horizons"][h]["lyapunov_per_s"]) is None else f"{v:+9.2f}"
            for h in horizons
        )
        print(f"{'exponent (1/s)':>22} {cells}")


def figure(results: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 4.4), layout="constrained")
    axes = fig.subplots(1, 3)
    colors = {"single pole (balance)": "tab:blue", "double pendulum": "tab:red"}
    styles = {"untrained MLP": "-", "LQR": "--"}
    for name, r in results.items():
        horizons = list(r["horizons"])
        t = [r["horizons"][h]["seconds"] for h in horizons]
        color, style = colors[r["system"]], styles[r["policy"]]
        for ax, key in zip(axes[:2], ("grad_norm", "snr"), strict=True):
            med = [r["horizons"][h][key]["median"] for h in horizons]
            lo = [r["horizons"][h][key]["p10"] for h in horizons]
            hi = [r["horizons"][h][key]["p90"] for h in horizons]
            ax.plot(t, med, style, color=color, label=name)
            ax.fill_between(t, lo, hi, color=color, alpha=0.12)
        lyap = [r["horizons"][h]["lyapunov_per_s"] for h in horizons]
        axes[2].plot(t, [np.nan if v is None else v for v in lyap], style, color=color, label=name)
    for r in results.values():
        if r["policy"] == "LQR":
            for agent, seconds in r["windows_s"].items():
                for ax in axes:
                    ax.axvline(seconds, color=colors[r["system"]], lw=0.8, ls=":")
                axes[0].annotate(
                    f"{agent} {r['system'].split(' (')[0]}",
                    (seconds, 1.0),
                    xycoords=("data", "axes fraction"),
                    rotation=90,
                    va="top",
                    ha="right",
                    fontsize=7,
                    color=colors[r["system"]],
                )
    axes[0].set(xscale="log", yscale="log", title="|mean policy gradient| of the H-step return")
    axes[1].set(xscale="log", yscale="log", title="SNR across starts (1: as much noise as signal)")
    axes[1].axhline(1.0, color="grey", lw=0.8)
    axes[2].set(xscale="log", title="finite-time Lyapunov exponent, 1/s")
    axes[2].axhline(0.0, color="grey", lw=0.8)
    for ax in axes:
        ax.set_xlabel("horizon (s of simulated time)")
    axes[2].legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--envs", type=int, default=32, help="starts per seed")
    parser.add_argument("--horizons", type=int, nargs="+", default=list(HORIZONS))
    parser.add_argument("--out", default="studies/results/gradient_horizons.json")
    parser.add_argument("--figure", help="save the figure here (e.g. docs/media/...png)")
    args = parser.parse_args()
    results = run(args.seeds, args.envs, tuple(args.horizons))
    print_table(results, args.seeds, args.envs, tuple(args.horizons))
    report = {
        "machine": machine(),
        "seeds": args.seeds,
        "envs": args.envs,
        "windows_steps": WINDOWS,
        "results": results,
    }
    write_report(ROOT / args.out, report)
    if args.figure:
        figure(results, ROOT / args.figure)


if __name__ == "__main__":
    main()
