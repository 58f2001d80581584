"""The rollouts the simulator benchmark times, in a module that needs only jax and numpy:
`bench/sim_throughput.py` imports it, and `bench/gymnax_rollout.py` imports it in the
anchors' own environment (gymnax, which rlcart's environment does not hold)."""

from __future__ import annotations

import re
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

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


def _compile(fn, *args):
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - start


def vmapped_rollout(env, params, num_envs, steps, pol):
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


def kernels_per_step(compiled) -> int:
    """Kernels (fusions, copies, conditionals, custom calls such as rlcart.native's step)
    in the body of the rollout's loop (the while loop with the most iterations) in the
    optimised HLO: what one step runs (a conditional's taken branch adds its own)."""
    text = compiled.as_text()
    loops = re.findall(r"body=(%[\w.\-]+).*?\"known_trip_count\":\{\"n\":\"(\d+)\"", text)
    if not loops:
        return 0
    body = max(loops, key=lambda loop: int(loop[1]))[0]
    start = text.find("\n" + body + " ")
    block = text[start : text.find("\n}", start)]
    ops = ("fusion", "copy", "conditional", "custom-call")
    return sum(block.count(f" {op}(") for op in ops)


def prepare_jax(make_run, num_envs, steps, pol):
    """(once, info): `make_run`'s rollout compiled (`info["compile_s"]`, not timed as a
    run) and run once untimed; `once()` times one more run -> (seconds, episodes)."""
    key = jax.random.key(0)
    compiled, compile_s = _compile(make_run(num_envs, steps, pol), key)
    jax.block_until_ready(compiled(key))  # warm-up run, not timed

    def once():
        start = time.perf_counter()
        _, _, episodes = jax.block_until_ready(compiled(key))
        return time.perf_counter() - start, float(episodes)

    return once, {"compile_s": compile_s, "kernels_per_step": kernels_per_step(compiled)}


def summarise(runs) -> dict:
    """A row's figures from its timed runs [(seconds, episodes)]: the median time, and every
    run's time (`run_s_all`, in the order they ran) so that the spread is on record."""
    times = [seconds for seconds, _ in runs]
    return {"run_s": statistics.median(times), "run_s_all": times, "episodes": runs[-1][1]}


def bench_jax(make_run, num_envs, steps, pol, repeats):
    once, info = prepare_jax(make_run, num_envs, steps, pol)
    return info | summarise([once() for _ in range(repeats)])
