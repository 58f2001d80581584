"""The article's figure: how one step of the balance world responds to the force, and how an
H-step rollout responds to each force, the start and the physics.

    python examples/sensitivity.py [--small]
"""

import argparse
import json

import jax.numpy as jnp

import rlcart

parser = argparse.ArgumentParser()
parser.add_argument("--small", action="store_true")
args = parser.parse_args()

_, params = rlcart.make("balance")  # the article's constants: dt 0.01, g 9.81, 0.5 kg, 0.1 kg
state = rlcart.CartPoleState(x=0.0, x_dot=0.0, theta=0.1, theta_dot=0.0)
one = rlcart.step_sensitivity(params, state, 18.0)
print("d next state / d force:", one.force)
print("  x, x_dot > 0: pushing right moves the cart right;")
print("  theta, theta_dot < 0: the cart slides under the pole, which tips back left.")
horizon = 20 if args.small else 100
many = rlcart.rollout_sensitivity(params, state, jnp.zeros(horizon))
print(
    f"d theta after {horizon} steps / d force at step t (t = 0, mid, last):",
    float(many.force.theta[0]),
    float(many.force.theta[horizon // 2]),
    float(many.force.theta[-1]),
)
print("  earlier pushes matter more: the upright pole amplifies them on the way.")
print(
    f"d theta after {horizon} steps / d pole_half_length:",
    float(many.params.theta.pole_half_length),
)
print(
    json.dumps(
        {
            "force_jacobian": [
                float(v)
                for v in (one.force.x, one.force.x_dot, one.force.theta, one.force.theta_dot)
            ],
            "early_vs_late": float(many.force.theta[0] / many.force.theta[-1]),
        }
    )
)
