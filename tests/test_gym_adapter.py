"""The Gymnasium adapters against Gymnasium itself: trajectories of `rlcart/CartPole-v1`
against Gymnasium's `CartPole-v1` for the same seeds and actions (float64 and float32),
Gymnasium's env checker, the VectorEnv contract (spaces, dtypes, seeding, same-step
autoreset in SyncVectorEnv's info format), rendering and the errors bad input raises."""

import subprocess
import sys
import warnings

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from gymnasium.envs.classic_control import CartPoleEnv
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from test_parity import _clear_of_the_limits

import rlcart
from rlcart.adapters.gym import ENV_IDS, GymEnv, GymVectorEnv, register_gymnasium_envs

LQR_K = np.array([-0.91, -2.13, -30.6, -7.84])  # Gymnasium's model, Q = I, R = 1
SEEDS = range(seeding.seed(0), seeding.seed(6))
EPISODES_PER_SEED = 3  # reset(seed=s), then reset() twice: np_random carries on
N = 4


def _lqr(obs: np.ndarray) -> int:
    return int(-LQR_K @ obs > 0)


def _both_episodes(seed: int, policy: str = "random", max_steps: int | None = None):
    """Run Gymnasium's CartPole-v1 and rlcart/CartPole-v1 side by side for
    EPISODES_PER_SEED episodes from `seed`, both taking the same actions (random, or LQR
    on Gymnasium's observation). Per step: Gymnasium's state [4] float64, ours [4], both
    observations, and [reward, terminated, truncated] of each."""
    limits = {} if max_steps is None else {"max_episode_steps": max_steps}
    ours_limits = {} if max_steps is None else {"max_steps": max_steps}
    gym_env = gymnasium.make("CartPole-v1", **limits)
    ours = gymnasium.make("rlcart/CartPole-v1", **ours_limits)
    rng = np.random.default_rng(seed)
    rows = []
    for episode in range(EPISODES_PER_SEED):
        s = seed if episode == 0 else None
        obs_g, _ = gym_env.reset(seed=s)
        obs_o, _ = ours.reset(seed=s)
        np.testing.assert_array_equal(obs_o, obs_g)  # the same start, bit for bit
        while True:
            action = int(rng.integers(2)) if policy == "random" else _lqr(obs_g)
            obs_g, *flags_g, _ = gym_env.step(action)
            obs_o, *flags_o, _ = ours.step(action)
            state = ours.unwrapped.state
            mine = np.array([state.x, state.x_dot, state.theta, state.theta_dot], np.float64)
            rows.append((gym_env.unwrapped.state.copy(), mine, obs_g, obs_o, flags_g, flags_o))
            if flags_g[1] or flags_g[2]:  # Gymnasium's episode is over: compare no further
                break
    return rows


def _check_parity(rows, state_tol: float, obs_tol: float) -> float:
    """Assert equal rewards and episode ends and states within `state_tol`; the max error."""
    err = 0.0
    for gym_state, mine, obs_g, obs_o, flags_g, flags_o in rows:
        assert flags_o == flags_g  # [reward, terminated, truncated]
        assert type(flags_o[0]) is float and type(flags_o[1]) is bool
        err = max(err, float(np.abs(mine - gym_state).max()))
        np.testing.assert_allclose(obs_o, obs_g, rtol=0, atol=obs_tol)
    assert err < state_tol, f"max state error {err:.3g}"
    return err


def test_cartpole_matches_gymnasium_in_float64():
    # x64: the same arithmetic as Gymnasium up to the last bit or two of a few operations
    # (measured max 3e-15 over these seeds).
    with jax.enable_x64(True):
        env = GymEnv()
        env.reset(seed=seeding.seed(0))
        assert env.state.x.dtype == jnp.float64
        episodes = 0
        for seed in SEEDS:
            rows = _both_episodes(seed)
            _check_parity(rows, state_tol=1e-12, obs_tol=1e-6)
            episodes += sum(f[1] or f[2] for *_, f in rows)
        assert episodes == len(SEEDS) * EPISODES_PER_SEED
        # Truncation where Gymnasium's TimeLimit puts it: LQR episodes cut at 40 steps.
        rows = _both_episodes(seeding.seed(0), policy="lqr", max_steps=40)
        _check_parity(rows, state_tol=1e-12, obs_tol=1e-6)
        assert [len(rows), rows[-1][5][2]] == [40 * EPISODES_PER_SEED, True]


def test_cartpole_matches_gymnasium_in_float32():
    # float32 rounds each state component (|s| < 4) by up to 2.4e-7 a step, and the pole's
    # unstable mode (about 4 1/s) grows that by e^0.08 a step: episodes are cut at 40 steps
    # (x24), where the states drift from Gymnasium's float64 by at most 2.4e-6 (measured
    # over 600 seeds). The tolerance, 2e-5, is 8 times that and 6 times below what a real
    # modelling difference gives: gravity off by 0.1% moves every one of these episodes by
    # 1.2e-4 or more. A seed whose episodes pass within the tolerance of a termination limit
    # is drawn again (4 of 600 seeds did): there the flags may differ.
    env = GymEnv()
    env.reset(seed=seeding.seed(0))
    assert env.state.x.dtype == jnp.float32
    checked = 0
    for seed in range(seeding.seed(0), seeding.seed(2 * len(SEEDS))):
        rows = _both_episodes(seed, max_steps=40)
        # Where a Gymnasium state lies within the tolerance of a termination limit,
        # rounding within it may end one episode a step before the other.
        if np.all(_clear_of_the_limits(np.array([row[0] for row in rows]), 2e-5)):
            _check_parity(rows, state_tol=2e-5, obs_tol=2e-5)
            checked += 1
        if checked == len(SEEDS):
            break
    else:
        pytest.fail(f"{checked} of {2 * len(SEEDS)} seeds' episodes kept clear of the limits")


def test_cartpole_truncates_at_gymnasiums_time_limit():
    ours = gymnasium.make("rlcart/CartPole-v1")
    assert ours.unwrapped.params.max_steps == gymnasium.spec("CartPole-v1").max_episode_steps
    obs, _ = ours.reset(seed=seeding.seed(0))
    for t in range(1, 501):
        obs, reward, terminated, truncated, _ = ours.step(_lqr(obs))
        assert not terminated and truncated == (t == 500) and reward == 1.0


def test_spaces_match_gymnasium():
    gym_env = gymnasium.make("CartPole-v1")
    ours = gymnasium.make("rlcart/CartPole-v1")
    assert ours.observation_space == gym_env.observation_space
    assert ours.action_space == gym_env.action_space
    balance = gymnasium.make("rlcart/Balance-v0")
    assert balance.action_space == gymnasium.spaces.Box(-1, 1, (1,), np.float32)
    high = np.array([4.8, np.inf, 2 * 0.209, np.inf], np.float32)  # twice the limits
    assert balance.observation_space == gymnasium.spaces.Box(-high, high, dtype=np.float32)
    swingup = gymnasium.make("rlcart/SwingUp-v0").observation_space
    np.testing.assert_array_equal(swingup.high, [np.inf, np.inf, 1, 1, np.inf])
    assert swingup.dtype == np.float32 and np.array_equal(swingup.low, -swingup.high)


# --- registration, make kwargs, checker ---------------------------------------------------


def test_registration_is_idempotent():
    assert register_gymnasium_envs() == ()  # all registered by the import above
    for env_id, task in ENV_IDS.items():
        spec = gymnasium.spec(env_id)
        assert spec.kwargs == {"task": task} and spec.vector_entry_point is not None
        assert spec.max_episode_steps is None  # the env truncates itself at max_steps
        assert gymnasium.make(env_id).unwrapped.env.name == task
    assert gymnasium.spec("rlcart/CartPole-v1").reward_threshold == 475.0


_HEAVY = "gymnasium optax matplotlib PIL imageio hydra tensorboard tensorboardX".split()


@pytest.mark.parametrize(
    "script",
    [
        # `import rlcart` loads only the core; `import rlcart.adapters.gym` registers the ids.
        f"import sys, rlcart; assert not {{m.split('.')[0] for m in sys.modules}} & {set(_HEAVY)}"
        "; import gymnasium, rlcart.adapters.gym; gymnasium.make('rlcart/CartPole-v1')",
        # gymnasium first, then rlcart: registered on import.
        "import gymnasium as gym; import rlcart; gym.make('rlcart/CartPole-v1')",
        # Gymnasium's own module:id syntax imports rlcart after gymnasium.
        "import gymnasium as gym; gym.make('rlcart:rlcart/Balance-v0')",
    ],
    ids=["core-only", "gymnasium-then-rlcart", "module-id"],
)
def test_registration_in_a_fresh_interpreter(script):
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]


def test_make_passes_params_overrides():
    env = gymnasium.make("rlcart/Balance-v0", pole_mass=0.2, max_steps=7)
    assert env.unwrapped.params.pole_mass == 0.2
    envs = gymnasium.make_vec("rlcart/Balance-v0", num_envs=2, pole_mass=0.2)
    assert envs.unwrapped.params.pole_mass == 0.2
    obs, _ = env.reset(seed=seeding.seed(0))
    ends = [env.step(np.zeros(1, np.float32))[3] for _ in range(7)]
    assert ends == [False] * 6 + [True]
    with pytest.raises(ValueError, match=r"unknown CartPoleParams field 'pole_lenght'.*pole_mass"):
        gymnasium.make("rlcart/Balance-v0", pole_lenght=1.0)
    with pytest.raises(ValueError, match=r"unknown CartPoleParams field 'pole_lenght'"):
        gymnasium.make_vec("rlcart/Balance-v0", num_envs=2, pole_lenght=1.0)
    with pytest.raises(ValueError, match=r"pole_mass=-1.0 .*> 0"):
        gymnasium.make("rlcart/Balance-v0", pole_mass=-1.0)


@pytest.mark.parametrize("task", ["balance", "swingup"])
def test_step_is_the_functional_transition(task):
    env = GymEnv(task, pole_mass=0.3)
    obs, _ = env.reset(seed=seeding.seed(1))
    functional, params = rlcart.make(task, pole_mass=0.3)
    state = env.state
    np.testing.assert_allclose(obs, functional.observation(state), atol=1e-7)
    for action in (0.7, -1.0, 0.25):
        obs, reward, *_ = env.step(np.array([action], np.float64))  # any real dtype
        state, expected_reward, *_ = functional.transition(state, jnp.asarray([action]), params)
        np.testing.assert_allclose(obs, functional.observation(state), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(reward, expected_reward, rtol=1e-6)


def _unexpected_warnings(caught) -> list[str]:
    # Gymnasium's checker warns about every infinite Box bound (its own CartPole's too) and
    # about checking a wrapped env; anything else is a real complaint.
    expected = ("infinity", "different from the unwrapped")
    return [str(w.message) for w in caught if not any(e in str(w.message) for e in expected)]


@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_gymnasium_env_checker(env_id):
    env = gymnasium.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
        check_env(env, skip_render_check=False)
        check_env(gymnasium.make(env_id, render_mode="rgb_array").unwrapped)
    assert _unexpected_warnings(caught) == []


def test_new_envs_reuse_the_compiled_step():
    envs = [GymEnv("balance", pole_mass=m) for m in (0.1, 0.2, 0.3)]
    for env in envs:
        env.reset(seed=seeding.seed(0))
        env.step(np.ones(1, np.float32))
    assert envs[0]._fns is envs[2]._fns
    assert envs[0]._fns.step._cache_size() == 1  # params are traced, not baked in
    assert envs[0].state.x != envs[2].state.x  # ... and used


def test_render():
    env = gymnasium.make("rlcart/CartPole-v1", render_mode="rgb_array")
    assert env.metadata["render_modes"] == ["rgb_array"]
    assert env.metadata["render_fps"] == 50  # 1 / dt
    assert GymEnv("balance").metadata["render_fps"] == 100
    env.reset(seed=seeding.seed(0))
    env.step(1)
    frame = env.render()
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    envs = gymnasium.make_vec("rlcart/SwingUp-v0", num_envs=2, render_mode="rgb_array")
    assert envs.metadata["render_fps"] == pytest.approx(60)
    envs.reset(seed=seeding.seed(0))
    frames = envs.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert all(f.shape == (400, 600, 3) and f.dtype == np.uint8 for f in frames)
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert GymEnv().render() is None  # no render mode: a warning, as Gymnasium's envs


@pytest.mark.parametrize(
    "make",
    [
        lambda: GymEnv(render_mode="human"),
        lambda: gymnasium.make("rlcart/CartPole-v1", render_mode="rgb"),
        lambda: gymnasium.make_vec("rlcart/CartPole-v1", num_envs=2, render_mode="rgb"),
    ],
)
def test_unknown_render_mode_fails_at_construction(make):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium.make warns before it constructs
        with pytest.raises(ValueError, match=r"render_mode='\w+' is not supported.*'rgb_array'"):
            make()


@pytest.mark.parametrize(
    "task, action",
    [
        ("cartpole_v1", 2),
        ("cartpole_v1", -1),
        ("cartpole_v1", 0.5),
        ("cartpole_v1", np.array([1])),
        ("cartpole_v1", "left"),
        ("balance", np.array([1.5])),
        ("balance", 0.5),
        ("balance", np.array([0.1, 0.2])),
        ("balance", np.array([np.nan])),
        ("balance", ["a"]),
    ],
)
def test_action_outside_the_space_is_rejected(task, action):
    env = GymEnv(task)
    env.reset(seed=seeding.seed(0))
    space = str(env.action_space).replace("(", r"\(").replace(")", r"\)")
    with pytest.raises(ValueError, match=rf"action .+ is not in the action space {space}"):
        env.step(action)


def test_step_before_reset():
    with pytest.raises(gymnasium.error.ResetNeeded):
        GymEnv().step(0)
    with pytest.raises(gymnasium.error.ResetNeeded):
        GymVectorEnv(2).step(np.zeros(2, int))


def test_reset_options_are_rejected():
    with pytest.raises(ValueError, match=r"reset options are not supported; got \['low'\]"):
        GymEnv().reset(options={"low": -0.1})


# --- the vector env -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def cartpole_vec():
    """SAME_STEP (the functional env's own mode): the tests of its info format use it."""
    return gymnasium.make_vec(
        "rlcart/CartPole-v1", num_envs=N, autoreset_mode=AutoresetMode.SAME_STEP
    )


def _rollout(envs, seed, steps: int, actions_seed: int = 0):
    """Observations [steps + 1, N, 4] of `steps` random-action steps after reset(seed)."""
    rng = seeding.rng(actions_seed)
    obs = [envs.reset(seed=seed)[0]]
    for _ in range(steps):
        obs.append(envs.step(rng.integers(0, 2, envs.num_envs))[0])
    return np.stack(obs)


def test_vector_spaces_and_dtypes(cartpole_vec):
    envs = cartpole_vec
    assert isinstance(envs, GymVectorEnv) and isinstance(envs, gymnasium.vector.VectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    single = gymnasium.make("rlcart/CartPole-v1")
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space == gymnasium.vector.utils.batch_space(single.observation_space, N)
    assert envs.action_space == gymnasium.spaces.MultiDiscrete([2] * N)
    obs, info = envs.reset(seed=seeding.seed(0))
    assert obs.shape == (N, 4) and obs.dtype == np.float32 and info == {}
    assert obs in envs.observation_space
    obs, reward, term, trunc, info = envs.step(envs.action_space.sample())
    assert obs in envs.observation_space and obs.flags.writeable
    assert reward.shape == term.shape == trunc.shape == (N,)
    assert (reward.dtype, term.dtype, trunc.dtype) == (np.float32, np.bool_, np.bool_)
    balance = gymnasium.make_vec("rlcart/Balance-v0", num_envs=2)
    assert balance.action_space == gymnasium.spaces.Box(-1, 1, (2, 1), np.float32)
    balance.reset(seed=seeding.seed(0))
    assert balance.step(np.full((2, 1), 0.5))[0].shape == (2, 4)


def test_vector_seeding(cartpole_vec):
    envs, s = cartpole_vec, seeding.seed(3)
    first = _rollout(envs, s, 40)
    np.testing.assert_array_equal(_rollout(envs, s, 40), first)
    np.testing.assert_array_equal(_rollout(envs, [s, s + 1, s + 2, s + 3], 40), first)  # s + i
    assert not np.array_equal(_rollout(envs, s + 1, 40)[0], first[0])
    # reset() goes on with each env's own stream: deterministic after a seeded reset.
    envs.reset(seed=s)
    again = envs.reset()[0]
    envs.reset(seed=s)
    np.testing.assert_array_equal(envs.reset()[0], again)
    assert not np.array_equal(again, first[0])
    # None leaves an env's stream alone; the others restart.
    envs.reset(seed=s)
    mixed = envs.reset(seed=[s, None, s + 2, None])[0]
    np.testing.assert_array_equal(mixed[[0, 2]], first[0][[0, 2]])
    np.testing.assert_array_equal(mixed[[1, 3]], again[[1, 3]])


def test_vector_seeds_of_any_size(cartpole_vec):
    """Seeds >= 2**32 are accepted, as by Gymnasium's own vector envs: each 32-bit word of
    the seed counts, and a seed below 2**32 keeps its stream."""
    big = 2**40 + 7
    first = _rollout(cartpole_vec, big, 20)
    np.testing.assert_array_equal(_rollout(cartpole_vec, [big + i for i in range(N)], 20), first)
    assert not np.array_equal(_rollout(cartpole_vec, seeding.seed(7), 20)[0], first[0])
    assert not np.array_equal(
        _rollout(cartpole_vec, 2**32, 20)[0], _rollout(cartpole_vec, 0, 20)[0]
    )
    assert _rollout(cartpole_vec, 2**200, 20).shape == first.shape


def test_vector_env_i_depends_only_on_its_seed(cartpole_vec):
    # One batch of N against N single-env batches, the same actions: vmap equals a loop.
    seeds = [seeding.seed(11 + i) for i in range(N)]
    batch = _rollout(cartpole_vec, seeds, 40)
    single = gymnasium.make_vec("rlcart/CartPole-v1", num_envs=1, autoreset_mode="SameStep")
    rng = seeding.rng(0)
    actions = rng.integers(0, 2, (40, N))
    for i, seed in enumerate(seeds):
        obs = [single.reset(seed=seed)[0]]
        obs += [single.step(actions[t, i : i + 1])[0] for t in range(40)]
        np.testing.assert_array_equal(np.stack(obs)[:, 0], batch[:, i])


def test_vector_physics_is_gymnasiums(cartpole_vec):
    """Every step of every env (the final observation where an episode ended) against
    Gymnasium's CartPoleEnv stepped from the same state; float32 round-off apart."""
    envs, reference = cartpole_vec, CartPoleEnv()
    reference.reset(seed=seeding.seed(0))
    rng = seeding.rng(1)
    obs, _ = envs.reset(seed=seeding.seed(7))
    episodes = 0
    for _ in range(80):
        actions = rng.integers(0, 2, N)
        new_obs, reward, term, trunc, info = envs.step(actions)
        for i in range(N):
            reference.state = obs[i].astype(np.float64)
            reference.steps_beyond_terminated = None
            expected, _, expected_term, *_ = reference.step(int(actions[i]))
            done = term[i] or trunc[i]
            got = info["final_obs"][i] if done else new_obs[i]
            np.testing.assert_allclose(got, expected, atol=2e-6)
            assert term[i] == expected_term and reward[i] == 1.0
            episodes += done
        obs = new_obs
    assert episodes >= 5


def test_vector_same_step_autoreset(cartpole_vec):
    envs = cartpole_vec
    obs, _ = envs.reset(seed=seeding.seed(0))
    rng = seeding.rng(0)
    for _ in range(200):
        obs, reward, term, trunc, info = envs.step(rng.integers(0, 2, N))
        if term.any():
            break
    assert term.any(), "no episode ended in 200 random steps"
    done = term | trunc
    assert set(info) == {"final_obs", "_final_obs", "final_info", "_final_info"}
    np.testing.assert_array_equal(info["_final_obs"], done)
    np.testing.assert_array_equal(info["_final_info"], done)
    assert info["final_obs"].dtype == object and info["final_info"] == {}
    for i in range(N):
        final = info["final_obs"][i]
        if not done[i]:
            assert final is None
            continue
        assert final.shape == (4,) and final.dtype == np.float32
        assert abs(final[0]) > 2.4 or abs(final[2]) > 12 * 2 * np.pi / 360  # it fell
        assert np.all(np.abs(obs[i]) <= 0.05)  # ... and a new episode has begun
        assert envs.unwrapped.state.time[i] == 0
    envs.step(np.zeros(N, int))  # the new episodes go on (their physics: the test above)
    assert np.all(envs.unwrapped.state.time[done] == 1)


def test_vector_info_format_is_sync_vector_envs():
    """Truncation with both: rlcart's vector env and Gymnasium's SyncVectorEnv over
    CartPole-v1 in SAME_STEP mode give the same infos, structure and types."""
    ours = gymnasium.make_vec(
        "rlcart/CartPole-v1", num_envs=2, max_episode_steps=3, autoreset_mode="SameStep"
    )
    assert ours.unwrapped.params.max_steps == 3  # Gymnasium's name for max_steps
    sync = gymnasium.make_vec(
        "CartPole-v1",
        num_envs=2,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        max_episode_steps=3,
    )
    for envs in (ours, sync):
        envs.reset(seed=seeding.seed(0))
        infos = [envs.step(np.array([0, 1]))[4] for _ in range(3)]
        assert infos[:2] == [{}, {}]
        assert set(infos[2]) == {"final_obs", "_final_obs", "final_info", "_final_info"}
        assert infos[2]["final_obs"].dtype == object and infos[2]["final_obs"][0].shape == (4,)
        assert infos[2]["_final_obs"].dtype == np.bool_ and infos[2]["_final_obs"].all()
        assert infos[2]["final_info"] == {}


@pytest.mark.skipif(
    tuple(int(p) for p in gymnasium.__version__.split(".")[:2]) < (1, 4),
    reason="Gymnasium < 1.4's vector RecordEpisodeStatistics counts as if autoreset were "
    "NEXT_STEP whatever the env's autoreset_mode (gymnax 1.1, the bench extra, pins < 1.4)",
)
def test_vector_works_with_gymnasium_episode_statistics():
    envs = gymnasium.wrappers.vector.RecordEpisodeStatistics(
        gymnasium.make_vec(
            "rlcart/CartPole-v1", num_envs=2, max_steps=5, autoreset_mode=AutoresetMode.SAME_STEP
        )
    )
    envs.reset(seed=seeding.seed(0))
    for t in range(1, 11):
        *_, trunc, info = envs.step(np.array([0, 1]))
        assert trunc.all() == (t % 5 == 0)
    np.testing.assert_array_equal(info["episode"]["l"], [5, 5])  # SAME_STEP counted right
    np.testing.assert_array_equal(info["episode"]["r"], [5.0, 5.0])


def test_vector_default_is_next_step_as_gymnasiums_cartpole():
    """NEXT_STEP, Gymnasium's default: a step that ends an episode returns its last
    observation; the next one ignores the action and returns the new episode's first
    observation with reward 0 and both flags False. Same physics and same start as
    Gymnasium's CartPoleVectorEnv (its state set to ours): the same steps, step for step."""
    ours = gymnasium.make_vec("rlcart/CartPole-v1", num_envs=N)
    theirs = gymnasium.make_vec("CartPole-v1", num_envs=N, vectorization_mode="vector_entry_point")
    assert ours.metadata["autoreset_mode"] == theirs.metadata["autoreset_mode"]
    assert ours.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, _ = ours.reset(seed=seeding.seed(0))
    theirs.reset(seed=seeding.seed(0))
    theirs.unwrapped.state = obs.T.astype(np.float64)
    ended, restarts = np.zeros(N, bool), 0
    for _ in range(25):
        a = ours.step(np.ones(N, int))
        b = theirs.step(np.ones(N, int))
        assert a[4] == {}
        restarted = ended
        np.testing.assert_array_equal(a[1], b[1])  # rewards: 0 on the restart step
        np.testing.assert_array_equal(a[2], b[2])
        np.testing.assert_array_equal(a[3], b[3])
        same = ~restarted & ~np.any(restarted)  # the starts differ after a restart
        np.testing.assert_allclose(a[0][same], b[0][same], rtol=1e-4, atol=1e-5)
        if restarted.any():
            assert np.all(a[1][restarted] == 0) and np.all(np.abs(a[0][restarted]) <= 0.05)
            assert np.all(ours.unwrapped.state.time[restarted] == 0)
            restarts += 1
            break
        ended = a[2] | a[3]
    assert restarts == 1


def test_vector_disabled_autoreset_and_reset_mask():
    envs = gymnasium.make_vec("rlcart/CartPole-v1", num_envs=N, autoreset_mode="Disabled")
    envs.reset(seed=seeding.seed(0))
    for _ in range(15):
        obs, *_, term, trunc, info = envs.step(np.ones(N, int))
    assert term.all() and info == {}  # fallen, and nothing restarted them
    mask = np.array([True, False, True, False])
    new, _ = envs.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(new[~mask], obs[~mask])
    assert np.all(np.abs(new[mask]) <= 0.05)
    np.testing.assert_array_equal(envs.unwrapped.state.time, [0, 15, 0, 15])
    with pytest.raises(ValueError, match=r"reset_mask'\] has shape \(2,\)"):
        envs.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(ValueError, match=r"autoreset_mode='later' is invalid.*'NextStep'"):
        gymnasium.make_vec("rlcart/CartPole-v1", num_envs=2, autoreset_mode="later")


def _run_wrapped(envs, steps: int, action):
    envs.reset(seed=seeding.seed(0))
    out = [envs.step(action) for _ in range(steps)]
    return envs, out


@pytest.mark.parametrize(
    "wrapper",
    [
        gymnasium.wrappers.vector.RecordEpisodeStatistics,
        gymnasium.wrappers.vector.NormalizeObservation,
        gymnasium.wrappers.vector.NormalizeReward,
    ],
    ids=lambda w: w.__name__,
)
def test_vector_wrappers_as_on_gymnasiums_cartpole(wrapper):
    """Gymnasium's vector wrappers take make_vec's default env, and give what they give on
    Gymnasium's CartPole under the same policy (episodes of ~10 steps, so NEXT_STEP's
    restarts are exercised): the same output types, episode statistics and running
    normalisation (starts differ, so statistically)."""
    right = np.ones(16, int)
    ours, a = _run_wrapped(
        wrapper(gymnasium.make_vec("rlcart/CartPole-v1", num_envs=16)), 300, right
    )
    theirs, b = _run_wrapped(
        wrapper(
            gymnasium.make_vec("CartPole-v1", num_envs=16, vectorization_mode="vector_entry_point")
        ),
        300,
        right,
    )
    for x, y in zip(a[-1][:4], b[-1][:4], strict=True):
        assert (x.shape, x.dtype) == (y.shape, y.dtype)
    if wrapper is gymnasium.wrappers.vector.RecordEpisodeStatistics:
        ours_l = np.concatenate([o[4]["episode"]["l"][o[4]["_episode"]] for o in a if o[4]])
        theirs_l = np.concatenate([o[4]["episode"]["l"][o[4]["_episode"]] for o in b if o[4]])
        assert abs(len(ours_l) - len(theirs_l)) < 0.05 * len(theirs_l)
        assert abs(ours_l.mean() - theirs_l.mean()) < 0.5  # about 9.4 steps
    elif wrapper is gymnasium.wrappers.vector.NormalizeObservation:
        np.testing.assert_allclose(ours.obs_rms.mean, theirs.obs_rms.mean, atol=0.05)
        np.testing.assert_allclose(ours.obs_rms.var, theirs.obs_rms.var, rtol=0.1)
    else:
        np.testing.assert_allclose(ours.return_rms.var, theirs.return_rms.var, rtol=0.1)


def test_vector_action_wrappers_on_a_continuous_task():
    """ClipAction and RescaleAction on Balance-v0's Box(-1, 1) action: 1.5 is clipped to 1,
    and RescaleAction(-2, 2)'s 2 is the env's 1 (the same next state)."""
    make = lambda: gymnasium.make_vec("rlcart/Balance-v0", num_envs=4)
    full = np.ones((4, 1), np.float32)
    runs = {
        "plain": (make(), full),
        "clip": (gymnasium.wrappers.vector.ClipAction(make()), 1.5 * full),
        "rescale": (gymnasium.wrappers.vector.RescaleAction(make(), -2.0, 2.0), 2 * full),
    }
    obs = {}
    for name, (envs, action) in runs.items():
        envs.reset(seed=seeding.seed(0))
        obs[name] = envs.step(action)[0]
    np.testing.assert_array_equal(obs["clip"], obs["plain"])
    # the rescaled action may be 1 within a float32 ulp, and x or x_dot near 0: absolute too
    np.testing.assert_allclose(obs["rescale"], obs["plain"], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda e: e.reset(seed=-1), r"seed=-1 is invalid"),
        (lambda e: e.reset(seed=True), r"seed=True is invalid; expected None or an integer >= 0"),
        (lambda e: e.reset(seed=[1, 2]), r"seed has 2 entries; expected num_envs=4"),
        (lambda e: e.reset(seed=[0, 1, 2, "3"]), r"seed\[3\]='3' is invalid"),
        (lambda e: e.step(np.array([0, 1, 2, 0])), r"action .* not in the action space Multi"),
        (lambda e: e.step(np.zeros(4)), r"action .*float64.* not in the action space"),
        (lambda e: e.step(np.zeros(3, int)), r"action .* not in the action space"),
    ],
)
def test_vector_bad_input(cartpole_vec, call, message):
    cartpole_vec.reset(seed=seeding.seed(0))
    with pytest.raises(ValueError, match=message):
        call(cartpole_vec)


def test_vector_num_envs_is_checked():
    with pytest.raises(ValueError, match=r"num_envs=0 is invalid; expected an integer >= 1"):
        GymVectorEnv(0)


# --- the double pendulum ------------------------------------------------------------------


def test_double_pendulum_ids_step_as_the_env():
    """rlcart/InvertedDoublePendulum-v5, single and vector, steps as rlcart's Env does from
    the same state (its whole env state round-trips through the adapter), truncates itself
    and renders."""
    env = gymnasium.make("rlcart/InvertedDoublePendulum-v5", render_mode="rgb_array")
    base = env.unwrapped
    obs, _ = env.reset(seed=seeding.seed(0))
    assert obs.shape == (9,) and env.action_space.shape == (1,)
    assert env.metadata["render_fps"] == pytest.approx(20)
    rng = np.random.default_rng(seeding.seed(1))
    for _ in range(20):
        before = base.state
        action = rng.uniform(-1, 1, (1,)).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(action)
        state, expected, term, _ = base.env.transition(before, jnp.asarray(action), base.params)
        np.testing.assert_allclose(obs, base.env.observation(state), rtol=1e-5, atol=1e-5)
        assert reward == pytest.approx(float(expected), rel=1e-5)
        assert terminated == bool(term) and not truncated
        for field in ("q", "v", "sensed_q", "limit_force", "time"):
            np.testing.assert_allclose(
                getattr(base.state, field), getattr(state, field), rtol=1e-5, atol=1e-5
            )
        if terminated:
            break
    assert env.render().shape == (400, 600, 3)
    envs = gymnasium.make_vec("rlcart/InvertedDoublePendulum-v5", num_envs=3, max_steps=4)
    obs, _ = envs.reset(seed=seeding.seed(2))
    assert obs.shape == (3, 9)
    for _ in range(4):
        obs, reward, terminated, truncated, _ = envs.step(np.zeros((3, 1), np.float32))
    assert truncated.all() and not terminated.any()
    obs, reward, terminated, truncated, _ = envs.step(np.zeros((3, 1), np.float32))
    assert (reward == 0).all() and not (terminated | truncated).any()  # the next episode starts
    assert (np.asarray(envs.unwrapped.state.time) == 0).all()
