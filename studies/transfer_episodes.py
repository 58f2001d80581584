"""Episode by episode: does a double-pendulum policy fail the same MuJoCo starts in rlcart?

For a train.py run of `inverted_double_pendulum_v5`, the policy (its last checkpoint,
member 0, deterministic) runs the episodes of `evaluate.py transfer=InvertedDoublePendulum-v5`
(Gymnasium's InvertedDoublePendulum-v5, seeds 0 .. episodes - 1) in MuJoCo, and from the
very same starts (MuJoCo's qpos and qvel after each reset) in rlcart's env, float32 and
float64, for 1,000 steps. It prints the episodes that end early in each and writes them as
JSON, with the run's agent and seed and MuJoCo's mean return, success and largest |x| (what
`evaluate.py transfer=...` reports). Where the lists agree, a shortfall in MuJoCo is the
policy's, not the simulator's.
With `--rate N` it also runs the policy from N of rlcart's own starts (MuJoCo's reset
distribution) and reports the fraction that end early: the failure rate that 100 MuJoCo
episodes sample.

    python studies/transfer_episodes.py RUN_DIR [RUN_DIR ...] [--episodes 100] [--rate 8192]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import rlcart
from agents.training.saved_run import load_run
from rlcart.adapters.mujoco import DOUBLE_ENV_ID, run_policy
from rlcart.systems import double_pendulum as dp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # bench/machine_info.py
from machine_info import machine, write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def mujoco_starts(episodes: int):
    """(q0, v0) [episodes, 3]: MuJoCo's states after the resets of run_policy's episodes
    (Gymnasium seeds 0, 1, ..., as its vector env seeds them)."""
    import gymnasium

    env = gymnasium.make(DOUBLE_ENV_ID)
    starts = []
    for seed in range(episodes):
        env.reset(seed=seed)
        starts.append((env.unwrapped.data.qpos.copy(), env.unwrapped.data.qvel.copy()))
    env.close()
    return np.stack([q for q, _ in starts]), np.stack([v for _, v in starts])


def rlcart_episodes(act, q0, v0, dtype) -> np.ndarray:
    """Episode lengths [episodes] of 1,000-step rollouts in rlcart from (q0, v0)."""
    venv, params = rlcart.make_vec("inverted_double_pendulum_v5", len(q0))
    params = jax.tree.map(lambda leaf: jnp.asarray(leaf, dtype), params)
    physical = dp.DoublePendulumState.at(jnp.asarray(q0, dtype), jnp.asarray(v0, dtype))
    start = dp.DoublePendulumEnvState.from_physics(physical)
    policy = lambda obs: act(obs.astype(jnp.float32))
    _, trajectory = rlcart.policy_rollout(venv, params, policy, start, params.max_steps)
    return np.asarray(trajectory.episode_length())


def failure_rate(act, starts: int, chunk: int = 4096) -> float:
    """The fraction of `starts` episodes from rlcart's reset (keys 100, 101, ...) that end
    before 1,000 steps."""
    venv, params = rlcart.make_vec("inverted_double_pendulum_v5", chunk)
    ended = []
    for i in range(-(-starts // chunk)):
        _, state = venv.reset(jax.random.key(100 + i), params)
        _, trajectory = rlcart.policy_rollout(venv, params, act, state.env, params.max_steps)
        ended.append(np.asarray(trajectory.episode_length()) < params.max_steps)
    return float(np.concatenate(ended)[:starts].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--rate", type=int, default=0, help="also this many rlcart starts")
    parser.add_argument("--out", default="studies/results/transfer_episodes.json")
    args = parser.parse_args()
    rows = {}
    for run_dir in args.run_dirs:
        trainer, state, _ = load_run(run_dir)
        policy_params = jax.tree.map(lambda x: x[0], trainer.agent.policy_params(state))
        act_fn = jax.jit(trainer.agent.act, static_argnums=3)
        key = jax.random.key(0)

        def act(obs, act_fn=act_fn, policy_params=policy_params, key=key):
            return act_fn(policy_params, obs, key, True)

        found = run_policy(act, args.episodes, 0, DOUBLE_ENV_ID)
        lengths = np.asarray(found["lengths"])
        q0, v0 = mujoco_starts(args.episodes)
        row = {"agent": trainer.spec.name, "seed": trainer.config.seed}
        # What evaluate.py transfer=InvertedDoublePendulum-v5 reports: MuJoCo's own returns.
        row |= {"mujoco return_mean": found["return_mean"], "mujoco success": found["success"]}
        row["mujoco max_abs_x"] = found["max_abs_x_max"]
        row["mujoco"] = np.flatnonzero(lengths < 1000).tolist()
        row["rlcart float32"] = np.flatnonzero(rlcart_episodes(act, q0, v0, jnp.float32) < 1000)
        with jax.enable_x64(True):  # the physics in float64; the policy as trained
            row["rlcart float64"] = np.flatnonzero(rlcart_episodes(act, q0, v0, jnp.float64) < 1000)
        row = {k: v if np.isscalar(v) else np.asarray(v).tolist() for k, v in row.items()}
        if args.rate:
            row["rlcart failure rate"] = failure_rate(act, args.rate)
        rows[str(run_dir)] = row
        print(f"{run_dir}: episodes ending early: " + "; ".join(f"{k} {v}" for k, v in row.items()))
    report = {"machine": machine(), "episodes": args.episodes, "rate_starts": args.rate}
    write_report(ROOT / args.out, report | {"runs": rows})


if __name__ == "__main__":
    main()
