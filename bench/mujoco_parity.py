"""Parity of rlcart's `inverted_pendulum_v5` with MuJoCo's InvertedPendulum-v5 under the
same actions, in float64:

- one step from random states, away from the slider's limit (|x| < 0.8) and at it (x in
  [0.9, 1.02], where the cart may touch the limit within the step): max and median error
  over the four state components;
- open loop: the same small random action sequence (|a| <= 0.02, 6 N) from the same MuJoCo
  reset, the max error after 1, 5, 10, 20 and 30 steps, median over the trajectories that
  are still inside what both model (|theta| <= 0.5 rad: the pole falls in about a second
  and MuJoCo's hinge stops it at 90 degrees; |x| < 0.9: the slider's limit);
- each for the task as it is and with one of its MuJoCo terms taken out or replaced (no
  pole tilt, no damping, Euler instead of RK4, no soft slider limit, a Hunt-Crossley wall
  instead of it), to show what each term is worth;
- the same for the double pendulum (`rlcart.systems.double_pendulum` against
  InvertedDoublePendulum-v5): one step away from the limit (|x| < 0.8) and at it (|x| in
  [0.95, 1.02], moving into it), open loop from MuJoCo's resets under small random actions
  (|a| <= 0.05) while the cart stays off the limit (the poles fall and swing), each as modelled,
  in float32, and without one term (the slider's gravity component, damping, the capsules'
  inertia (a thin rod's instead), the soft limit, RK4).

    python bench/mujoco_parity.py [--states 200] [--trajectories 20]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from machine_info import machine, write_report

jax.config.update("jax_enable_x64", True)

import rlcart  # noqa: E402
from rlcart.adapters import mujoco as mj  # noqa: E402
from rlcart.systems import double_pendulum as dp  # noqa: E402
from rlcart.systems import slider_limit  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HORIZONS = (1, 5, 10, 20, 30)
DOUBLE_HORIZONS = (1, 5, 10, 20, 40, 60)


def _print_table(title: str, results: dict, horizons, nominal: str) -> None:
    print(title)
    head = " ".join(f"{h:>8}" for h in horizons)
    print(f"{'model':30} {'1 step, |x|<0.8':>16} {'1 step, at limit':>17}   open loop after {head}")
    for label, r in results.items():
        one = r["one_step"]
        drift = " ".join(
            f"{v:8.1e}" if v is not None else f"{'-':>8}"
            for v in (r["open_loop_median_max_error"][h] for h in horizons)
        )
        print(
            f"{label:30} {one['away from the limit']['max']:16.1e} "
            f"{one['at the limit']['max']:17.1e}   {'':16}{drift}"
        )
    counted = results[nominal]["open_loop_trajectories_counted"]
    print(f"trajectories still inside after {horizons} steps: {list(counted.values())}")


def double_pendulum(states: int, trajectories: int) -> dict:
    """The double pendulum's one-step and open-loop errors against MuJoCo (module doc)."""
    env = mj.make_env(mj.DOUBLE_ENV_ID)
    env.reset(seed=0)
    base = env.unwrapped
    nominal = mj.double_pendulum_params(env)
    rod = nominal.pole1_mass * 0.6**2 / 12
    variants = {
        "as modelled": (nominal, jnp.float64),
        "as modelled, float32": (nominal, jnp.float32),
        "without slider gravity": (nominal.replace(gravity_x=0.0), jnp.float64),
        "without damping": (
            nominal.replace(cart_damping=0.0, hinge1_damping=0.0, hinge2_damping=0.0),
            jnp.float64,
        ),
        "thin-rod inertia": (nominal.replace(pole1_inertia=rod, pole2_inertia=rod), jnp.float64),
        "without the soft limit": (nominal.replace(x_limit=None), jnp.float64),
        "euler instead of rk4": (nominal.replace(integrator="euler"), jnp.float64),
    }
    rng = np.random.default_rng(1)
    n = states

    def draw(x_low, x_high, into_limit):
        side = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
        q = np.stack([side * rng.uniform(x_low, x_high, n), *rng.uniform(-0.5, 0.5, (2, n))], 1)
        v = rng.uniform(-1, 1, (n, 3))
        if into_limit:
            v[:, 0] += side
        return q, v

    cases = {"away from the limit": draw(0.0, 0.8, False), "at the limit": draw(0.95, 1.02, True)}
    actions = rng.uniform(-1, 1, n)
    truth = {name: mj.double_step_from(env, *c, actions)[:2] for name, c in cases.items()}
    sequences = rng.uniform(-0.05, 0.05, (trajectories, max(DOUBLE_HORIZONS)))
    starts = []
    for k in range(trajectories):
        base.reset(seed=k)
        starts.append((base.data.qpos.copy(), base.data.qvel.copy()))
    reference = [tuple(np.stack(x) for x in zip(*starts, strict=True))]
    for t in range(max(DOUBLE_HORIZONS)):
        reference.append(mj.double_step_from(env, *reference[-1], sequences[:, t])[:2])
    # The poles fall within about a second (MuJoCo's episode would end); both models go
    # on swinging them, so a trajectory counts while its cart stays off the limit.
    inside = np.logical_and.accumulate([np.abs(q[:, 0]) < 0.95 for q, _ in reference], axis=0)
    results = {}
    for label, (params, dtype) in variants.items():
        step = jax.jit(lambda s, u, params=params: dp.step(params, s, dp.force(params, u)))

        def run(q, v, u, dtype=dtype, step=step):
            s = dp.DoublePendulumState.at(jnp.asarray(q, dtype), jnp.asarray(v, dtype))
            return step(s, jnp.asarray(u, dtype))

        one = {}
        for name, (q, v) in cases.items():
            out = run(q, v, actions)
            err = np.maximum(
                np.abs(np.asarray(out.q, np.float64) - truth[name][0]).max(1),
                np.abs(np.asarray(out.v, np.float64) - truth[name][1]).max(1),
            )
            one[name] = {"max": float(err.max()), "median": float(np.median(err))}
        mine, drift = reference[0], {}
        state = dp.DoublePendulumState.at(jnp.asarray(mine[0], dtype), jnp.asarray(mine[1], dtype))
        for t in range(max(DOUBLE_HORIZONS)):
            state = step(state, jnp.asarray(sequences[:, t], dtype))
            if t + 1 in DOUBLE_HORIZONS:
                q_ref, v_ref = reference[t + 1]
                err = np.maximum(
                    np.abs(np.asarray(state.q, np.float64) - q_ref).max(1),
                    np.abs(np.asarray(state.v, np.float64) - v_ref).max(1),
                )[inside[t + 1]]
                drift[t + 1] = float(np.median(err)) if err.size else None
        results[label] = {
            "one_step": one,
            "open_loop_median_max_error": drift,
            "open_loop_trajectories_counted": {h: int(inside[h].sum()) for h in DOUBLE_HORIZONS},
        }
    title = f"\ndouble pendulum: one step from {n} states, open loop ({trajectories} trajectories)"
    _print_table(title, results, DOUBLE_HORIZONS, "as modelled")
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=200)
    parser.add_argument("--trajectories", type=int, default=20)
    parser.add_argument("--out", default="bench/results/mujoco_parity.json")
    args = parser.parse_args()
    _, nominal = rlcart.make(mj.TASK)
    unlimited = dict.fromkeys(slider_limit.FIELDS)
    variants = {
        "inverted_pendulum_v5": nominal,
        "without pole_tilt": nominal.replace(pole_tilt=None),
        "without damping": nominal.replace(cart_damping=None, pole_friction=None),
        "euler instead of rk4": nominal.replace(integrator="euler"),
        "without the soft limit": nominal.replace(**unlimited),
        # What rlcart modelled the limit with before it had MuJoCo's: 7.5e3 N/m is the
        # constraint's stiffness against the cart's mass, 2.8e4 N s/m^2 its damping at 2 cm.
        "a Hunt-Crossley wall instead": nominal.replace(
            **unlimited, track_stiffness=7.5e3, track_damping=2.8e4
        ),
    }
    base = mj.make_env()
    base.reset(seed=0)
    rng = np.random.default_rng(0)
    n = args.states

    def states(x_low, x_high):
        return np.stack(
            [
                rng.uniform(x_low, x_high, n),
                rng.uniform(-1, 1, n),
                rng.uniform(-0.2, 0.2, n),
                rng.uniform(-1, 1, n),
            ],
            1,
        )

    cases = {"away from the limit": states(-0.8, 0.8), "at the limit": states(0.9, 1.02)}
    # MuJoCo's actions are float32: draw those, and give rlcart the same force exactly.
    actions = rng.uniform(-3, 3, n).astype(np.float32).astype(np.float64) / mj.MUJOCO_CTRL_MAX
    truth = {name: mj.step_from(base, s, actions) for name, s in cases.items()}
    # MuJoCo solves the limit's constraint iteratively, to its tolerance (1e-8, line search
    # 1e-2); rlcart's closed form is the exact solution. The same states with MuJoCo's
    # solver run to 1e-15 show what is left of the difference.
    strict = mj.make_env()
    strict.reset(seed=0)
    strict.unwrapped.model.opt.tolerance = strict.unwrapped.model.opt.ls_tolerance = 1e-15
    strict_truth = mj.step_from(strict, cases["at the limit"], actions)
    sequences = rng.uniform(-0.06, 0.06, (args.trajectories, max(HORIZONS)))
    sequences = sequences.astype(np.float32).astype(np.float64) / mj.MUJOCO_CTRL_MAX
    starts = []
    for k in range(args.trajectories):
        obs, _ = base.reset(seed=k)
        starts.append(mj.to_rlcart(obs))
    starts = np.stack(starts)
    reference = [starts]
    for t in range(max(HORIZONS)):
        reference.append(mj.step_from(base, reference[-1], sequences[:, t]))
    inside = np.logical_and.accumulate(
        [(np.abs(r[:, 2]) <= 0.5) & (np.abs(r[:, 0]) < 0.9) for r in reference], axis=0
    )
    results = {}
    for label, params in variants.items():
        step = mj.model_step(params)
        one = {}
        for name, s in cases.items():
            err = np.abs(np.asarray(step(jnp.asarray(s), jnp.asarray(actions))) - truth[name])
            one[name] = {"max": float(err.max()), "median": float(np.median(err.max(1)))}
        mine, drift = jnp.asarray(starts), {}
        for t in range(max(HORIZONS)):
            mine = step(mine, jnp.asarray(sequences[:, t]))
            if t + 1 in HORIZONS:
                err = np.abs(np.asarray(mine) - reference[t + 1]).max(1)[inside[t + 1]]
                drift[t + 1] = float(np.median(err)) if err.size else None
        counted = {h: int(inside[h].sum()) for h in HORIZONS}
        results[label] = {
            "one_step": one,
            "open_loop_median_max_error": drift,
            "open_loop_trajectories_counted": counted,
        }
    _print_table(
        f"one step from {n} states, and open loop ({args.trajectories} trajectories), float64",
        results,
        HORIZONS,
        "inverted_pendulum_v5",
    )
    mine = np.asarray(
        mj.model_step(nominal)(jnp.asarray(cases["at the limit"]), jnp.asarray(actions))
    )
    results["inverted_pendulum_v5"]["one_step_at_the_limit_mujoco_solver_to_1e-15"] = float(
        np.abs(mine - strict_truth).max()
    )
    print(
        "inverted_pendulum_v5 at the limit against MuJoCo with its solver run to 1e-15: "
        f"{results['inverted_pendulum_v5']['one_step_at_the_limit_mujoco_solver_to_1e-15']:.1e}"
    )
    double = double_pendulum(args.states, args.trajectories)
    report = {"machine": machine(), "results": results, "inverted_double_pendulum_v5": double}
    write_report(ROOT / args.out, report)


if __name__ == "__main__":
    main()
