"""The systems seam (rlcart.systems.System): the double pendulum as a task
(`inverted_double_pendulum_v5`) through the same Env and VecEnv as the cart-pole, against
Gymnasium's InvertedDoublePendulum-v5 step by step (float64), with its parameters checked by
name, its episodes truncated at 1,000 steps, and the env step's derivatives checked against
float64 finite differences."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from jax.test_util import check_grads

import rlcart
from rlcart.adapters import mujoco as mj
from rlcart.systems import double_pendulum as dp
from rlcart.systems import system_of

mujoco = pytest.importorskip("mujoco")  # make test installs the extra: CI runs it all

TASK = "inverted_double_pendulum_v5"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mujoco_env():
    env = mj.make_env(mj.DOUBLE_ENV_ID)
    env.reset(seed=seeding.seed(0))
    return env


def test_each_task_names_its_system():
    assert rlcart.get_task(TASK).system is dp.SYSTEM
    assert rlcart.get_task("balance").system is rlcart.CARTPOLE
    assert system_of(dp.DoublePendulumParams()) is dp.SYSTEM
    assert system_of(rlcart.CartPoleParams()) is rlcart.CARTPOLE
    env, params = rlcart.make(TASK, pole1_mass=4.0)
    assert isinstance(params, dp.DoublePendulumParams) and params.pole1_mass == 4.0
    assert env.obs_size == 9 and env.num_actions == 0 and params.max_steps == 1000


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"pole_mass": 1.0}, "unknown DoublePendulumParams field 'pole_mass'; valid fields"),
        ({"pole1_mass": -1.0}, "DoublePendulumParams.pole1_mass=-1.0 is invalid; expected a"),
        ({"dt": float("nan")}, "DoublePendulumParams.dt=nan is not finite"),
        ({"integrator": "leapfrog"}, "DoublePendulumParams.integrator='leapfrog' is unknown"),
        ({"max_steps": 0}, "DoublePendulumParams.max_steps=0 is invalid"),
        ({"hinge1_damping": -0.1}, "hinge1_damping=-0.1 is invalid; expected a value >= 0"),
    ],
)
def test_bad_parameters_are_named(overrides, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(".", r"\.")):
        rlcart.make(TASK, **overrides)


def test_an_env_refuses_another_systems_params():
    env, _ = rlcart.make(TASK)
    with pytest.raises(ValueError, match="params is CartPoleParams; expected DoublePendulumParams"):
        env.reset(jax.random.key(0), rlcart.CartPoleParams())


def test_env_steps_as_gymnasium(mujoco_env, x64):
    """From Gymnasium's own resets, rlcart's Env.transition under the same actions gives
    Gymnasium's observation, reward and termination to 1e-9 at every step, until the
    episode ends (under random pushes the poles fall within it)."""
    base = mujoco_env.unwrapped
    env, params = rlcart.make(TASK, mj.double_pendulum_params(mujoco_env))
    transition = jax.jit(env.transition)
    rng = np.random.default_rng(seeding.seed(21))
    checked = ended = 0
    for episode in range(5):
        obs, _ = mujoco_env.reset(seed=seeding.seed(30 + episode))
        q, v = base.data.qpos.copy(), base.data.qvel.copy()
        state = dp.DoublePendulumEnvState.from_physics(dp.DoublePendulumState.at(q, v))
        np.testing.assert_allclose(env.observation(state), obs, atol=1e-12)
        for _ in range(200):
            action = rng.uniform(-0.2, 0.2, 1)
            obs, reward, term, trunc, _ = mujoco_env.step(action)
            state, ours, done, cut = transition(state, jnp.asarray(action), params)
            np.testing.assert_allclose(env.observation(state), obs, atol=1e-9)
            assert float(ours) == pytest.approx(reward, abs=1e-9)
            assert bool(done) == term and bool(cut) == trunc
            checked += 1
            if term:
                ended += 1
                break
    assert ended >= 1 and checked > 20, (ended, checked)


def test_vec_env_resets_and_truncates_at_1000_steps():
    """Under the model's LQR every env balances, so each episode ends by truncation at
    Gymnasium's 1,000 steps and auto-resets to a fresh start (clock back at 0)."""
    venv, params = rlcart.make_vec(TASK, 4)
    gain = jnp.asarray(dp.lqr(params)[0][0]) / dp.GEAR

    def policy(obs):  # the state from the observation: x, angles, velocities
        angles = jnp.arctan2(obs[:, 1:3], obs[:, 3:5])
        x = jnp.concatenate([obs[:, :1], angles, obs[:, 5:8]], -1)
        return jnp.clip(-x @ gain, -1.0, 1.0)

    obs, state = venv.reset(jax.random.key(seeding.seed(22)), params)
    obs, state, sums = jax.jit(venv.rollout, static_argnums=(0, 4))(
        policy, obs, state, params, 1001
    )
    episodes = np.asarray(sums["episodes"])
    assert episodes[:999].sum() == 0 and episodes[999] == 4  # all four truncated at once
    assert np.all(np.asarray(state.env.time) == 1)
    assert np.asarray(sums["reward"])[:999].min() > 4 * 9.0  # upright: about 9.36 each


def test_env_step_gradients_match_finite_differences(x64):
    """d(reward, next observation)/d(action, state, every float parameter) of one env step,
    float64 central differences, with the poles leaning and the cart moving."""
    env, params = rlcart.make(TASK)
    state = dp.DoublePendulumEnvState.from_physics(
        dp.DoublePendulumState.at(jnp.array([0.2, 0.1, -0.15]), jnp.array([0.5, -0.3, 0.4]))
    )

    def outcome(action, q, v, leaves):
        start = state.replace(q=q, v=v, sensed_q=q)
        nxt, reward, _, _ = env.transition(start, action, params.replace(**leaves))
        return jnp.concatenate([reward[None], env.observation(nxt)])

    leaves = {
        name: jnp.asarray(float(getattr(params, name)))
        for name in dp.SYSTEM.field_names
        if name not in dp.SYSTEM.static_fields
    }
    args = (jnp.array([0.3]), state.q, state.v, leaves)
    check_grads(outcome, args, order=1, modes=("fwd", "rev"), eps=1e-6, rtol=1e-5)


def test_train_py_trains_the_second_system(tmp_path):
    """The trainer on the double pendulum: a few PPO updates with one of its parameters
    overridden and one randomised, evaluated and checkpointed; a cart-pole field is
    refused by name before anything is compiled."""
    from hydra.errors import ConfigCompositionException

    from agents.training.cli import compose_config
    from agents.training.trainer import run

    args = (
        "agent=ppo",
        f"env={TASK}",
        "progress=false",
        seeding.seed_arg(),
        "num_envs=8",
        "agent.num_steps=16",
        "total_steps=256",
        "log_every=1",
        "eval_envs=4",
        "env.overrides.pole2_mass=4.0",
        "env.randomize.hinge1_damping=[0.0,0.1]",
    )
    summary = run(compose_config(ROOT / "configs", *args), tmp_path / "run")
    assert summary["env_steps"] == 256 and np.isfinite(summary["final_eval"]["return_mean"][0])
    assert (tmp_path / "run" / "checkpoints").is_dir()
    with pytest.raises(ConfigCompositionException, match="override 'env.overrides.pole_mass'"):
        compose_config(ROOT / "configs", *args, "env.overrides.pole_mass=0.2")


def test_double_swingup_starts_hanging_and_scores_the_upright_tip():
    """double_swingup: MuJoCo's double pendulum from hanging (pole 1 at pi +- 0.1, pole 2
    straight on), no termination within its 100 steps; the reward is 0 upright and still
    and -(0.01 x^2 + 2.4^2) hanging still at x."""
    venv, params = rlcart.make_vec("double_swingup", 256)
    assert params.max_steps == 100 and params.x_limit == 1.0
    obs, state = venv.reset(seeding.key(0), params)
    q = np.asarray(state.env.q)
    assert np.all(np.abs(q[:, 1] - np.pi) <= 0.1) and np.all(np.abs(q[:, [0, 2]]) <= 0.1)
    np.testing.assert_allclose(obs[:, 3], np.cos(q[:, 1]), atol=1e-6)
    _, _, reward, term, trunc, _ = venv.step(seeding.key(1), state, jnp.zeros(256), params)
    assert not np.any(term) and not np.any(trunc) and np.all(np.asarray(reward) < -5.0)
    env, params = rlcart.make("double_swingup")
    up = dp.DoublePendulumState.at(jnp.zeros(3), jnp.zeros(3))
    assert float(dp.swingup_reward(params, None, None, up)) == 0.0
    down = dp.DoublePendulumState.at(jnp.asarray([0.5, np.pi, 0.0]), jnp.zeros(3))
    expected = -(0.01 * 0.5**2 + 2.4**2)
    assert float(dp.swingup_reward(params, None, None, down)) == pytest.approx(expected, rel=1e-6)


def test_double_swingup_success_means_both_poles_held_up_for_the_last_second():
    """Success: both poles' absolute angles within 0.1 rad of upright (any whole number of
    turns) after each of the episode's last 20 steps (1 s); one pole down, one step out, or
    swinging through upright fails."""
    steps, last = 100, 20
    q = np.zeros((steps, 5, 3))
    q[:, :, 1] = np.pi  # hanging before the last second
    q[-last:, :, 1] = 0.05  # pole 1 held up in all five
    q[-last:, 0, 2] = -0.1  # pole 2 at -0.05 absolute: held up
    q[-last:, 1, 1] = 2 * np.pi + 0.05  # one turn on, pole 2 at -0.05: held up
    q[-last:, 1, 2] = -0.1
    q[-last:, 2, 2] = np.pi  # pole 2 folded down
    q[-7, 3, 2] = 0.2  # pole 2 out (0.25 rad) once
    q[-last:, 4, 1] = np.linspace(-np.pi, np.pi, last)  # swings through upright
    states = dp.DoublePendulumEnvState.from_physics(
        dp.DoublePendulumState.at(jnp.asarray(q), jnp.zeros_like(jnp.asarray(q)))
    )
    task = rlcart.get_task("double_swingup")
    success = task.success(rlcart.make("double_swingup")[1], states)
    np.testing.assert_array_equal(success, [True, True, False, False, False])
