"""Simulator throughput: rlcart against Gymnasium's CartPoleVectorEnv and gymnax.

Every row is an auto-resetting rollout of `--steps` steps of CartPole-v1 physics under the
same cheap closed-loop policy, written the way each library's users write it:

  rlcart VecEnv      the documented fast path: `VecEnv.step` in `lax.scan`, one device
  rlcart VecEnv/all  the same with `devices="all"` after `rlcart.use_cpu_cores()`: one
                     slice of the batch per core (the README's fast path on a CPU)
  rlcart vmap(step)  `jax.vmap(env.step)` with one key per env per step (gymnax style)
  gymnax             `jax.vmap(env.step)` of gymnax's CartPole-v1, one key per env per step
  gymnasium          `gymnasium.make_vec("CartPole-v1", vectorization_mode="vector_entry_point")`

Compile time is measured apart (`jit(...).lower(...).compile()`); each timed run calls the
compiled function and `block_until_ready`s the final state and the summed rewards it
returns, so nothing is optimised away. Figures are medians of `--repeats` runs.
Policies: `lqr` (sign of an LQR feedback, episodes of 500 steps: resets at the time limit)
and `naive` (push towards the lean, episodes of tens of steps: resets all the time).

    python bench/sim_throughput.py [--sizes 1 64 1024 4096 16384] [--steps 1000]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from machine_info import machine

import rlcart

CORES = rlcart.use_cpu_cores()  # before JAX starts: one CPU device per core

LQR_K = np.array([-0.91, -2.13, -30.6, -7.84])  # Gymnasium's model, Q = I, R = 1


def policy(name: str, obs, xp=jnp):
    """Discrete action [N] from observations [N, 4] (jnp or numpy): four multiply-adds."""
    if name == "lqr":
        u = sum(-LQR_K[i] * obs[:, i] for i in range(4))
        return (u > 0).astype(xp.int32)
    return (obs[:, 2] > 0).astype(xp.int32)


def _timed(fn, *args, repeats):
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def _compile(fn, *args):
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - start


def rlcart_vec(num_envs, steps, pol, devices=None):
    if devices == "all" and num_envs % CORES:
        devices = None  # a batch smaller than the core count runs on one device
    venv, params = rlcart.make_vec("cartpole_v1", num_envs, devices=devices)

    def run(key):
        key, key_reset = jax.random.split(key)
        obs, state = venv.reset(key_reset, params)

        def one_step(carry, _):
            key, obs, state, total, episodes = carry
            key, key_step = jax.random.split(key)
            obs, state, reward, term, trunc, _ = venv.step(
                key_step, state, policy(pol, obs), params
            )
            return (key, obs, state, total + reward, episodes + (term | trunc)), None

        zeros = jnp.zeros(num_envs)
        carry = (key, obs, state, zeros, zeros)
        (_, _, state, total, episodes), _ = jax.lax.scan(one_step, carry, None, length=steps)
        return state, total.sum(), episodes.sum()

    return run


def _vmapped(env, params, num_envs, steps, pol):
    """A gymnax-style rollout: `jax.vmap(env.step)` with one key per env per step."""
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def run(key):
        key, key_reset = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(
            jax.random.split(key_reset, num_envs), params
        )

        def one_step(carry, _):
            key, obs, state, total, episodes = carry
            key, key_step = jax.random.split(key)
            keys = jax.random.split(key_step, num_envs)
            out = step(keys, state, policy(pol, obs), params)
            obs, state, reward = out[:3]
            # rlcart returns (terminated, truncated, info); gymnax 1.0 (done, info).
            done = out[3] | out[4] if len(out) == 6 else out[3]
            return (key, obs, state, total + reward, episodes + done), None

        zeros = jnp.zeros(num_envs)
        carry = (key, obs, state, zeros, zeros)
        (_, _, state, total, episodes), _ = jax.lax.scan(one_step, carry, None, length=steps)
        return state, total.sum(), episodes.sum()

    return run


def rlcart_vmap(num_envs, steps, pol):
    return _vmapped(*rlcart.make("cartpole_v1"), num_envs, steps, pol)


def gymnax_vmap(num_envs, steps, pol):
    import gymnax

    return _vmapped(*gymnax.make("CartPole-v1"), num_envs, steps, pol)


def bench_jax(make_run, num_envs, steps, pol, repeats):
    key = jax.random.key(0)
    compiled, compile_s = _compile(make_run(num_envs, steps, pol), key)
    compiled(key)  # warm-up run, not timed
    seconds, (_, _, episodes) = _timed(compiled, key, repeats=repeats)
    return {"compile_s": compile_s, "run_s": seconds, "episodes": float(episodes)}


def bench_gymnasium(num_envs, steps, pol, repeats):
    import gymnasium

    env = gymnasium.make_vec(
        "CartPole-v1", num_envs=num_envs, vectorization_mode="vector_entry_point"
    )
    times, episodes = [], 0
    for r in range(repeats):
        obs, _ = env.reset(seed=r)
        episodes, total = 0, 0.0
        start = time.perf_counter()
        for _ in range(steps):
            obs, reward, term, trunc, _ = env.step(policy(pol, obs, np))
            total += reward.sum()
            episodes += int((term | trunc).sum())
        times.append(time.perf_counter() - start)
    env.close()
    return {"compile_s": 0.0, "run_s": statistics.median(times), "episodes": float(episodes)}


def _all_devices(n, s, p):
    return rlcart_vec(n, s, p, devices="all")


IMPLS = {
    "rlcart VecEnv/all": lambda n, s, p, r: bench_jax(_all_devices, n, s, p, r),
    "rlcart VecEnv": lambda n, s, p, r: bench_jax(rlcart_vec, n, s, p, r),
    "rlcart vmap(step)": lambda n, s, p, r: bench_jax(rlcart_vmap, n, s, p, r),
    "gymnax": lambda n, s, p, r: bench_jax(gymnax_vmap, n, s, p, r),
    "gymnasium": bench_gymnasium,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096, 16384])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--policies", nargs="+", default=["lqr", "naive"])
    parser.add_argument("--impls", nargs="+", default=list(IMPLS))
    parser.add_argument("--out", default="bench/results/sim_throughput.json")
    args = parser.parse_args()

    rows = []
    for pol in args.policies:
        for n in args.sizes:
            for impl in args.impls:
                result = IMPLS[impl](n, args.steps, pol, args.repeats)
                result.update(
                    impl=impl,
                    policy=pol,
                    num_envs=n,
                    steps=args.steps,
                    msteps_per_s=n * args.steps / result["run_s"] / 1e6,
                )
                rows.append(result)
                print(
                    f"{pol:6s} {n:6d} {impl:18s} {result['msteps_per_s']:9.2f} M steps/s"
                    f"  (compile {result['compile_s']:.2f} s)",
                    flush=True,
                )
    _print_table(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {"machine": machine(cpu_cores_as_devices=CORES), "args": vars(args), "rows": rows},
            indent=2,
        )
    )
    print(f"wrote {out}")


def _print_table(rows) -> None:
    print(
        f"\nM env-steps/s (median), auto-reset; rlcart = VecEnv over {CORES} CPU cores, "
        "1 dev = one device; ratios against the anchors in the same run"
    )
    header = (
        f"{'policy':6s} {'envs':>6s} {'rlcart':>9s} {'1 dev':>9s} {'vmap':>9s} {'gymnax':>9s} "
        f"{'gymnasium':>9s} {'x gymnasium':>11s} {'x gymnax':>8s} {'ep. len':>7s} "
        f"{'compile':>7s}"
    )
    print(header)
    keyed = {(r["policy"], r["num_envs"], r["impl"]): r for r in rows}
    for pol, n in sorted({(r["policy"], r["num_envs"]) for r in rows}):
        get = lambda impl, pol=pol, n=n: keyed.get((pol, n, impl))
        ours, one, vm, gx, gy = (get(i) for i in IMPLS)
        fmt = lambda r: f"{r['msteps_per_s']:9.2f}" if r else f"{'-':>9s}"
        ratio = lambda a, b: f"{a['msteps_per_s'] / b['msteps_per_s']:.1f}x" if a and b else "-"
        ep = f"{n * ours['steps'] / max(ours['episodes'], 1):.0f}" if ours else "-"
        comp = f"{ours['compile_s']:.2f}s" if ours else "-"
        print(
            f"{pol:6s} {n:6d} {fmt(ours)} {fmt(one)} {fmt(vm)} {fmt(gx)} {fmt(gy)} "
            f"{ratio(ours, gy):>11s} {ratio(ours, gx):>8s} {ep:>7s} {comp:>7s}"
        )


if __name__ == "__main__":
    main()
