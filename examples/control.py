"""Control through the differentiable step: the seed's open-loop problem, LQR, and MPC.

python examples/control.py [--small]
"""

import argparse
import json

import jax
import jax.numpy as jnp

import rlcart

parser = argparse.ArgumentParser()
parser.add_argument("--small", action="store_true")
args = parser.parse_args()
num_envs, steps = (8, 200) if args.small else (64, 500)

# 1. Open loop: the seed's trajectory loss from theta0 = 0.1, forces within +-18 N.
_, params = rlcart.make("balance")
start = rlcart.CartPoleState(x=0.0, x_dot=0.0, theta=0.1, theta_dot=0.0)
forces, history = jax.jit(lambda s: rlcart.optimize_forces(params, s, iterations=1000))(start)
drop = 1 - float(history[-1] / history[0])
print(
    f"open loop: seed loss {float(history[0]):.4f} -> {float(history[-1]):.4f} "
    f"({drop:.1%} lower), max |force| {float(jnp.abs(forces).max()):.1f} N"
)

# 2. LQR about upright (Q = I, R = 1) for Gymnasium's model, and for the seed's world.
_, gym_params = rlcart.make("cartpole_v1")
print("LQR gain, Gymnasium's model:", rlcart.lqr(gym_params).gain[0])
controller = rlcart.lqr(params)

# 3. MPC and LQR from balance's reset distribution, in VecEnv rollouts.
venv, params = rlcart.make_vec("balance", num_envs)
_, vstate = venv.reset(jax.random.key(0), params)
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
print(
    json.dumps(
        {
            "open_loop_drop": drop,
            "lqr_gain": [float(k) for k in controller.gain[0]],
            "mpc_alive": float(mpc_alive),
        }
    )
)
