"""Control through the differentiable step: the article's open-loop problem, LQR, and MPC.

python examples/control.py [--small] [--swingup] [--seed 0]
"""

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

import rlcart

parser = argparse.ArgumentParser()
parser.add_argument("--small", action="store_true")
parser.add_argument("--swingup", action="store_true", help="also MPC on swingup (slower)")
parser.add_argument(
    "--seed", type=int, default=0, help="the random seed (keys seed, seed + 1, ...)"
)
args = parser.parse_args()
num_envs, steps = (8, 200) if args.small else (64, 500)

# 1. Open loop: the article's trajectory loss from theta0 = 0.1, forces within +-18 N.
_, params = rlcart.make("balance")
start = rlcart.CartPoleState(x=0.0, x_dot=0.0, theta=0.1, theta_dot=0.0)
forces, history = jax.jit(lambda s: rlcart.optimize_forces(params, s, iterations=1000))(start)
drop = 1 - float(history[-1] / history[0])
print(
    f"open loop: article loss {float(history[0]):.4f} -> {float(history[-1]):.4f} "
    f"({drop:.1%} lower), max |force| {float(jnp.abs(forces).max()):.1f} N"
)

# The bound: on the linearised model with no force limit at all, the same loss is a least-
# squares problem in the forces; its exact optimum bounds what any force sequence can do.
a, b = (np.asarray(m, np.float64) for m in rlcart.linearize(params))
x0, weights = np.array([0.0, 0.0, 0.1, 0.0]), np.sqrt([0.1, 0.0, 1.0, 0.0])
free = np.stack([np.linalg.matrix_power(a, t + 1) @ x0 for t in range(100)]) * weights
response = np.zeros((100, 4, 100))
for t in range(100):
    for k in range(t + 1):
        response[t, :, k] = (np.linalg.matrix_power(a, t - k) @ b)[:, 0] * weights
best, *_ = np.linalg.lstsq(response.reshape(-1, 100), -free.reshape(-1), rcond=None)
bound = 1 - np.mean(np.sum((free + response @ best) ** 2, 1)) / np.mean(np.sum(free**2, 1))
print(
    f"  the linearised model's unconstrained optimum is {bound:.1%} lower "
    f"(peak force {np.abs(best).max():.0f} N): 90% is out of reach for this loss"
)

# 2. LQR about upright (Q = I, R = 1) for Gymnasium's model, and for the article's world.
_, gym_params = rlcart.make("cartpole_v1")
print("LQR gain, Gymnasium's model:", rlcart.lqr(gym_params).gain[0])
controller = rlcart.lqr(params)

# 3. MPC and LQR from balance's reset distribution, in VecEnv rollouts.
venv, params = rlcart.make_vec("balance", num_envs)
_, vstate = venv.reset(jax.random.key(args.seed), params)
mpc = rlcart.MPC()


@jax.jit
def survive(env_state):
    def body(carry, _):
        env_state, plans, alive, cost = carry
        force, plans = jax.vmap(lambda s, p: mpc.act(params, s, p))(env_state, plans)
        nxt, _, term, _ = venv.transition(env_state, force / params.force_max, params)
        cost = cost + nxt.theta**2
        return (nxt, plans, alive & ~term, cost), None

    carry = (
        env_state,
        jnp.zeros((num_envs, mpc.horizon)),
        jnp.ones(num_envs, bool),
        jnp.zeros(num_envs),
    )
    (_, _, alive, cost), _ = jax.lax.scan(body, carry, None, length=steps)
    return alive.mean(), cost.mean()


mpc_alive, mpc_cost = survive(vstate.env)
print(f"MPC: {float(mpc_alive):.0%} of {num_envs} envs balanced for {steps} steps")
results = {
    "open_loop_drop": drop,
    "unconstrained_linear_bound": float(bound),
    "lqr_gain": [float(k) for k in controller.gain[0]],
    "mpc_alive": float(mpc_alive),
}

if args.swingup:  # 4. MPC on swingup: 75-step (1.25 s) plans, 30 Adam steps per env step.
    swing_envs = 4 if args.small else 16
    venv, params = rlcart.make_vec("swingup", swing_envs)
    _, vstate = venv.reset(jax.random.key(args.seed + 1), params)

    def swingup_cost(t, forces):
        # The task's cost with the wrapped theta^2 replaced by 4 (1 - cos theta): smooth
        # everywhere (the wrap jumps at the bottom) and with a gradient that grows as the
        # pole rises, which is where the plan has to be right.
        del forces
        angle = 4 * (1 - jnp.cos(t.theta))
        return jnp.sum(angle + 0.1 * t.theta_dot**2 + 0.05 * t.x**2 + 0.1 * t.x_dot**2)

    swing = rlcart.MPC(horizon=75, iterations=30, learning_rate=0.1, cost=swingup_cost)

    @jax.jit
    def episode(env_state):
        def body(carry, _):
            env_state, plans, total = carry
            force, plans = jax.vmap(lambda s, p: swing.act(params, s, p))(env_state, plans)
            nxt, reward, _, _ = venv.transition(env_state, force / params.force_max, params)
            return (nxt, plans, total + reward), jnp.cos(nxt.theta)

        carry = (env_state, jnp.zeros((swing_envs, swing.horizon)), jnp.zeros(swing_envs))
        (_, _, total), cos = jax.lax.scan(body, carry, None, length=params.max_steps)
        return total, (cos[-40:] > 0.95).all(0)

    total, up = episode(vstate.env)
    print(
        f"swing-up MPC: mean return {float(total.mean()):.0f} (energy pumping, Astrom & Furuta "
        f"2000, + LQR about -450, doing nothing about -1950); up for the last 40 steps in "
        f"{float(up.mean()):.0%} of {swing_envs} starts"
    )
    results.update(swingup_return=float(total.mean()), swingup_up=float(up.mean()))
print(json.dumps(results))
