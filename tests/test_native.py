"""rlcart.native: VecEnv's one-kernel CPU step computes what the JAX step computes.

Every comparison runs the same VecEnv twice, with `native=True` (the C++ kernel) and
`native=False` (XLA's compilation of the JAX step), from the same state.
"""

import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding

import rlcart
from rlcart import native
from rlcart.systems.cartpole import CartPoleEnvState

N = 512


@pytest.fixture(scope="module", autouse=True)
def built():
    if native._compiler() is None:
        pytest.skip("no C++ compiler on this machine: VecEnv runs the JAX step")
    assert native.available(), native.unavailable_reason()  # a compiler, so it must build


def _pair(n=N, **overrides):
    venv, params = rlcart.make_vec("cartpole_v1", n, **overrides)
    return venv, rlcart.VecEnv(venv.env, n, native=False), params


def _random_state(venv, params, key, n=N):
    """A reset state whose envs are moved to random states near and past the limits."""
    _, state = venv.reset(seeding.key(0), params)
    k = jax.random.split(key, 5)
    u = lambda i, a: jax.random.uniform(k[i], (n,), minval=-a, maxval=a)
    env = CartPoleEnvState(u(0, 2.6), u(1, 2.0), u(2, 0.25), u(3, 2.0), jnp.full(n, 498, jnp.int32))
    return state.replace(env=env)


def _uses_kernel(fn, *args) -> bool:
    return native.TARGET in jax.jit(fn).lower(*args).as_text()


def test_one_step_equals_the_jax_step_including_resets():
    fast, slow, params = _pair()
    state = _random_state(fast, params, seeding.key(1))
    action = jnp.arange(N, dtype=jnp.int32) % 2
    assert _uses_kernel(fast.step, None, state, action, params)
    assert not _uses_kernel(slow.step, None, state, action, params)
    for used in (False, True):  # the buffered start free, or taken (the next one is drawn)
        s = state.replace(start_used=jnp.full(N, used))
        a = jax.jit(fast.step)(None, s, action, params)
        b = jax.jit(slow.step)(None, s, action, params)
        obs, new, reward, term, trunc, info = a
        done = np.asarray(term | trunc)
        assert 50 < done.sum() < N - 50  # both branches taken: limits, time limit, neither
        for got, want in zip(
            jax.tree.leaves((obs, new.env, reward, info)),
            jax.tree.leaves((b[0], b[1].env, b[2], b[5])),
            strict=True,
        ):
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(term, b[3])
        np.testing.assert_array_equal(trunc, b[4])
        # The starts the resets take are the JAX step's, draw for draw: equal up to the
        # rounding of U(-0.05, 0.05) from the same bits (the kernel is built -march=native,
        # XLA may use other instructions: 3.7e-9, one float32 ulp, apart under XLA_FLAGS=
        # --xla_cpu_max_isa=SSE4_2 on an AMD EPYC), where two different draws lie ~0.03 apart.
        np.testing.assert_allclose(np.asarray(obs)[done], np.asarray(b[0])[done], rtol=0, atol=1e-7)
        # Each reset marks its env's buffer taken (the JAX step may also refill others).
        np.testing.assert_array_equal(new.start_used, used | done)
        np.testing.assert_array_equal(np.asarray(new.env.time)[done], 0)


@pytest.mark.parametrize("overrides", [{}, {"integrator": "semi_implicit", "substeps": 3}])
def test_rollouts_agree_and_every_reset_is_a_fresh_start(overrides):
    fast, slow, params = _pair(**overrides)
    # Each env pushes one way all along (episodes of about 10 steps): an action read from
    # the observation could flip where the two steps differ in the last bit, and the
    # trajectories would part for that reason alone.
    action = jnp.arange(N, dtype=jnp.int32) % 2

    def run(venv):
        def go(key):
            obs, state = venv.reset(key, params)

            def body(carry, _):
                obs, state = carry
                obs, state, _, term, trunc, info = venv.step(None, state, action, params)
                return (obs, state), (obs, term | trunc, info["final_obs"])

            return jax.lax.scan(body, (obs, state), None, 60)[1]

        return jax.jit(go)(seeding.key(2))

    (obs, done, final), (obs_j, done_j, final_j) = run(fast), run(slow)
    np.testing.assert_array_equal(done, done_j)  # the same episodes end on the same steps
    np.testing.assert_allclose(final, final_j, atol=1e-5)
    np.testing.assert_allclose(obs, obs_j, atol=1e-5)
    starts = np.asarray(obs)[np.asarray(done)]
    assert len(starts) > 2000
    assert len(np.unique(starts, axis=0)) == len(starts)  # no start is ever reused
    assert np.all(np.abs(starts) <= 0.05)


def test_gradients_are_the_jax_steps():
    fast, slow, params = _pair(64)
    state = _random_state(fast, params, seeding.key(3), 64)
    action = jnp.ones(64, jnp.int32)

    def loss(venv):
        def f(p, x_dot):
            s = state.replace(env=state.env.replace(x_dot=x_dot))
            obs, _, _, _, _, info = venv.step(None, s, action, p)
            return (info["final_obs"] ** 2).sum() + obs[:, 3].sum()

        return jax.jit(jax.grad(f, argnums=(0, 1)))

    got = loss(fast)(params, state.env.x_dot)
    want = loss(slow)(params, state.env.x_dot)
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(g, w)
    assert float(jnp.abs(got[0].gravity)) > 0
    _, tangent = jax.jvp(
        lambda g: fast.step(None, state, action, params.replace(gravity=g))[5]["final_obs"],
        (jnp.float32(9.8),),
        (jnp.float32(1.0),),
    )
    assert float(jnp.abs(tangent[:, 3]).max()) > 0  # d theta_dot / d gravity


def test_per_env_parameters_and_vmap():
    fast, slow, params = _pair(64)
    batch = rlcart.randomize(seeding.key(4), params, {"pole_mass": (0.05, 0.3)}, 64)
    states = jax.vmap(lambda k: _random_state(fast, params, k, 64))(
        jax.random.split(seeding.key(5), 3)
    )
    action = jnp.arange(64, dtype=jnp.int32) % 2
    for p in (params, batch):
        step = lambda venv, p=p: jax.jit(jax.vmap(lambda s: venv.step(None, s, action, p)))
        a, b = step(fast)(states), step(slow)(states)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(a[3] | a[4], b[3] | b[4])
        one = jax.jit(fast.step)(None, jax.tree.map(lambda x: x[1], states), action, p)
        np.testing.assert_array_equal(a[0][1], one[0])  # vmap equals a loop


def test_rollout_sums_per_batch_element_under_vmap():
    """The kernel's per-step sums (reward and ended episodes over the envs, which
    `VecEnv.rollout` uses) are one pair per batch element under `vmap`, equal to the JAX
    step's and to one rollout of that element alone."""
    fast, slow, params = _pair(64)
    states = jax.vmap(lambda k: _random_state(fast, params, k, 64))(
        jax.random.split(seeding.key(6), 3)
    )
    obs = jax.vmap(fast.observation)(states.env)
    policy = lambda o: (o[:, 2] > 0).astype(jnp.int32)
    rollout = lambda venv: lambda o, s: venv.rollout(policy, o, s, params, 30)
    one = jax.tree.map(lambda x: x[1], (obs, states))
    assert _uses_kernel(rollout(fast), *one)
    (_, _, a), (_, _, b) = (jax.jit(jax.vmap(rollout(v)))(obs, states) for v in (fast, slow))
    assert a["reward"].shape == (3, 30) and int(a["episodes"][:, 0].sum()) > 20
    np.testing.assert_array_equal(a["episodes"], b["episodes"])
    np.testing.assert_array_equal(a["reward"], b["reward"])
    alone = jax.jit(rollout(fast))(*one)[2]
    np.testing.assert_array_equal(alone["episodes"], a["episodes"][1])
    np.testing.assert_array_equal(alone["reward"], a["reward"][1])


def test_other_cases_run_the_jax_step(monkeypatch):
    venv, params = rlcart.make_vec("cartpole_v1", 8)
    _, state = venv.reset(seeding.key(0), params)
    ints = jnp.ones(8, jnp.int32)
    assert _uses_kernel(venv.step, None, state, ints, params)
    assert not _uses_kernel(venv.step, None, state, jnp.ones(8), params)  # relaxed action
    for name, p in [
        ("rk4", params.replace(integrator="rk4")),
        ("friction", params.replace(cart_friction=0.1)),
        ("tilt", params.replace(pole_tilt=0.01)),
    ]:
        assert not _uses_kernel(venv.step, None, state, ints, p), name
    balance, bparams = rlcart.make_vec("balance", 8)
    _, bstate = balance.reset(seeding.key(0), bparams)
    assert not _uses_kernel(balance.step, None, bstate, jnp.zeros(8), bparams)
    with jax.enable_x64(True):
        venv64, p64 = rlcart.make_vec("cartpole_v1", 8)
        _, s64 = venv64.reset(seeding.key(0), p64)
        assert not _uses_kernel(venv64.step, None, s64, ints, p64)  # float64
    native._load.cache_clear()
    monkeypatch.setenv("RLCART_NATIVE", "0")
    try:
        assert not native.available() and "RLCART_NATIVE=0" in native.unavailable_reason()
        assert not _uses_kernel(venv.step, None, state, ints, params)
    finally:
        monkeypatch.delenv("RLCART_NATIVE")
        native._load.cache_clear()
        assert native.available()


def test_bad_settings_are_refused(monkeypatch):
    env = rlcart.make("cartpole_v1")[0]
    with pytest.raises(ValueError, match=r"native='yes' is invalid; expected True or False"):
        rlcart.VecEnv(env, 8, native="yes")
    native._load.cache_clear()
    monkeypatch.setenv("RLCART_NATIVE", "false")
    try:
        with pytest.raises(ValueError, match=r"RLCART_NATIVE='false' is invalid; expected 0"):
            native.available()
    finally:
        monkeypatch.delenv("RLCART_NATIVE")
        native._load.cache_clear()


def test_build_failure_is_reported(monkeypatch, tmp_path):
    bad = tmp_path / "bad.cc"
    bad.write_text("this is not C++")
    monkeypatch.setattr(native, "SOURCE", bad)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(RuntimeError, match="failed"):
        native._build(native._compiler() or shutil.which("g++"))
    native._load.cache_clear()
    try:
        with pytest.warns(UserWarning, match="building bad.cc failed") as caught:
            assert not native.available()
        assert str(caught[0].message).endswith("VecEnv runs the JAX step")
        assert "bad.cc failed" in native.unavailable_reason()
    finally:
        monkeypatch.undo()
        native._load.cache_clear()
        assert native.available()


def test_gpu_programs_run_the_jax_step():
    """Lowered for a GPU (no GPU needed), the step has no CPU kernel in it."""
    venv, params = rlcart.make_vec("cartpole_v1", 8)
    _, state = venv.reset(seeding.key(0), params)
    step = jax.jit(lambda s: venv.step(None, s, jnp.ones(8, jnp.int32), params))
    allow = [jax.export.DisabledSafetyCheck.custom_call(native.TARGET)]
    for platforms, has_kernel in ((["cpu"], True), (["cuda"], False), (["rocm"], False)):
        module = jax.export.export(step, platforms=platforms, disabled_checks=allow)(state)
        assert (native.TARGET in module.mlir_module()) == has_kernel, platforms
