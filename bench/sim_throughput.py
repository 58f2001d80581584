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
Policies (deterministic, mean episode length in brackets): `lqr` (sign of an LQR feedback:
500, resets at the time limit), `lean_rate` (theta + 0.3 theta_dot: 500), `naive` (push
towards the lean: 43), `two_obs` (x_dot + theta: about 10, uneven) and `right` (always push
right: 9.4).

Reductions (`--reduce`): `acc` keeps per-env accumulators in the scan and sums them once at
the end; `sum` sums the reward and counts the finished episodes over envs on every step,
as a training loop's logging does. With `devices="all"` the `sum` rows are written twice:
as a scan around `VecEnv.step` (each step's sum meets across devices) and with
`VecEnv.rollout` (the whole loop per device, the per-step sums combined once).

    python bench/sim_throughput.py [--sizes 1 64 1024 4096 16384] [--steps 1000]
"""

from __future__ import annotations

import argparse
import json
import re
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
    """Discrete action [N] from observations [N, 4] (jnp or numpy): a few multiply-adds."""
    if name == "lqr":
        u = sum(-LQR_K[i] * obs[:, i] for i in range(4))
    elif name == "lean_rate":
        u = obs[:, 2] + 0.3 * obs[:, 3]
    elif name == "naive":
        u = obs[:, 2]
    elif name == "two_obs":
        u = obs[:, 1] + obs[:, 2]
    elif name == "right":
        return xp.ones(obs.shape[0], xp.int32)
    else:
        raise ValueError(f"policy={name!r}; expected lqr, lean_rate, naive, two_obs or right")
    return (u > 0).astype(xp.int32)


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


def rlcart_vec(num_envs, steps, pol, devices=None, reduce="acc"):
    if devices == "all" and num_envs % CORES:
        devices = None  # a batch smaller than the core count runs on one device
    venv, params = rlcart.make_vec("cartpole_v1", num_envs, devices=devices)

    def run(key):
        key, key_reset = jax.random.split(key)
        obs, state = venv.reset(key_reset, params)
        if reduce == "rollout":  # the per-step sums per device, combined once
            _, state, sums = venv.rollout(lambda o: policy(pol, o), obs, state, params, steps)
            return state, sums["reward"].sum(), sums["episodes"].sum()

        def one_step(carry, _):
            key, obs, state, total, episodes = carry
            key, key_step = jax.random.split(key)
            obs, state, reward, term, trunc, _ = venv.step(
                key_step, state, policy(pol, obs), params
            )
            if reduce == "sum":  # over envs, every step
                return (
                    key,
                    obs,
                    state,
                    total + reward.sum(),
                    episodes + (term | trunc).sum(),
                ), None
            return (key, obs, state, total + reward, episodes + (term | trunc)), None

        zeros = jnp.zeros(()) if reduce == "sum" else jnp.zeros(num_envs)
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


def kernels_per_step(compiled) -> int:
    """Kernels (fusions, copies, conditionals) in the largest while-loop body of the
    optimised HLO: what one step of the rollout runs (a conditional's taken branch adds
    its own)."""
    text = compiled.as_text()
    counts = []
    for body in set(re.findall(r"body=(%[\w.\-]+)", text)):
        start = text.find("\n" + body + " ")
        block = text[start : text.find("\n}", start)]
        counts.append(sum(block.count(f" {op}(") for op in ("fusion", "copy", "conditional")))
    return max(counts, default=0)


def bench_jax(make_run, num_envs, steps, pol, repeats):
    key = jax.random.key(0)
    compiled, compile_s = _compile(make_run(num_envs, steps, pol), key)
    compiled(key)  # warm-up run, not timed
    seconds, (_, _, episodes) = _timed(compiled, key, repeats=repeats)
    return {
        "compile_s": compile_s,
        "run_s": seconds,
        "episodes": float(episodes),
        "kernels_per_step": kernels_per_step(compiled),
    }


def bench_gymnasium(num_envs, steps, pol, repeats, reduce="acc"):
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


def _all_devices(reduce):
    return lambda n, s, p: rlcart_vec(n, s, p, devices="all", reduce=reduce)


def _one_device(reduce):
    return lambda n, s, p: rlcart_vec(n, s, p, reduce=reduce)


IMPLS = {
    "rlcart VecEnv/all": lambda n, s, p, r, red: bench_jax(_all_devices(red), n, s, p, r),
    "rlcart rollout/all": lambda n, s, p, r, red: bench_jax(_all_devices("rollout"), n, s, p, r),
    "rlcart VecEnv": lambda n, s, p, r, red: bench_jax(_one_device(red), n, s, p, r),
    "rlcart vmap(step)": lambda n, s, p, r, red: bench_jax(rlcart_vmap, n, s, p, r),
    "gymnax": lambda n, s, p, r, red: bench_jax(gymnax_vmap, n, s, p, r),
    "gymnasium": lambda n, s, p, r, red: bench_gymnasium(n, s, p, r),
}
# Rows each reduction runs: the per-env-accumulator table has every library; the per-step
# sums compare rlcart's two ways on all devices with one device (and Gymnasium, which sums
# on the host either way).
PER_REDUCE = {
    "acc": ("rlcart VecEnv/all", "rlcart VecEnv", "rlcart vmap(step)", "gymnax", "gymnasium"),
    "sum": ("rlcart VecEnv/all", "rlcart rollout/all", "rlcart VecEnv", "gymnasium"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096, 16384])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--policies", nargs="+", default=["lqr", "lean_rate", "naive", "two_obs", "right"]
    )
    parser.add_argument("--reduce", nargs="+", default=["acc", "sum"], choices=list(PER_REDUCE))
    parser.add_argument("--impls", nargs="+", default=list(IMPLS))
    parser.add_argument("--out", default="bench/results/sim_throughput.json")
    args = parser.parse_args()

    rows = []
    for red in args.reduce:
        for pol in args.policies:
            for n in args.sizes:
                for impl in args.impls:
                    if impl not in PER_REDUCE[red]:
                        continue
                    result = IMPLS[impl](n, args.steps, pol, args.repeats, red)
                    result.update(
                        impl=impl,
                        policy=pol,
                        reduce=red,
                        num_envs=n,
                        steps=args.steps,
                        msteps_per_s=n * args.steps / result["run_s"] / 1e6,
                    )
                    rows.append(result)
                    print(
                        f"{red:3s} {pol:9s} {n:6d} {impl:18s} {result['msteps_per_s']:9.2f} "
                        f"M steps/s  (compile {result['compile_s']:.2f} s)",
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
    keyed = {(r["reduce"], r["policy"], r["num_envs"], r["impl"]): r for r in rows}
    fmt = lambda r: f"{r['msteps_per_s']:9.2f}" if r else f"{'-':>9s}"
    ratio = lambda a, b: f"{a['msteps_per_s'] / b['msteps_per_s']:.1f}x" if a and b else "-"
    print(
        f"{'reduce':6s} {'policy':9s} {'envs':>6s} {'rlcart':>9s} {'rollout':>9s} "
        f"{'1 dev':>9s} {'vmap':>9s} {'gymnax':>9s} {'gymnasium':>9s} {'x gymnasium':>11s} "
        f"{'all/1dev':>8s} {'ep. len':>7s} {'kernels':>7s}"
    )
    for red, pol, n in sorted({(r["reduce"], r["policy"], r["num_envs"]) for r in rows}):
        get = lambda impl, red=red, pol=pol, n=n: keyed.get((red, pol, n, impl))
        ours, roll, one = get("rlcart VecEnv/all"), get("rlcart rollout/all"), get("rlcart VecEnv")
        vm, gx, gy = get("rlcart vmap(step)"), get("gymnax"), get("gymnasium")
        best = roll if red == "sum" and roll else ours
        ep = f"{n * best['steps'] / max(best['episodes'], 1):.1f}" if best else "-"
        print(
            f"{red:6s} {pol:9s} {n:6d} {fmt(ours)} {fmt(roll)} {fmt(one)} {fmt(vm)} {fmt(gx)} "
            f"{fmt(gy)} {ratio(best, gy):>11s} {ratio(best, one):>8s} {ep:>7s} "
            f"{one['kernels_per_step'] if one else '-':>7}"
        )
    print(
        "kernels: per step of the one-device rollout (fusions, copies, conditionals in the "
        "loop body). The issue's hand-vectorised C runs about 1,100 M steps/s on one core."
    )


if __name__ == "__main__":
    main()
