"""GI-PPO's pieces: the advantages' gradients in the actions against float64 finite
differences (through the simulator, the later actions and the critic, up to a time
limit's reset), and a short learning run on swingup."""

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import seeding

import rlcart
from agents.algorithms.gippo import (
    GIPPOConfig,
    gae,
    make_gippo,
    make_networks,
    rollout,
    window_advantages,
)
from agents.training.cli import compose_config
from agents.training.trainer import run

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_action_gradients_match_finite_differences(x64):
    """dA_t/du_t, each step's advantage against its own pre-tanh action, from one backward
    pass, equals the central difference of A_t in u_t alone, float64, on a 6-step swingup
    window. Its premises, made true: env 0's time limit cuts it at the window's last step
    (its advantages bootstrap from the value of the state the limit cut, and the reset's
    random start, which may lie at the wrap's kink, is never stepped from); every pole
    starts 0.2-0.5 rad from upright, still, so that it stays clear
    of the angle wrap's kink at pi: the largest force (1,000 N) turns it by about 1 rad in
    the window's 0.1 s, whatever the policy's draw (checked)."""
    config = GIPPOConfig(horizon=6, hidden=(8,), critic_minibatches=1, reward_scale=0.01)
    venv, params = rlcart.make_vec("swingup", 4)
    agent = make_gippo(config, venv, params, 10_000)
    f64 = lambda tree: jax.tree.map(lambda x: x.astype(jnp.float64), tree)
    state = agent.init(seeding.key(0))
    env = state.env_state.env
    time = jnp.zeros_like(env.time).at[0].set(params.max_steps - 6)
    env = env.replace(
        x=jnp.zeros(4), x_dot=jnp.zeros(4), theta=0.2 + 0.1 * jnp.arange(4.0),
        theta_dot=jnp.zeros(4), time=time,
    )  # fmt: skip
    state = state.replace(
        actor=f64(state.actor),
        target=f64(state.target),
        env_state=state.env_state.replace(env=env),
        obs=venv.observation(env),
    )
    networks = make_networks(config)
    batch, _, _, raw_obs = jax.jit(lambda s: window_advantages(networks, venv, params, config, s))(
        state
    )
    assert float(raw_obs[..., 3].min()) > math.cos(math.pi - 0.3)  # cos(theta): clear of pi
    noise = batch.noise.reshape(6, 4, 1)

    @jax.jit
    def advantages(shift):
        _, (_, out) = rollout(networks, venv, params, config, state, noise, shift)
        delta, _, done = out[:3]
        return gae(delta, done, config.gamma * config.gae_lambda), done

    zeros = jnp.zeros((6, 4, 1))
    done = np.asarray(advantages(zeros)[1])
    assert done[:, 0].tolist() == [False, False, False, False, False, True], done
    assert not done[:, 1:].any()
    grads = batch.action_grad.reshape(6, 4)
    eps = 1e-6
    for t in range(6):
        for n in range(4):
            up = advantages(zeros.at[t, n, 0].set(eps))[0][t, n]
            down = advantages(zeros.at[t, n, 0].set(-eps))[0][t, n]
            fd = (up - down) / (2 * eps)
            np.testing.assert_allclose(grads[t, n], fd, rtol=1e-5, atol=1e-8, err_msg=(t, n))
    assert float(jnp.abs(grads).min()) > 0


# A short GI-PPO run on swingup (its tuned config: 64 envs x 32-step windows = 2,048 env
# steps per update), 120 updates in 2 chunks of 60.
GIPPO_SMALL = (
    "agent=gippo",
    "env=swingup",
    "total_steps=245_760",
    "log_every=60",
    "eval_envs=256",
    "stop_when_solved=false",
)


def test_gippo_learns_swingup(tmp_path):
    """Doing nothing scores about -1950; 120 GI-PPO updates (0.25 M env steps) bring the
    pole up: over 10 seeds (500-509, vmapped) the final return was -477 to -302 and the
    success 0.957-1.0."""
    cfg = compose_config(CONFIGS, "progress=false", seeding.seed_arg(), *GIPPO_SMALL)
    final = run(cfg, tmp_path / "gippo")["final_eval"]
    assert final["return_mean"][0] > -700 and final["success"][0] > 0.8, final
