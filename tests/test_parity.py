"""`cartpole_v1` against Gymnasium's own CartPole-v1, step by step.

Gymnasium runs whole episodes (random actions, and an LQR sign controller that survives to
the 500-step truncation); every step is then re-taken by rlcart from Gymnasium's state, all
at once with `vmap`. Whole episodes can't agree to round-off (the upright pole amplifies
differences by about e^(3.97 t)), single steps must.
"""

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding

import rlcart

# Discrete LQR gain for Gymnasium's model (Q = I, R = 1), u = -K x (tests/test_control.py
# checks it against SciPy's solve_discrete_are).
LQR_K = np.array([-0.91, -2.13, -30.6, -7.84])
STEPS_PER_POLICY = 10_000


def _gymnasium_steps(integrator: str, policy: str, seed: int):
    """Run Gymnasium for STEPS_PER_POLICY steps; per step: state, time, action, next state,
    reward, terminated, truncated."""
    env = gymnasium.make("CartPole-v1")
    env.unwrapped.kinematics_integrator = integrator
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("state", "time", "action", "next", "reward", "term", "trunc")}
    env.reset(seed=seed)
    t, episodes = 0, 0
    while len(rows["action"]) < STEPS_PER_POLICY:
        state = np.array(env.unwrapped.state, dtype=np.float64)
        if policy == "random":
            action = int(rng.integers(2))
        else:
            action = int(-LQR_K @ state > 0)
        _, reward, term, trunc, _ = env.step(action)
        for k, v in zip(
            rows, (state, t, action, env.unwrapped.state, reward, term, trunc), strict=True
        ):
            rows[k].append(np.array(v))
        t += 1
        if term or trunc:
            env.reset(seed=seed + 1 + episodes)
            t, episodes = 0, episodes + 1
    return {k: np.stack(v) for k, v in rows.items()}, episodes


@pytest.fixture(scope="module", params=["euler", "semi-implicit"])
def gym_run(request):
    runs = {p: _gymnasium_steps(request.param, p, seed=seeding.seed(7)) for p in ("random", "lqr")}
    rlcart_integrator = "euler" if request.param == "euler" else "semi_implicit"
    return rlcart_integrator, runs


def _rlcart_steps(integrator, run):
    env, params = rlcart.make("cartpole_v1", integrator=integrator)
    s = run["state"]
    state = rlcart.CartPoleEnvState(
        *(jnp.asarray(s[:, i]) for i in range(4)), jnp.asarray(run["time"], jnp.int32)
    )
    step = jax.jit(jax.vmap(env.transition, in_axes=(0, 0, None)))
    return step(state, jnp.asarray(run["action"], jnp.int32), params)


def _clear_of_the_limits(states: np.ndarray, margin: float) -> np.ndarray:
    """Per state [..., 4]: more than `margin` from CartPole-v1's termination limits."""
    gym_env = gymnasium.make("CartPole-v1").unwrapped
    limits = np.array([gym_env.x_threshold, gym_env.theta_threshold_radians])
    return np.all(np.abs(np.abs(states[:, [0, 2]]) - limits) > margin, axis=1)


@pytest.mark.parametrize("dtype, tol", [("float64", 1e-12), ("float32", 1e-5)])
def test_each_step_matches_gymnasium(gym_run, dtype, tol):
    integrator, runs = gym_run
    truncations = 0
    for policy, (run, episodes) in runs.items():
        with jax.enable_x64(dtype == "float64"):
            nxt, reward, term, trunc = _rlcart_steps(integrator, run)
            ours = np.stack([nxt.x, nxt.x_dot, nxt.theta, nxt.theta_dot], axis=1)
        assert ours.dtype == np.dtype(dtype)
        err = np.abs(ours - run["next"]).max()
        assert err < tol, f"{policy}: max state error {err:.3g} over {len(ours)} steps"
        np.testing.assert_array_equal(np.asarray(reward), run["reward"])
        # Termination compares where the next state lies clear of the limits by more than
        # the tolerance: closer, rounding within it may fall on either side (measured: 15
        # steps of 800,000 lie that close in float32, over 20 seeds).
        clear = _clear_of_the_limits(run["next"], tol)
        assert clear.mean() > 0.99, clear.mean()
        np.testing.assert_array_equal(np.asarray(term)[clear], run["term"][clear])
        np.testing.assert_array_equal(np.asarray(trunc), run["trunc"])
        assert episodes >= 10, f"{policy}: only {episodes} episodes"
        truncations += int(run["trunc"].sum())
    assert truncations >= 10, "the stabilising controller should reach the 500-step limit"


def test_time_limit_and_reset_distribution():
    env, params = rlcart.make("cartpole_v1")
    gym_env = gymnasium.make("CartPole-v1")
    assert params.max_steps == gym_env.spec.max_episode_steps == 500
    assert params.theta_limit == gym_env.unwrapped.theta_threshold_radians
    assert params.x_limit == gym_env.unwrapped.x_threshold
    assert params.force_max == gym_env.unwrapped.force_mag
    assert params.dt == gym_env.unwrapped.tau
    keys = jax.random.split(seeding.key(0), 4096)
    obs, _ = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    assert np.all(np.abs(np.asarray(obs)) <= 0.05)
    np.testing.assert_allclose(np.asarray(obs).mean(0), 0.0, atol=0.003)
    np.testing.assert_allclose(np.asarray(obs).std(0), 0.1 / np.sqrt(12), rtol=0.05)
