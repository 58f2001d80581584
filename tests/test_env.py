"""The env API: auto-reset, vmap against loops, the batched fast path, compiles, dtypes,
domain randomisation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from jax.test_util import check_grads

import rlcart

N = 16


def _lqr_action(env, obs):
    """A stabilising feedback for each task's action type (discrete or continuous)."""
    u = obs[..., 0] + 2.0 * obs[..., 1] + 30.0 * obs[..., 2] + 8.0 * obs[..., 3]
    if env.discrete:
        return (u > 0).astype(jnp.int32)
    return jnp.clip(u / 10.0, -1.0, 1.0)


@pytest.fixture(scope="module")
def balance():
    return rlcart.make("balance")


def test_reset_and_step_shapes(balance):
    env, params = balance
    obs, state = env.reset(seeding.key(0), params)
    assert obs.shape == (env.obs_size,) and state.time == 0
    obs, state, reward, term, trunc, info = jax.jit(env.step)(
        seeding.key(1), state, jnp.asarray(0.5), params
    )
    assert obs.shape == (4,) and reward.shape == () and state.time == 1
    assert not term and not trunc
    np.testing.assert_array_equal(info["final_obs"], obs)


def test_auto_reset_keeps_final_obs(balance):
    env, params = balance
    start = (jnp.asarray(v) for v in (0.0, 0.0, 0.205, 2.0))
    state = rlcart.CartPoleEnvState(*start, jnp.asarray(7))
    obs, new, _, term, trunc, info = env.step(seeding.key(3), state, jnp.asarray(0.0), params)
    assert term and not trunc
    assert info["final_obs"][2] > params.theta_limit  # the episode ended there
    assert new.time == 0 and np.all(np.abs(np.asarray(obs)) <= 0.05)  # a fresh start
    # Truncation at max_steps, with the same reset.
    state = rlcart.CartPoleEnvState(*(jnp.asarray(0.0) for _ in range(4)), jnp.asarray(499))
    _, new, _, term, trunc, _ = env.step(seeding.key(3), state, jnp.asarray(0.0), params)
    assert trunc and not term and new.time == 0


def test_vmap_equals_loop_of_single_envs(balance):
    env, params = balance
    keys = jax.random.split(seeding.key(0), N)
    obs, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    step = jax.jit(env.step)
    vstep = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    singles = [jax.tree.map(lambda leaf, i=i: leaf[i], states) for i in range(N)]
    for t in range(30):
        action = jnp.sin(jnp.arange(N) + t)
        step_keys = jax.random.split(seeding.key(t + 1), N)
        obs, states, reward, *_ = vstep(step_keys, states, action, params)
        for i in range(N):
            o, singles[i], r, *_ = step(step_keys[i], singles[i], action[i], params)
            np.testing.assert_allclose(o, obs[i], rtol=1e-6, atol=1e-7)
            np.testing.assert_allclose(r, reward[i], rtol=1e-6, atol=1e-7)


def test_second_call_with_other_parameters_does_not_recompile(balance):
    env, params = balance
    step = jax.jit(env.step)
    _, state = env.reset(seeding.key(0), params)
    step(seeding.key(1), state, jnp.asarray(0.1), params)
    heavier = params.replace(pole_mass=0.3, gravity=9.0, dt=0.02)
    step(seeding.key(1), state, jnp.asarray(0.1), heavier)
    assert step._cache_size() == 1


def _vec_rollout(venv, params, steps, key, policy=_lqr_action):
    @jax.jit
    def run(key):
        key, key_reset = jax.random.split(key)
        obs, state = venv.reset(key_reset, params)

        def body(carry, _):
            key, obs, state = carry
            key, key_step = jax.random.split(key)
            out = venv.step(key_step, state, policy(venv.env, obs), params)
            obs, state, reward, term, trunc, info = out
            return (key, obs, state), (obs, state.env, reward, term | trunc, info["final_obs"])

        return jax.lax.scan(body, (key, obs, state), None, length=steps)[1]

    return run(key)


def test_vec_env_matches_single_env_transitions():
    """Between resets, VecEnv's trajectory is the single env's, env by env."""
    venv, params = rlcart.make_vec("cartpole_v1", N)
    obs, states, reward, done, final_obs = _vec_rollout(venv, params, 200, seeding.key(0))
    transition = jax.jit(jax.vmap(venv.env.transition, in_axes=(0, 0, None)))
    prev = jax.tree.map(lambda leaf: leaf[:-1].reshape(-1), states)
    actions = _lqr_action(venv.env, obs[:-1].reshape(-1, 4))
    nxt, r, term, trunc = transition(prev, actions, params)
    ours = jnp.stack([nxt.x, nxt.x_dot, nxt.theta, nxt.theta_dot], -1)
    np.testing.assert_allclose(ours, final_obs[1:].reshape(-1, 4), rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(term | trunc, done[1:].reshape(-1))


def test_vec_env_resets_are_fresh_and_uniform():
    """Every reset gets its own start (no start is ever reused), from U(-0.05, 0.05)^4,
    including steps where many envs reset at once and the buffer must be refilled."""
    venv, params = rlcart.make_vec("cartpole_v1", 256)
    push_right = lambda env, obs: jnp.ones(obs.shape[0], jnp.int32)  # episodes of ~10 steps
    obs, states, _, done, _ = _vec_rollout(venv, params, 300, seeding.key(1), push_right)
    starts = np.asarray(obs)[np.asarray(done)]
    assert len(starts) > 2000
    assert np.all(np.abs(starts) <= 0.05)
    assert len(np.unique(starts, axis=0)) == len(starts)
    np.testing.assert_allclose(starts.mean(0), 0.0, atol=0.003)
    np.testing.assert_allclose(starts.std(0), 0.1 / np.sqrt(12), rtol=0.05)
    assert np.all(np.asarray(states.time)[np.asarray(done)] == 0)


@pytest.mark.parametrize("native", [True, False])
@pytest.mark.parametrize("stacked", [True, False])
def test_rollout_sums_equal_a_scan_around_step(stacked, native, monkeypatch):
    """`VecEnv.rollout`'s per-step sums, both as one [2] pair per step (float counts, exact
    below 2**24 envs: the native kernel's sums on a CPU, else one [2, n] reduction) and as
    two sums (the fallback for larger batches), equal the sums of a scan around `step`,
    and its last obs that scan's."""
    exact = rlcart.vec._exact_count
    assert exact(jnp.float32, 2**24) and not exact(jnp.float32, 2**24 + 1)
    if not stacked:
        monkeypatch.setattr(rlcart.vec, "_exact_count", lambda dtype, n: False)
    venv, params = rlcart.make_vec("cartpole_v1", 64)
    venv = dataclasses.replace(venv, native=native)
    push_right = lambda env, obs: jnp.ones(obs.shape[0], jnp.int32)  # episodes of ~10 steps
    obs, _, reward, done, _ = _vec_rollout(venv, params, 60, seeding.key(5), push_right)
    key_reset = jax.random.split(seeding.key(5))[1]  # _vec_rollout's reset key
    obs0, state0 = venv.reset(key_reset, params)
    policy = lambda o: push_right(venv.env, o)
    last, _, sums = jax.jit(lambda o, s: venv.rollout(policy, o, s, params, 60))(obs0, state0)
    assert sums["episodes"].dtype == jnp.int32 and int(sums["episodes"].sum()) > 300
    np.testing.assert_array_equal(sums["episodes"], np.asarray(done).sum(1))
    np.testing.assert_allclose(sums["reward"], np.asarray(reward).sum(1))
    np.testing.assert_array_equal(last, obs[-1])


def test_vec_env_with_randomized_params():
    venv, params = rlcart.make_vec("balance", N)
    batch = rlcart.randomize(seeding.key(0), params, {"pole_mass": (0.05, 0.3)}, N)
    assert batch.pole_mass.shape == (N,) and batch.cart_mass.shape == (N,)
    assert np.all(batch.cart_mass == params.cart_mass) and len(np.unique(batch.pole_mass)) == N
    assert np.all((batch.pole_mass >= 0.05) & (batch.pole_mass <= 0.3))
    _, _, reward, *_ = _vec_rollout(venv, batch, 20, seeding.key(2))
    assert np.isfinite(np.asarray(reward)).all()
    # Each env's step equals a single env's step with that env's parameters.
    obs, state = venv.reset(seeding.key(3), batch)
    action = jnp.full((N,), 0.7)
    nxt, *_ = venv.transition(state.env, action, batch)
    for i in (0, 5):
        one = jax.tree.map(lambda leaf, i=i: leaf[i] if jnp.ndim(leaf) else leaf, batch)
        single = jax.tree.map(lambda leaf, i=i: leaf[i], state.env)
        expect, *_ = venv.env.transition(single, action[i], one)
        # float32, batched and single round apart; theta_dot may lie near 0: absolute too
        np.testing.assert_allclose(nxt.theta_dot[i], expect.theta_dot, rtol=1e-6, atol=1e-6)
    step = jax.vmap(venv.env.step, in_axes=(0, 0, 0, 0))
    keys = jax.random.split(seeding.key(4), N)
    out = step(keys, state.env, action, batch)
    assert out[0].shape == (N, 4)


@pytest.mark.parametrize("name", ["balance", "swingup", "cartpole_v1"])
def test_float64_end_to_end(name, x64):
    venv, params = rlcart.make_vec(name, 4)
    obs, _, reward, *_ = _vec_rollout(venv, params, 5, seeding.key(0))
    assert obs.dtype == jnp.float64 and reward.dtype == jnp.float64


def test_swingup_starts_hanging():
    venv, params = rlcart.make_vec("swingup", 512)
    obs, state = venv.reset(seeding.key(0), params)
    theta = np.asarray(state.env.theta)
    assert np.all(np.abs(theta - np.pi) <= np.pi / 2)
    assert obs.shape == (512, 5)
    np.testing.assert_allclose(obs[:, 2], np.sin(theta), atol=1e-6)
    np.testing.assert_allclose(obs[:, 3], np.cos(theta), atol=1e-6)
    _, _, reward, term, trunc, _ = venv.step(seeding.key(1), state, jnp.zeros(512), params)
    assert not np.any(term) and np.all(np.asarray(reward) < -1.0)


def test_swingup_success_means_held_upright_for_the_last_second():
    """Episode k of 240 steps whose last 60 have theta and x set by hand: success only if
    the pole stays within 12 degrees of upright (any whole number of turns) and the cart
    inside the track for all 60; a pole that swings through upright, or hangs, fails."""
    env, params = rlcart.make("swingup")
    steps, last = params.max_steps, 60
    theta = np.full((steps, 6), np.pi)  # hanging before the last second
    x = np.zeros((steps, 6))
    theta[-last:, 0] = 0.1  # held up
    theta[-last:, 1] = 2 * np.pi - 0.2  # held up, one turn on
    theta[-last:, 2] = 0.1
    theta[-30, 2] = 0.3  # falls outside 12 degrees once
    theta[-last:, 3] = 0.1
    x[-1, 3] = 4.1  # leaves the track at the end
    theta[-last:, 4] = np.linspace(-np.pi, np.pi, last)  # swings through upright
    states = rlcart.CartPoleEnvState(
        x=jnp.asarray(x),
        x_dot=jnp.zeros((steps, 6)),
        theta=jnp.asarray(theta),
        theta_dot=jnp.zeros((steps, 6)),
        time=jnp.zeros((steps, 6), jnp.int32),
    )
    got = np.asarray(env.task.success(params, states))
    np.testing.assert_array_equal(got, [True, True, False, False, False, False])


def test_third_party_task_registration():
    base = rlcart.get_task("balance")
    import dataclasses

    task = dataclasses.replace(base, name="balance_short", reward=lambda p, s, f, n: -(n.theta**2))
    rlcart.register(task)
    try:
        assert "balance_short" in rlcart.registered()
        env, params = rlcart.make("balance_short", max_steps=10)
        _, state = env.reset(seeding.key(0), params)
        _, _, reward, *_ = env.step(seeding.key(0), state, jnp.asarray(0.0), params)
        assert reward <= 0.0
        with pytest.raises(ValueError, match="already registered"):
            rlcart.register(task)
    finally:
        rlcart.tasks.unregister("balance_short")
    assert "balance_short" not in rlcart.registered()


# --- policy_rollout ---------------------------------------------------------------------


def _linear_policy(w):
    return lambda obs: jnp.tanh(obs @ w)


def test_policy_rollout_equals_a_loop_of_transitions():
    """Rewards, forces (per-env force_max) and the alive mask through a termination, against
    a Python loop of `venv.transition` and each env's own `task.force`."""
    venv, params = rlcart.make_vec("balance", 4)
    batch = rlcart.randomize(seeding.key(0), params, {"force_max": (10.0, 20.0)}, 4)
    _, vstate = venv.reset(seeding.key(1), batch)
    env = vstate.env  # env 0 starts falling
    start = env.replace(theta=env.theta.at[0].set(0.15), theta_dot=env.theta_dot.at[0].set(1.0))
    policy = _linear_policy(jnp.array([0.1, 0.2, 0.5, 0.1]))
    final, traj = jax.jit(lambda s: rlcart.policy_rollout(venv, batch, policy, s, 20))(start)
    assert traj.reward.shape == traj.force.shape == traj.alive.shape == (20, 4)

    state, alive, ret, length = start, np.ones(4, bool), np.zeros(4), np.zeros(4, int)
    for t in range(20):
        action = policy(venv.observation(state))
        state, reward, terminated, _ = venv.transition(state, action, batch)
        for i in range(4):
            p_i = jax.tree.map(lambda leaf, i=i: leaf[i], batch)
            force = venv.env.task.force(p_i, action[i])
            # An absolute bound too, as for the reward: the jitted rollout and this eager loop
            # round differently in float32, and where the policy's sum cancels to a force of
            # 0.008 N (offset 386 drew one), 9e-9 N apart is 1e-6 of it.
            np.testing.assert_allclose(traj.force[t, i], force, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(traj.reward[t], reward, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(traj.state.theta[t], state.theta, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(traj.alive[t], alive)
        np.testing.assert_array_equal(traj.terminated[t], terminated)
        ret, length = ret + np.where(alive, reward, 0.0), length + alive
        alive = alive & ~np.asarray(terminated)
    assert 1 < length[0] < 20 and alive[1:].all()  # env 0 terminated inside the window
    np.testing.assert_allclose(final.x, state.x, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(traj.episode_return(), ret, rtol=1e-5)
    np.testing.assert_array_equal(traj.episode_length(), length)
    np.testing.assert_array_equal(traj.survived(), alive)


def test_policy_rollout_gradient_matches_finite_differences(x64):
    """d (sum of rewards) / d (linear policy weights, pole_mass) against float64 central
    differences, 3 envs over 20 steps."""
    venv, params = rlcart.make_vec("balance", 3)
    _, vstate = venv.reset(seeding.key(0), params)

    def total_reward(w, pole_mass):
        p = params.replace(pole_mass=pole_mass)
        _, traj = rlcart.policy_rollout(venv, p, _linear_policy(w), vstate.env, 20)
        return traj.episode_return().sum()

    w = jnp.array([0.1, 0.2, 0.5, 0.1])
    check_grads(
        total_reward,
        (w, jnp.asarray(params.pole_mass)),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-6,
        rtol=1e-6,
        eps=1e-6,
    )


def test_start_streams_are_uniform_and_independent():
    """rlcart.streams.COUNTER, the VecEnv's start generator: 4,096 envs x 16 episodes x 4
    coordinates of U(0, 1) have the right moments and histogram, no correlation between
    coordinates, episodes or neighbouring envs, and a batched draw equals a looped one."""
    from rlcart.streams import COUNTER

    words = jax.random.bits(seeding.key(0), (4096, 2), jnp.uint32)
    keys = jax.random.wrap_key_data(words, impl=COUNTER)

    def starts(key):
        return jax.vmap(lambda k: jax.random.uniform(jax.random.fold_in(key, k), (4,)))(
            jnp.arange(16)
        )

    u = np.asarray(jax.jit(jax.vmap(starts))(keys))  # [env, episode, coordinate]
    flat = u.reshape(-1, 4)
    np.testing.assert_allclose(flat.mean(0), 0.5, atol=0.005)  # 4.4 sigma
    np.testing.assert_allclose(flat.var(0), 1 / 12, rtol=0.02)  # 5.7 sigma
    counts = np.stack([np.histogram(flat[:, j], bins=16, range=(0, 1))[0] for j in range(4)])
    expected = len(flat) / 16
    chi2 = ((counts - expected) ** 2 / expected).sum(1)
    # Each bound is one a true U(0, 1) stream fails once in a million draws or less, so it
    # holds for any seed: 15 degrees of freedom, P(chi2 > 60) ~ 2e-7.
    assert np.all(chi2 < 60), chi2
    pairs = {
        "coordinates": (flat[:, 0], flat[:, 1]),
        "episodes": (u[:, :-1, 0].ravel(), u[:, 1:, 0].ravel()),
        "envs": (u[:-1, :, 2].ravel(), u[1:, :, 2].ravel()),
    }
    for name, (a, b) in pairs.items():
        # independent: the sample correlation is N(0, 1 / n); 5 sigma
        assert abs(np.corrcoef(a, b)[0, 1]) < 5 / np.sqrt(len(a)), name
    assert len(np.unique(flat, axis=0)) == len(flat)
    np.testing.assert_array_equal(np.asarray(starts(keys[7])), u[7])
