"""The trajectory-optimisation reference on the double swing-up (`double_swingup`): iLQR
(`rlcart.ilqr`) on the task's own cost (minus its reward) over the whole 100-step episode
from each start, the best of a few random initial action sequences, then the plan run
through the env closed loop with its feedback gains (`rlcart.track_plan`). Float64.

Reports each start's return and success (both poles within 0.1 rad of upright for the last
second), beside doing nothing (zero action) from the same starts. With `--warm-start
RUN_DIR`, also iLQR from the same starts with that run's policy's actions from each start
as the initial sequence (and the policy's own return there). With `--runs RUN_DIR ...`
(train.py runs of `double_swingup`), also each policy's return and success over 256 starts
and where it leaves the system over the episode's last second: the median |angle from
upright| of pole 1 and of pole 2 (absolute), and the median |x|; and, in float64 from 32
starts, `rlcart.toolbox.gradient_diagnostics` of the trained policy: the norm of the mean
gradient of the H-step return in its parameters, that gradient's signal-to-noise ratio
across the starts, and the closed loop's finite-time Lyapunov exponent, for H up to the
episode's 100 steps (SHAC's and APG's windows here are 32).

    python studies/double_swingup.py [--starts 8] [--restarts 2] [--iterations 100]
        [--runs RUN_DIR ...] [--warm-start RUN_DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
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
TASK = "double_swingup"


def policy_report(run_dir: Path, starts: int = 256) -> dict:
    """A train.py run's policy (its last checkpoint, deterministic actions) on `starts`
    episodes: return, success and the last second's median angles and cart position, and
    its gradient diagnostics (`diagnose`)."""
    from agents.training.saved_run import load_run, saved_x64

    x64 = saved_x64(run_dir)  # the policy as it trained: float32, or float64 for x64=true
    with jax.enable_x64(x64):
        trainer, state, _ = load_run(run_dir)
    gradients = diagnose(trainer, state)
    with jax.enable_x64(x64):
        policy_params = jax.tree.map(lambda x: x[0], trainer.agent.policy_params(state))

        def act(obs):
            return trainer.agent.act(policy_params, obs, jax.random.key(0), True)

        venv, params = rlcart.make_vec(TASK, starts)
        _, reset = venv.reset(jax.random.key(7), params)
        _, trajectory = jax.jit(
            lambda s: rlcart.policy_rollout(venv, params, act, s, params.max_steps)
        )(reset.env)
        success = rlcart.get_task(TASK).success(params, trajectory.state)
    q = np.asarray(trajectory.state.q[-dp.DOUBLE_SWINGUP_HOLD_STEPS :])
    wrap = lambda a: np.abs((a + np.pi) % (2 * np.pi) - np.pi)  # noqa: E731
    return {
        "run_dir": str(run_dir),
        "agent": json.loads((Path(run_dir) / "config.json").read_text())["agent"]["name"],
        "env_steps": json.loads((Path(run_dir) / "summary.json").read_text())["env_steps"],
        "return_mean": float(trajectory.episode_return().mean()),
        "success": float(np.mean(success)),
        "last_second_median_pole1_angle": float(np.median(wrap(q[..., 1]))),
        "last_second_median_pole2_angle": float(np.median(wrap(q[..., 1] + q[..., 2]))),
        "last_second_median_abs_x": float(np.median(np.abs(q[..., 0]))),
        "gradients": gradients,
    }


DIAGNOSED_HORIZONS = (1, 4, 8, 16, 32, 64, 100)


def _float64_policy(trainer, state):
    """(member 0's policy parameters in float64, policy(params, obs) -> its deterministic
    action) of a loaded run."""
    params = jax.tree.map(
        lambda x: jnp.asarray(x[0], jnp.float64), trainer.agent.policy_params(state)
    )

    def policy(p, obs):
        return trainer.agent.act(p, obs, jax.random.key(0), True)

    return params, policy


def _tracked(env, params, plans, states, rewards, iterations) -> dict:
    """Return, success and passing upright of iLQR plans tracked from their starts
    (`states` [N, T, ...], `rewards` [N, T]), and the median cost per iteration."""
    by_time = jax.tree.map(lambda leaf: jnp.swapaxes(leaf, 0, 1), states)
    returns = np.asarray(rewards.sum(-1))
    return {
        "return_mean": float(returns.mean()),
        "returns": returns.round(2).tolist(),
        "success": float(np.mean(env.task.success(params, by_time))),
        "ever_upright": float(np.asarray(dp.upright(states.q)).any(1).mean()),  # both up once
        "cost_history_median": np.median(np.asarray(plans.costs), 0)[:: max(1, iterations // 10)]
        .round(2)
        .tolist(),
    }


def diagnose(trainer, state, starts: int = 32) -> dict:
    """gradient_diagnostics of a run's trained policy on the swing-up, float64."""
    from rlcart.toolbox.diagnostics import gradient_diagnostics

    policy_params, policy = _float64_policy(trainer, state)
    venv, params = rlcart.make_vec(TASK, starts)
    out = gradient_diagnostics(
        venv, params, policy, policy_params, jax.random.key(3), DIAGNOSED_HORIZONS
    )
    dt = float(params.dt)
    return {
        str(h): {
            "grad_norm": float(v["grad_norm"]),
            "snr": float(v["snr"]),
            "lyapunov_per_s": float(np.log(v["jacobian_norm"]) / (h * dt)),
        }
        for h, v in out.items()
    }


def warm_started(run_dir, env, params, step, cost, starts, x0, iterations, run) -> dict:
    """iLQR from each start with a trained policy's closed-loop actions from that start
    as the initial sequence (float64), tracked with its gains: the policy's return and
    success on those starts, and the plan's."""
    from agents.training.saved_run import load_run, saved_x64

    with jax.enable_x64(saved_x64(run_dir)):  # the policy as it trained
        trainer, state, _ = load_run(run_dir)
    policy_params, policy = _float64_policy(trainer, state)
    act = lambda obs: policy(policy_params, obs)  # noqa: E731
    venv = rlcart.VecEnv(env, x0.shape[0])
    begin = env.system.state_cls.from_physics(starts)
    rollout = jax.jit(lambda s: rlcart.policy_rollout(venv, params, act, s, params.max_steps))
    _, trajectory = rollout(begin)
    actions = jnp.swapaxes(trajectory.action.reshape(params.max_steps, -1), 0, 1)  # [N, T]
    began = time.perf_counter()
    plans = jax.block_until_ready(
        jax.jit(jax.vmap(lambda x, u: rlcart.ilqr(step, cost, x, u, iterations=iterations)))(
            x0, actions
        )
    )
    wall = time.perf_counter() - began
    states, rewards = jax.jit(jax.vmap(run))(plans, starts)
    return {
        "run_dir": str(run_dir),
        "policy_return_mean": float(trajectory.episode_return().mean()),
        "policy_success": float(np.mean(env.task.success(params, trajectory.state))),
        **_tracked(env, params, plans, states, rewards, iterations),
        "wall_s_compile_included": round(wall, 1),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--starts", type=int, default=8)
    parser.add_argument("--restarts", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--init-scale", type=float, default=0.3)
    parser.add_argument("--runs", type=Path, nargs="*", default=[])
    parser.add_argument(
        "--warm-start",
        type=Path,
        default=None,
        help="a train.py run of double_swingup: also iLQR from its policy's actions",
    )
    parser.add_argument("--out", type=Path, default=ROOT / "studies/results/double_swingup.json")
    args = parser.parse_args(argv)

    env, params = rlcart.make(TASK)
    step = rlcart.vector_step(env, params)

    def cost(x, u):
        del u
        return -dp.swingup_reward(params, None, None, dp.DoublePendulumState.at(x[:3], x[3:]))

    keys = jax.random.split(jax.random.key(0), args.starts)
    starts = jax.vmap(lambda k: env.task.sample_start(k, params))(keys)
    x0 = jax.vmap(env.system.vector)(starts)
    horizon = params.max_steps
    inits = args.init_scale * jax.random.normal(jax.random.key(1), (args.restarts, horizon))

    def plan_one(x, init):
        return rlcart.ilqr(step, cost, x, init, iterations=args.iterations)

    solve = jax.jit(jax.vmap(jax.vmap(plan_one, (None, 0)), (0, None)))
    began = time.perf_counter()
    plans = jax.block_until_ready(solve(x0, inits))
    wall = time.perf_counter() - began
    best = jnp.argmin(plans.costs[:, :, -1], 1)
    plans = jax.tree.map(lambda leaf: leaf[jnp.arange(args.starts), best], plans)

    def run(plan, start):
        return rlcart.track_plan(env, params, plan, start)

    states, rewards = jax.jit(jax.vmap(run))(plans, starts)

    n = x0.shape[-1]
    zero = rlcart.Plan(
        jnp.zeros((args.starts, horizon)),
        jnp.zeros((args.starts, horizon + 1, n)),
        jnp.zeros((args.starts, horizon, n)),
        jnp.zeros((args.starts, 1)),
    )
    _, idle = jax.jit(jax.vmap(run))(zero, starts)
    result = {
        "task": TASK,
        "starts": args.starts,
        "restarts": args.restarts,
        "iterations": args.iterations,
        "init_scale": args.init_scale,
        **_tracked(env, params, plans, states, rewards, args.iterations),
        "zero_action_return_mean": float(np.asarray(idle.sum(-1)).mean()),
        "largest_abs_x": float(np.abs(np.asarray(states.q[..., 0])).max()),
        "wall_s_compile_included": round(wall, 1),
    }
    print(f"{'':24} {'return':>9} {'success':>8} {'both up once':>13}")
    print(
        f"{'iLQR plan, tracked':24} {result['return_mean']:9.1f} {result['success']:8.2f} "
        f"{result['ever_upright']:13.2f}"
    )
    print(f"{'zero action':24} {result['zero_action_return_mean']:9.1f}")
    if args.warm_start is not None:
        result["warm_start"] = warm_started(
            args.warm_start, env, params, step, cost, starts, x0, args.iterations, run
        )
        w = result["warm_start"]
        print(
            f"{'policy alone':24} {w['policy_return_mean']:9.1f} {w['policy_success']:8.2f}\n"
            f"{'iLQR from its actions':24} {w['return_mean']:9.1f} {w['success']:8.2f} "
            f"{w['ever_upright']:13.2f}"
        )
    policies = [policy_report(run_dir) for run_dir in args.runs]
    for row in policies:
        print(
            f"{row['run_dir']}: return {row['return_mean']:.1f}, success {row['success']:.2f};"
            f" last second: pole 1 {row['last_second_median_pole1_angle']:.2f} rad, pole 2 "
            f"{row['last_second_median_pole2_angle']:.2f} rad from upright, |x| "
            f"{row['last_second_median_abs_x']:.3f} m"
        )
        for h, g in row["gradients"].items():
            print(
                f"    H {h:>3}: |grad| {g['grad_norm']:.3g}, SNR {g['snr']:.3g}, "
                f"Lyapunov {g['lyapunov_per_s']:+.2f} 1/s"
            )
    write_report(args.out, {"machine": machine(), "result": result, "policies": policies})


if __name__ == "__main__":
    main()
