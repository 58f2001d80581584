"""Simulator throughput: rlcart against Gymnasium's CartPoleVectorEnv and gymnax.

Every row is an auto-resetting rollout of `--steps` steps of CartPole-v1 physics under the
same cheap closed-loop policy, written the way each library's users write it:

  rlcart VecEnv      the documented fast path: `VecEnv.step` in `lax.scan`, one device
                     (on a CPU, `rlcart.native`'s one-kernel step of CartPole-v1)
  rlcart VecEnv/all  the same with `devices="all"` after `rlcart.use_cpu_cores()`: one
                     slice of the batch per core (the README's fast path on a CPU)
  rlcart VecEnv/jax  one device with `native=False`: XLA's compilation of the JAX step
  rlcart rollout     `VecEnv.rollout` (the per-step sums), one device and `/all`
  rlcart vmap(step)  `jax.vmap(env.step)` with one key per env per step (gymnax style)
  gymnax             `jax.vmap(env.step)` of gymnax's CartPole-v1, one key per env per step
  gymnasium          `gymnasium.make_vec("CartPole-v1", vectorization_mode="vector_entry_point")`

`rlcart.use_cpu_cores()` runs first, so every row (gymnax's subprocess too, which inherits
XLA_FLAGS) has XLA's CPU multi-output fusion; `--no-fusion` runs them all without it.
Compile time is measured apart (`jit(...).lower(...).compile()`); each timed run calls the
compiled function and `block_until_ready`s the final state and the summed rewards it
returns, so nothing is optimised away. Figures are medians of `--repeats` runs; the rows of
one policy and size take turns, one timed run each per round after at least `--lead-s`
(0.05 s, at least one run) of untimed runs of the same row (`interleaved`), so that the
ratios between them compare runs made side by side (gymnax's row runs apart, in its own
process, its runs back to back), and the JSON keeps every timed run's time (`run_s_all`).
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
import dataclasses
import json
import subprocess
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from machine_info import machine, write_report
from rollouts import policy, prepare_jax, summarise, vmapped_rollout

import rlcart

CORES = 1  # CPU devices, set by main() through rlcart.use_cpu_cores() before JAX starts
FUSION = True  # XLA's multi-output fusion (main(): off with --no-fusion)


def rlcart_vec(num_envs, steps, pol, devices=None, reduce="acc", native=True):
    if devices == "all" and num_envs % CORES:
        devices = None  # a batch smaller than the core count runs on one device
    venv, params = rlcart.make_vec("cartpole_v1", num_envs, devices=devices)
    venv = dataclasses.replace(venv, native=native)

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


def rlcart_vmap(num_envs, steps, pol):
    return vmapped_rollout(*rlcart.make("cartpole_v1"), num_envs, steps, pol)


def prepare_gymnasium(num_envs, steps, pol):
    """(once, info) for Gymnasium's vector env: `once()` resets it (a new seed each run) and
    times `steps` steps of `pol` in NumPy -> (seconds, episodes)."""
    import gymnasium

    env = gymnasium.make_vec(
        "CartPole-v1", num_envs=num_envs, vectorization_mode="vector_entry_point"
    )
    seeds = iter(range(1 << 30))

    def once():
        obs, _ = env.reset(seed=next(seeds))
        episodes, total = 0, 0.0
        start = time.perf_counter()
        for _ in range(steps):
            obs, reward, term, trunc, _ = env.step(policy(pol, obs, np))
            total += reward.sum()
            episodes += int((term | trunc).sum())
        return time.perf_counter() - start, float(episodes)

    return once, {"compile_s": 0.0}


ANCHOR_PYTHON: str | None = None  # --anchor-python: the anchors' environment


def bench_gymnax(num_envs, steps, pol, repeats) -> dict | None:
    """gymnax's row, in the anchors' own environment (a subprocess of ANCHOR_PYTHON); None
    (the row left out) without one."""
    if ANCHOR_PYTHON is None:
        return None
    cmd = [ANCHOR_PYTHON, str(Path(__file__).with_name("gymnax_rollout.py"))]
    cmd += [str(num_envs), str(steps), pol, str(repeats)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _all_devices(reduce):
    return lambda n, s, p: rlcart_vec(n, s, p, devices="all", reduce=reduce)


def _one_device(reduce, native=True):
    return lambda n, s, p: rlcart_vec(n, s, p, reduce=reduce, native=native)


# Each row's (once, info) maker (`rollouts.prepare_jax`): compiled and warmed up, then its
# timed runs interleaved with the other rows' of the same policy and size (`interleaved`).
PREPARE = {
    "rlcart VecEnv/all": lambda n, s, p, red: prepare_jax(_all_devices(red), n, s, p),
    "rlcart rollout/all": lambda n, s, p, red: prepare_jax(_all_devices("rollout"), n, s, p),
    "rlcart rollout": lambda n, s, p, red: prepare_jax(_one_device("rollout"), n, s, p),
    "rlcart VecEnv": lambda n, s, p, red: prepare_jax(_one_device(red), n, s, p),
    "rlcart VecEnv/jax": lambda n, s, p, red: prepare_jax(_one_device(red, False), n, s, p),
    "rlcart vmap(step)": lambda n, s, p, red: prepare_jax(rlcart_vmap, n, s, p),
    "gymnasium": lambda n, s, p, red: prepare_gymnasium(n, s, p),
}
IMPLS = [*PREPARE, "gymnax"]  # gymnax: all its runs in its own process (`bench_gymnax`)


def interleaved(impls, num_envs, steps, pol, repeats, reduce, lead_s) -> dict:
    """{impl: row} for the in-process `impls` of one policy and size: each compiled and
    warmed up first, then `repeats` rounds in which each runs untimed, again and again for
    at least `lead_s` seconds (at least once), and then once more, timed: a run as in a
    loop that calls it again and again, not one after another row's run left a core idle.
    The order rotates by one every round, so that a slow stretch of a shared machine falls
    on every row alike and the ratios between rows compare runs made side by side."""
    prepared = {impl: PREPARE[impl](num_envs, steps, pol, reduce) for impl in impls}
    runs = {impl: [] for impl in impls}
    for r in range(repeats if impls else 0):  # none: only gymnax's row, run apart
        for impl in impls[r % len(impls) :] + impls[: r % len(impls)]:
            once = prepared[impl][0]
            start = time.perf_counter()
            once()  # the lead-in, not timed
            while time.perf_counter() - start < lead_s:
                once()
            runs[impl].append(once())
    return {impl: prepared[impl][1] | summarise(runs[impl]) for impl in impls}


# Rows each reduction runs: the per-env-accumulator table has every library; the per-step
# sums compare rlcart's two ways on all devices with the same two on one device (and
# Gymnasium, which sums on the host either way).
PER_REDUCE = {
    "acc": (
        "rlcart VecEnv/all",
        "rlcart VecEnv",
        "rlcart VecEnv/jax",
        "rlcart vmap(step)",
        "gymnax",
        "gymnasium",
    ),
    "sum": (
        "rlcart VecEnv/all",
        "rlcart rollout/all",
        "rlcart VecEnv",
        "rlcart rollout",
        "gymnasium",
    ),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096, 16384])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument(
        "--lead-s",
        type=float,
        default=0.05,
        help="seconds of untimed runs of a row before each of its timed runs (at least one)",
    )
    parser.add_argument(
        "--policies", nargs="+", default=["lqr", "lean_rate", "naive", "two_obs", "right"]
    )
    parser.add_argument("--reduce", nargs="+", default=["acc", "sum"], choices=list(PER_REDUCE))
    parser.add_argument("--impls", nargs="+", default=IMPLS, choices=IMPLS)
    parser.add_argument("--out", default="bench/results/sim_throughput.json")
    parser.add_argument(
        "--no-fusion",
        action="store_true",
        help="use_cpu_cores(multi_output_fusion=False): XLA's default CPU fusion, for comparison",
    )
    parser.add_argument(
        "--anchor-python",
        default=None,
        help="the anchors' environment's python (gymnax): `make bench` builds .venv-anchors",
    )
    args = parser.parse_args()
    if not args.lead_s >= 0:
        parser.error(f"--lead-s={args.lead_s!r} is invalid; expected seconds >= 0")
    global ANCHOR_PYTHON, CORES, FUSION
    ANCHOR_PYTHON = args.anchor_python
    # Before JAX starts: one CPU device per core, and XLA's multi-output fusion for every
    # row (the gymnax subprocess inherits the same XLA_FLAGS) unless --no-fusion.
    FUSION = not args.no_fusion
    CORES = rlcart.use_cpu_cores(multi_output_fusion=FUSION)

    rows = []
    for red in args.reduce:
        for pol in args.policies:
            for n in args.sizes:
                impls = [impl for impl in args.impls if impl in PER_REDUCE[red]]
                results = interleaved(
                    [impl for impl in impls if impl in PREPARE],
                    n,
                    args.steps,
                    pol,
                    args.repeats,
                    red,
                    args.lead_s,
                )
                if "gymnax" in impls:
                    results["gymnax"] = bench_gymnax(n, args.steps, pol, args.repeats)
                for impl in impls:
                    result = results[impl]
                    if result is None:  # no anchors' environment given: no gymnax row
                        continue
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
    report = {
        "machine": machine(cpu_cores_as_devices=CORES),
        "multi_output_fusion": FUSION,
        "args": vars(args),
        "rows": rows,
    }
    write_report(Path(args.out), report)


def _print_table(rows) -> None:
    print(
        f"\nM env-steps/s (median), auto-reset; rlcart = VecEnv over {CORES} CPU cores, "
        f"1 dev = one device; multi-output fusion {'on' if FUSION else 'off'}; ratios against "
        "the anchors in the same run"
    )
    keyed = {(r["reduce"], r["policy"], r["num_envs"], r["impl"]): r for r in rows}
    fmt = lambda r: f"{r['msteps_per_s']:9.2f}" if r else f"{'-':>9s}"
    ratio = lambda a, b: f"{a['msteps_per_s'] / b['msteps_per_s']:.1f}x" if a and b else "-"
    print(
        f"{'reduce':6s} {'policy':9s} {'envs':>6s} {'rlcart':>9s} {'rollout':>9s} "
        f"{'1 dev':>9s} {'roll 1dev':>9s} {'1 dev jax':>9s} {'vmap':>9s} {'gymnax':>9s} "
        f"{'gymnasium':>9s} {'x gymnasium':>11s} "
        f"{'all/1dev':>8s} {'ep. len':>7s} {'kernels':>7s}"
    )
    for red, pol, n in sorted({(r["reduce"], r["policy"], r["num_envs"]) for r in rows}):
        get = lambda impl, red=red, pol=pol, n=n: keyed.get((red, pol, n, impl))
        ours, roll, one = get("rlcart VecEnv/all"), get("rlcart rollout/all"), get("rlcart VecEnv")
        vm, gx, gy = get("rlcart vmap(step)"), get("gymnax"), get("gymnasium")
        jx, roll1 = get("rlcart VecEnv/jax"), get("rlcart rollout")
        best = roll if red == "sum" and roll else ours
        # against the faster of the one-device ways (scan around step, rollout)
        base = max((r for r in (one, roll1) if r), key=lambda r: r["msteps_per_s"], default=None)
        ep = f"{n * best['steps'] / max(best['episodes'], 1):.1f}" if best else "-"
        kernels = "/".join(str(r["kernels_per_step"]) for r in (one, roll1) if r) or "-"
        print(
            f"{red:6s} {pol:9s} {n:6d} {fmt(ours)} {fmt(roll)} {fmt(one)} {fmt(roll1)} "
            f"{fmt(jx)} {fmt(vm)} {fmt(gx)} "
            f"{fmt(gy)} {ratio(best, gy):>11s} {ratio(best, base):>8s} {ep:>7s} {kernels:>7}"
        )
    print(
        "all/1dev: against the faster one-device row. kernels: per step of the one-device "
        "loop (fusions, copies, conditionals and custom calls in its body; sum rows: scan "
        "around step / rollout). The issue's hand-vectorised C runs about 1,100 M steps/s "
        "on one core."
    )


if __name__ == "__main__":
    main()
