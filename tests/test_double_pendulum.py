"""The double pendulum on a cart (rlcart.systems.double_pendulum) against MuJoCo's
InvertedDoublePendulum-v5 (Gymnasium, the `mujoco` extra) in float64: its constants, one
step and an open loop from the same states under the same actions, the tip; and on its own:
energy conservation, the integrators' orders, and float64 finite differences of a step in
the state, the force and the constants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from jax.test_util import check_grads

from rlcart.adapters import mujoco as mj
from rlcart.systems import double_pendulum as dp
from rlcart.systems import slider_limit

mujoco = pytest.importorskip("mujoco")  # make test installs the extra: CI runs it all

GEAR = 500.0  # MuJoCo's slider motor: force = 500 * clip(action, -1, 1)


@pytest.fixture(scope="module")
def mujoco_env():
    env = mj.make_env(mj.DOUBLE_ENV_ID)
    env.reset(seed=seeding.seed(0))
    return env


def _mujoco_step(env, q, v, action):
    """MuJoCo's (qpos, qvel) one env step after (q, v) under `action`, and whether the
    slider's limit acted."""
    q, v, _, limited = mj.double_step_from(env, [q], [v], [action])
    return q[0], v[0], bool(limited[0])


def _states(rng, n):
    """Starts well inside the slider's range, poles anywhere, moving."""
    q = np.stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-np.pi, np.pi, n)], -1)
    q = np.concatenate([q, rng.uniform(-np.pi, np.pi, (n, 1))], -1)
    return q, rng.uniform(-2.0, 2.0, (n, 3))


@pytest.fixture(scope="module")
def jit_step():
    return jax.jit(lambda params, state, force: dp.step(params, state, force))


def test_constants_are_mujocos(mujoco_env):
    read = mj.double_pendulum_params(mujoco_env)
    default = dp.DoublePendulumParams()
    for name in read.__dataclass_fields__:
        ours, theirs = getattr(default, name), getattr(read, name)
        if isinstance(ours, str | int):
            assert ours == theirs, name
        else:  # the capsule formulas against MuJoCo's own derivation from the geoms
            assert ours == pytest.approx(theirs, rel=1e-10, abs=1e-15), name


def test_one_step_matches_mujoco(mujoco_env, x64, jit_step):
    """31 states x 5 actions (one beyond the actuator's range): one env step equal to
    MuJoCo's to 1e-9 in float64 (away from the slider's limit, which no step here hits)."""
    params = mj.double_pendulum_params(mujoco_env)
    q0, v0 = _states(np.random.default_rng(seeding.seed(1)), 31)
    worst = 0.0
    for action in (-1.0, -0.3, 0.0, 0.7, 1.5):
        force = GEAR * np.clip(action, -1.0, 1.0)
        ours = jit_step(params, dp.DoublePendulumState(jnp.asarray(q0), jnp.asarray(v0)), force)
        for k in range(len(q0)):
            q, v, limited = _mujoco_step(mujoco_env, q0[k], v0[k], action)
            assert not limited
            worst = max(worst, np.abs(ours.q[k] - q).max(), np.abs(ours.v[k] - v).max())
    assert worst <= 1e-9, worst


def _open_loop_clear_of_the_limit(env, rng, steps: int, draws: int = 10):
    """A start near upright and `steps` small random actions under which MuJoCo's cart stays
    clear of the slider's limit (|x| <= 0.95) all the way: the poles fall either way, and
    the cart may drift to the end (42 of 300 draws did): such a draw is drawn again."""
    for _ in range(draws):
        q0, v0 = rng.uniform(-0.1, 0.1, 3), 0.1 * rng.standard_normal(3)
        actions = 0.05 * rng.uniform(-1, 1, steps)
        q, v, clear = q0, v0, True
        for action in actions:
            q, v, limited = _mujoco_step(env, q, v, action)
            clear = clear and not limited and abs(q[0]) <= 0.95
        if clear:
            return q0, v0, actions
    pytest.fail(f"no open loop of {draws} stayed clear of the slider's limit")


def test_open_loop_matches_mujoco(mujoco_env, x64, jit_step):
    """60 env steps (3 s) of random actions from near upright, the poles falling, the cart
    clear of the slider's limit (drawn so): every state within 1e-8 of MuJoCo's."""
    params = mj.double_pendulum_params(mujoco_env)
    rng = np.random.default_rng(seeding.seed(2))
    q, v, actions = _open_loop_clear_of_the_limit(mujoco_env, rng, steps=60)
    ours = dp.DoublePendulumState(jnp.asarray(q), jnp.asarray(v))
    for step, action in enumerate(actions):
        q, v, _ = _mujoco_step(mujoco_env, q, v, action)
        ours = jit_step(params, ours, GEAR * action)
        assert np.abs(ours.q - q).max() <= 1e-8 and np.abs(ours.v - v).max() <= 1e-8, step


def test_tip_is_mujocos_site(mujoco_env, x64):
    base = mujoco_env.unwrapped
    params = dp.DoublePendulumParams()
    q0, _ = _states(np.random.default_rng(seeding.seed(3)), 8)
    for q in q0:
        base.set_state(q, np.zeros(3))
        mujoco.mj_forward(base.model, base.data)
        x, z = dp.tip(params, jnp.asarray(q))
        site = base.data.site_xpos[0]
        np.testing.assert_allclose([x, z], [site[0], site[2]], atol=1e-12)
    upright = dp.tip(params, jnp.zeros(3))
    assert float(upright[1]) == pytest.approx(1.2)


def test_energy_is_conserved_without_force_and_damping(x64):
    """The mass matrix and the forces are derived separately; with no force and no damping
    RK4 keeps their energy over 2 s of wild swinging to within its truncation error. Each
    state's error is its largest over the 2 s (the end value alone passes through zero where
    the error oscillates): below 2e-8 of the energy at 0.5 ms in every state, and its median
    over the states 14x or more smaller than at 1 ms (RK4's order gives 16; measured 15.6 to
    15.7 over 120 draws of 16 states, the largest 7.3e-9). Gravity along the slider does
    work, which the energy counts as potential."""
    q0, v0 = _states(np.random.default_rng(seeding.seed(4)), 16)
    state = dp.DoublePendulumState.at(q0, v0)

    @jax.jit
    def largest_drift(params):
        start = dp.energy(params, state)

        def body(s, _):
            s = dp.step(params, s, 0.0)
            return s, jnp.abs(dp.energy(params, s) - start)

        _, drift = jax.lax.scan(body, state, None, length=2000)
        return drift.max(0) / jnp.abs(start).max()

    for gravity_x in (0.0, 0.5):
        params = dp.DoublePendulumParams(
            cart_damping=0.0,
            hinge1_damping=0.0,
            hinge2_damping=0.0,
            gravity_x=gravity_x,
            x_limit=None,  # the soft limit dissipates
        )
        coarse = np.asarray(largest_drift(params.replace(dt=0.001, substeps=1)))
        fine = np.asarray(largest_drift(params.replace(dt=0.001, substeps=2)))
        assert fine.max() < 2e-8, (gravity_x, fine.max())
        assert np.median(coarse / fine) > 14, (gravity_x, coarse / fine)


@pytest.mark.parametrize(("integrator", "order"), [("euler", 1), ("semi_implicit", 1), ("rk4", 4)])
def test_integrators_have_their_order(x64, integrator, order):
    """Halving the substep divides the error after 0.1 s (against RK4 at 1/64 of it) by
    about 2^order."""
    q0, v0 = _states(np.random.default_rng(seeding.seed(5)), 4)
    state = dp.DoublePendulumState(jnp.asarray(q0), jnp.asarray(v0))
    base = dp.DoublePendulumParams(dt=0.1)
    exact = dp.step(base.replace(substeps=640), state, 100.0).q

    def error(substeps):
        params = base.replace(integrator=integrator, substeps=substeps)
        return float(jnp.abs(dp.step(params, state, 100.0).q - exact).max())

    ratio = error(10) / error(20)
    assert 2**order * 0.8 < ratio < 2**order * 1.25, ratio


def _limit_at_each_evaluation(params, state, force) -> tuple[np.ndarray, np.ndarray]:
    """(x, the slider limit's force) at every evaluation of the accelerations within one
    step (each RK4 stage of each substep), recorded eagerly."""
    seen = []
    real = slider_limit.force

    def recorded(params, gains, x, x_dot, inverse_xx, free_x_ddot):
        out = real(params, gains, x, x_dot, inverse_xx, free_x_ddot)
        seen.append((float(x), float(out)))
        return out

    with pytest.MonkeyPatch.context() as patch, jax.disable_jit():
        patch.setattr(slider_limit, "force", recorded)
        dp.step(params, state, force)
    x, force = np.asarray(seen).T
    return x, force


# Where a float64 central difference of step 1e-6 cannot reach the limit's two kinks (the
# force starts where the cart passes x_limit - margin, and stops where the solved force
# reaches 0): 1e-6 in the inputs moves each stage's x by about 1e-6 m and the force, whose
# derivative in the start's x is some 5e3 N/m pressed into the limit, by about 0.005 N.
CLEAR_OF_THE_KINKS = (1e-4, 1.0)  # metres from the margin's edge, newtons of force


@pytest.mark.parametrize(("where", "force"), [("free", 37.0), ("against the limit", 300.0)])
def test_step_gradients_match_finite_differences(x64, where, force):
    """d(next state)/d(state, force) and d/d(every constant), float64 central differences,
    moving freely and pressed against the slider's soft limit. The premise holds at every
    evaluation of the accelerations within the step, clear of the limit's kinks: free, no
    stage is within reach of the limit; against it, every stage presses (300 N outwards
    keeps the cart there for most pole states; a state where a stage lets go is drawn
    again)."""
    params = dp.DoublePendulumParams()
    edge, least_force = CLEAR_OF_THE_KINKS
    rng = np.random.default_rng(seeding.seed(6))
    for _ in range(10):
        q0, v0 = _states(rng, 1)
        q, v = jnp.asarray(q0[0]), jnp.asarray(v0[0])
        if where != "free":
            q, v = q.at[0].set(0.996), v.at[0].set(0.4)
        x, pressed = _limit_at_each_evaluation(params, dp.DoublePendulumState(q, v), force)
        depth = np.abs(x) - (params.x_limit - params.limit_margin)  # > 0: within the limit
        if where == "free" and np.all(depth < -edge) and np.all(pressed == 0.0):
            break
        if where != "free" and np.all(depth > edge) and np.all(np.abs(pressed) > least_force):
            break
    else:
        pytest.fail(f"no state of 10 drawn meets the premise ({where}): depth {depth}")

    def next_state(q, v, force):
        s = dp.step(params, dp.DoublePendulumState(q, v), force)
        return jnp.concatenate([s.q, s.v, s.limit_force[None]])

    check_grads(next_state, (q, v, force), order=1, modes=("fwd", "rev"), eps=1e-6, rtol=1e-5)
    leaves = {
        name: jnp.asarray(float(getattr(params, name)))
        for name, field in params.__dataclass_fields__.items()
        if field.metadata.get("pytree_node", True)
    }

    def of_constants(leaves):
        s = dp.step(params.replace(**leaves), dp.DoublePendulumState(q, v), force)
        return jnp.concatenate([s.q, s.v, s.limit_force[None]])

    check_grads(of_constants, (leaves,), order=1, modes=("fwd", "rev"), eps=1e-6, rtol=1e-5)


def test_observation_reward_and_termination_are_mujocos(mujoco_env, x64, jit_step):
    """Gymnasium's step from the same states and actions: the same observation (9 values),
    reward and termination, for poles near upright and fallen (away from the limit); the
    tip at the positions MuJoCo's site stands at after its step (the last RK4 stage's)."""
    base = mujoco_env.unwrapped
    params = mj.double_pendulum_params(mujoco_env)
    rng = np.random.default_rng(seeding.seed(7))
    q0, v0 = _states(rng, 24)
    q0[:12, 1:] *= 0.1  # half of them near upright, the rest anywhere
    ended = 0
    for k, action in enumerate(rng.uniform(-1.5, 1.5, len(q0))):
        base.set_state(q0[k], v0[k])
        obs, reward, term, _, _ = base.step(np.array([action]))
        state = dp.DoublePendulumState(jnp.asarray(q0[k]), jnp.asarray(v0[k]))
        nxt = jit_step(params, state, dp.force(params, action))
        done = dp.terminated(params, nxt)
        np.testing.assert_allclose(dp.observation(nxt), obs, atol=1e-9)
        assert bool(done) == term
        assert float(dp.reward(params, state, None, nxt)) == pytest.approx(reward, abs=1e-9)
        site = base.data.site_xpos[0][[0, 2]]
        np.testing.assert_allclose(dp.tip(params, nxt.sensed()), site, atol=1e-12)
        assert np.abs(np.asarray(dp.tip(params, nxt.q)) - site).max() > 1e-9  # not the same
        ended += term
    assert 0 < ended < len(q0)  # both kinds of step were checked
    upright = dp.DoublePendulumState(jnp.zeros(3), jnp.zeros(3))
    assert float(dp.reward(params, None, None, upright)) == pytest.approx(9.36)


def test_start_distribution_is_mujocos():
    starts = jax.vmap(lambda k: dp.sample_start(k, dp.DoublePendulumParams()))(
        jax.random.split(seeding.key(8), 4096)
    )
    q, v = np.asarray(starts.q), np.asarray(starts.v)
    assert np.abs(q).max() <= 0.1 and abs(q.std() - 0.2 / np.sqrt(12)) < 0.002
    assert abs(v.mean()) < 0.005 and abs(v.std() - 0.1) < 0.003


def test_one_step_at_the_slider_limit_matches_mujoco(mujoco_env, x64, jit_step):
    """MuJoCo's soft limit (solref, solimp, margin): one env step from 40 states at and
    beyond the slider's ends, moving into them and out, under pushes both ways: positions,
    velocities and the limit's force (observation's last value, unclipped here) equal to
    1e-9."""
    params = mj.double_pendulum_params(mujoco_env)
    rng = np.random.default_rng(seeding.seed(9))
    n = 40
    side = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    q0 = np.stack([side * rng.uniform(0.97, 1.02, n), *rng.uniform(-0.5, 0.5, (2, n))], -1)
    v0 = rng.uniform(-1.0, 1.0, (n, 3)) + np.stack([side, 0 * side, 0 * side], -1)
    actions = side * rng.uniform(-1.0, 1.0, n)
    state = dp.DoublePendulumState(jnp.asarray(q0), jnp.asarray(v0))
    ours = jit_step(params, state, dp.force(params, jnp.asarray(actions)))
    hits, worst = 0, 0.0
    q, v, limit, limited = mj.double_step_from(mujoco_env, q0, v0, actions)
    for k in range(n):
        hits += limited[k]
        worst = max(worst, np.abs(ours.q[k] - q[k]).max(), np.abs(ours.v[k] - v[k]).max())
        assert float(ours.limit_force[k]) == pytest.approx(limit[k], abs=1e-6, rel=1e-9), k
    assert hits > n // 2, hits  # most steps end against a limit
    assert worst <= 1e-9, worst


def test_lqr_of_the_model_balances_mujocos_env(mujoco_env, x64):
    """A discrete LQR of rlcart's linearised double pendulum (Q = I, r = 1 per unit action)
    balances Gymnasium's InvertedDoublePendulum-v5 itself: 5 of MuJoCo's resets, every
    episode all 1,000 steps, a return within 2 of the 9,360 maximum (the transient from
    MuJoCo's reset noise costs 0.07 to 0.88 of it: measured over 300 resets)."""
    gain, _ = dp.lqr(dp.DoublePendulumParams())
    a, b = dp.linearize(dp.DoublePendulumParams())
    assert np.abs(np.linalg.eigvals(a)).max() > 1.5  # upright is unstable
    assert np.abs(np.linalg.eigvals(a - b @ gain)).max() < 0.96  # and LQR makes it stable
    gain = np.asarray(gain[0]) / dp.GEAR  # per unit of MuJoCo's action
    for episode in range(5):
        obs, _ = mujoco_env.reset(seed=seeding.seed(episode))
        total, steps = 0.0, 0
        for steps in range(1, 1001):  # noqa: B007 - the count is checked after the loop
            angles = np.arctan2(obs[1:3], obs[3:5])
            x = np.concatenate([obs[:1], angles, obs[5:8]])
            obs, reward, terminated, truncated, _ = mujoco_env.step(np.clip(-gain @ x, -1, 1)[None])
            total += reward
            if terminated or truncated:
                break
        assert steps == 1000 and not terminated and total > 9358.0, (episode, steps, total)
