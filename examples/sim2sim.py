"""Sim-to-sim: identify MuJoCo's cart-pole (Gymnasium's InvertedPendulum-v5), train in
rlcart, and balance it in MuJoCo.

1. Record MuJoCo trajectories from its own reset distribution under an exciting input: an
   LQR of a rough guess of the constants tracking a slow sweep of the cart, plus sines.
2. Identify the masses, the pole's inertia and both dampings with rlcart's multiple-shooting
   fit (rlcart.toolbox.sysid.fit, L-BFGS) from the rough guess; the pole's length to its
   centre of mass is measured, not fitted (the data determine m l and I + m l^2, not m, l
   and I apart: docs/sim2sim.md). Report fitted against true constants and the open-loop
   prediction error on held-out trajectories.
3. Train APG with `python train.py` (a cold process each, stop_when_solved) on the nominal,
   the identified, a domain-randomised and wrong models (pole mass halved, alone and
   randomised; pole 4x lighter; force 3x weaker), and SHAC on the identified one.
4. Run each policy in MuJoCo: `python evaluate.py run_dir=RUN transfer=InvertedPendulum-v5
   episodes=100` (transfer.json); time 1 M steps of MuJoCo's env through Gymnasium's vector
   API beside the training runs.

    python examples/sim2sim.py [--small] [--out docs/media/sim2sim]

`--small` (the test's run) records less, fits fewer iterations, trains only the identified
model with fewer envs and transfers 20 episodes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import rlcart  # noqa: E402
from rlcart.adapters import mujoco as mj  # noqa: E402
from rlcart.toolbox import lqr, simulate  # noqa: E402
from rlcart.toolbox.sysid import fit  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench/machine_info.py
from machine_info import write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("cart_mass", "pole_mass", "pole_inertia", "cart_damping", "pole_friction")
ROUGH = {  # what we start identification from: every constant wrong
    "cart_mass": 8.0,
    "pole_mass": 2.5,
    "pole_inertia": 0.1,
    "cart_damping": 0.3,
    "pole_friction": 0.3,
}


def combinations(p) -> dict[str, float]:
    """What the data determine: M + m, m l, I + m l^2, and the two dampings."""
    m, l = float(p.pole_mass), float(p.pole_half_length)
    return {
        "total_mass": float(p.cart_mass) + m,
        "pole_ml": m * l,
        "pivot_inertia": float(p.pole_inertia) + m * l**2,
        "cart_damping": float(p.cart_damping),
        "pole_friction": float(p.pole_friction),
    }


def excitation(guess, episodes: int, seed: int):
    """controller(obs, t) -> MuJoCo actions: LQR of `guess` tracking a slow sine of the cart
    (0.3-0.5 m at 0.1-0.3 Hz) plus three faster sines, a different mix per episode."""
    gain = np.asarray(lqr(guess, q=np.diag([10.0, 1.0, 100.0, 1.0]), r=1e-3).gain[0])
    rng = np.random.default_rng(seed)
    freqs, phases = rng.uniform(0.2, 3.0, (episodes, 3)), rng.uniform(0, 2 * np.pi, (episodes, 3))
    slow, reach = rng.uniform(0.1, 0.3, episodes), rng.uniform(0.3, 0.5, episodes)
    dt = float(guess.dt)

    def controller(obs, t):
        state, w = mj.to_rlcart(obs), 2 * np.pi * slow
        ref = np.zeros_like(state)
        ref[:, 0], ref[:, 1] = reach * np.sin(w * t * dt), reach * w * np.cos(w * t * dt)
        feedback = -((state - ref) @ gain) / mj.MUJOCO_GEAR
        return feedback + 0.08 * np.sin(2 * np.pi * freqs * t * dt + phases).sum(1)

    return controller


def prediction_error(params, states, forces, horizon: int) -> float:
    """RMS error of theta (rad) over `horizon`-step open-loop predictions of the model from
    each observed state (every `horizon` steps) under the recorded forces."""
    starts = np.arange(0, forces.shape[1] - horizon + 1, horizon)
    begin = states[:, starts].reshape(-1, 4)
    pushes = np.stack([forces[:, i : i + horizon] for i in starts], 1).reshape(-1, horizon)
    truth = np.stack([states[:, i + 1 : i + 1 + horizon, 2] for i in starts], 1)
    sim = jax.jit(jax.vmap(lambda s, f: simulate(params, s, f)))(begin, pushes)
    errors = np.asarray(sim[..., 2]) - truth.reshape(-1, horizon)
    return float(np.sqrt(np.mean(np.square(errors))))


def run_py(script: str, *args: str) -> float:
    """A cold `python script args` process (its own empty compilation cache); seconds."""
    with tempfile.TemporaryDirectory() as cache:
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, str(ROOT / script), *args, f"cache_dir={cache}"],
            check=True,
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        return time.perf_counter() - start


def overrides(params, randomize: dict | None = None) -> list[str]:
    out = [f"env.overrides.{f}={float(getattr(params, f))!r}" for f in (*FIELDS, "force_max")]
    for name, (low, high) in (randomize or {}).items():
        out.append(f"env.randomize.{name}=[{low!r},{high!r}]")
    return out


def mujoco_steps_per_s(steps: int, num_envs: int = 8) -> float:
    """MuJoCo's InvertedPendulum-v5 through Gymnasium's sync vector API, random actions
    drawn beforehand: env steps per second."""
    import gymnasium as gym

    envs = gym.make_vec(mj.ENV_ID, num_envs=num_envs, vectorization_mode="sync")
    envs.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-3, 3, (1000, num_envs, 1)).astype(np.float32)
    calls = steps // num_envs
    start = time.perf_counter()
    for i in range(calls):
        envs.step(actions[i % 1000])
    seconds = time.perf_counter() - start
    envs.close()
    return calls * num_envs / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true")
    parser.add_argument("--out", default="docs/media/sim2sim")
    parser.add_argument("--seed", type=int, default=0, help="the random seed (recording, training)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _, nominal = rlcart.make(mj.TASK)
    guess = nominal.replace(**ROUGH)
    wrong = nominal.replace(pole_mass=float(nominal.pole_mass) / 2)
    report: dict = {
        "small": args.small,
        "true": combinations(nominal),
        "rough": combinations(guess),
    }

    # 1. Record.
    episodes, steps, held_out = (8, 300, 2) if args.small else (12, 500, 2)
    states, forces, dropped = mj.record(
        excitation(guess, episodes, args.seed), episodes, steps, seed=args.seed
    )
    train_s, train_f = states[:-held_out], forces[:-held_out]
    test_s, test_f = states[-held_out:], forces[-held_out:]
    report["record"] = {"episodes": len(states), "dropped": dropped, "steps": steps}
    print(f"recorded {len(states)} MuJoCo trajectories of {steps} steps ({dropped} ended early)")

    # 2. Identify.
    start = time.perf_counter()
    iterations = 300
    fitted, history = jax.jit(
        lambda o, f: fit(guess, o, f, FIELDS, segment=5, iterations=iterations, method="lbfgs")
    )(train_s, train_f)
    identified = nominal.replace(**{f: float(getattr(fitted, f)) for f in FIELDS})
    report["identify"] = {
        "seconds": time.perf_counter() - start,
        "loss": [float(history[0]), float(history[-1])],
        "fitted": {f: float(getattr(fitted, f)) for f in FIELDS},
        "true": {f: float(getattr(nominal, f)) for f in FIELDS},
        "relative_error": {
            f: float(getattr(fitted, f)) / float(getattr(nominal, f)) - 1 for f in FIELDS
        },
        "combinations": combinations(identified),
    }
    horizon = 25  # one second
    report["prediction_rms_theta"] = {
        name: prediction_error(p, test_s, test_f, horizon)
        for name, p in (("nominal", nominal), ("identified", identified), ("wrong", wrong))
    }
    for f in FIELDS:
        print(
            f"  {f}: fitted {report['identify']['fitted'][f]:.4g}, true "
            f"{report['identify']['true'][f]:.4g} ({report['identify']['relative_error'][f]:+.2%})"
        )
    print(f"held-out 1 s prediction RMS theta: {report['prediction_rms_theta']}")

    # 3. Train, and 4. transfer.
    spread = {"pole_mass": (0.5, 2.0), "cart_mass": (0.7, 1.3)}  # factors of each model's value

    def randomized(params):
        return {
            k: (lo * float(getattr(params, k)), hi * float(getattr(params, k)))
            for k, (lo, hi) in spread.items()
        }

    runs = {
        "identified (APG)": ("apg", identified, None),
        "nominal (APG)": ("apg", nominal, None),
        "randomised (APG)": ("apg", nominal, randomized(nominal)),
        "wrong: pole mass halved (APG)": ("apg", wrong, None),
        "wrong, randomised (APG)": ("apg", wrong, randomized(wrong)),
        "wrong: pole 4x lighter (APG)": (
            "apg",
            nominal.replace(pole_mass=float(nominal.pole_mass) / 4),
            None,
        ),
        "wrong: force 3x weaker (APG)": ("apg", nominal.replace(force_max=100.0), None),
        "identified (SHAC)": ("shac", identified, None),
    }
    if args.small:
        runs = {"identified (APG)": runs["identified (APG)"]}
    size = ["num_envs=256", "eval_envs=256"] if args.small else []
    transfer_episodes = 20 if args.small else 100
    report["runs"] = {}
    with tempfile.TemporaryDirectory() as work:
        for k, (label, (agent, params, ranges)) in enumerate(runs.items()):
            run_dir = Path(work) / f"run{k}"
            train_seconds = run_py(
                "train.py",
                f"agent={agent}",
                f"env={mj.TASK}",
                *overrides(params, ranges),
                *size,
                "stop_when_solved=true",
                "progress=false",
                f"seed={args.seed}",
                f"run_dir={run_dir}",
            )
            summary = json.loads((run_dir / "summary.json").read_text())
            run_py(
                "evaluate.py",
                f"run_dir={run_dir}",
                f"transfer={mj.ENV_ID}",
                f"episodes={transfer_episodes}",
                f"seed={args.seed + 1000}",
            )
            transfer = json.loads((run_dir / "transfer.json").read_text())
            row = {
                "agent": agent,
                "train_process_s": train_seconds,
                "env_steps": summary["env_steps"],
                "solved": summary["solved"],
                "rlcart_success": summary["final_eval"]["success"][0],
                "mujoco_success": transfer["success"][0],
                "mujoco_return_mean": transfer["return_mean"][0],
                "mujoco_max_abs_x": transfer["max_abs_x"][0],
                "episodes": transfer_episodes,
            }
            report["runs"][label] = row
            print(
                f"{label}: trained in {train_seconds:.1f} s ({row['env_steps']:,} steps), MuJoCo "
                f"success {row['mujoco_success']:.2f}, return {row['mujoco_return_mean']:.1f}"
            )
            if label == "identified (APG)":
                _figure(run_dir, out / "mujoco_trajectories.png", 4 if args.small else 8, args.seed)

    # MuJoCo's own env, side by side: 1 M steps (small: 50k, scaled).
    steps = 50_000 if args.small else 1_000_000
    rate = mujoco_steps_per_s(steps)
    report["mujoco_1M_steps_s"] = {"seconds": 1e6 / rate, "measured_steps": steps, "num_envs": 8}
    print(
        f"MuJoCo's vector env (sync, 8 envs): {rate:,.0f} steps/s, 1 M steps in {1e6 / rate:.1f} s"
    )
    written = out / ("sim2sim_small.json" if args.small else "sim2sim.json")
    write_report(written, report)
    print(json.dumps(json.loads(written.read_text())))  # the report, with its provenance


def _figure(run_dir: Path, path: Path, episodes: int, seed: int) -> None:
    """x and theta of the identified model's APG policy over MuJoCo episodes."""
    from matplotlib.figure import Figure

    from agents.training.saved_run import load_run

    trainer, state, _ = load_run(run_dir)
    policy = jax.tree.map(lambda x: x[0], trainer.agent.policy_params(state))
    act = jax.jit(lambda obs: trainer.agent.act(policy, obs, jax.random.key(seed), True))

    def controller(obs, t):
        del t
        return mj.MUJOCO_CTRL_MAX * np.asarray(act(obs.astype(np.float32))).reshape(-1)

    states, _, ended = mj.record(controller, episodes, 1000, seed=seed + 2000)
    fig = Figure(figsize=(10, 4))
    time_axis = np.arange(states.shape[1]) * 0.04
    for ax, (i, name) in zip(
        fig.subplots(1, 2), ((0, "cart position x (m)"), (2, "pole angle theta (rad)")), strict=True
    ):
        ax.plot(time_axis, states[..., i].T, lw=0.8)
        ax.set_xlabel("time in MuJoCo (s)")
        ax.set_ylabel(name)
    fig.suptitle(
        "APG policy trained in rlcart on the identified constants, run in MuJoCo's "
        f"InvertedPendulum-v5\n{len(states)} episodes of 1,000 steps from MuJoCo's resets "
        f"({ended} ended early)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
