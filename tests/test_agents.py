"""Agent pieces against references: GAE against a Python loop, the PPO loss against
hand-worked numbers, the APG window gradient against float64 finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from jax.test_util import check_grads

import rlcart
from agents.algorithms.apg import APGConfig, make_actor, window_loss
from agents.algorithms.ppo import Transition, compute_gae, ppo_loss
from agents.parts import EpisodeStats, ObsNorm


def _gae_loop(reward, value, final_value, terminated, truncated, last_value, gamma, lam):
    """GAE written out step by step for one env."""
    steps = len(reward)
    advantages = np.zeros(steps)
    next_advantage = 0.0
    for t in reversed(range(steps)):
        done = terminated[t] or truncated[t]
        if terminated[t]:
            next_value = 0.0
        elif truncated[t]:
            next_value = final_value[t]  # bootstrap from the state the time limit cut
        else:
            next_value = value[t + 1] if t + 1 < steps else last_value
        delta = reward[t] + gamma * next_value - value[t]
        next_advantage = delta + gamma * lam * (0.0 if done else next_advantage)
        advantages[t] = next_advantage
    return advantages


def test_gae_matches_python_loop():
    rng = seeding.rng(0)
    steps, envs = 40, 5
    reward, value, final_value = (rng.normal(size=(steps, envs)) for _ in range(3))
    terminated = rng.random((steps, envs)) < 0.08
    truncated = (rng.random((steps, envs)) < 0.08) & ~terminated
    last_value = rng.normal(size=envs)
    traj = Transition(
        obs=None,
        action=None,
        log_prob=None,
        value=jnp.asarray(value),
        reward=jnp.asarray(reward),
        terminated=jnp.asarray(terminated),
        truncated=jnp.asarray(truncated),
        final_value=jnp.asarray(final_value),
    )
    adv, targets = compute_gae(traj, jnp.asarray(last_value), 0.99, 0.95)
    for e in range(envs):
        expect = _gae_loop(
            reward[:, e],
            value[:, e],
            final_value[:, e],
            terminated[:, e],
            truncated[:, e],
            last_value[e],
            0.99,
            0.95,
        )
        np.testing.assert_allclose(adv[:, e], expect, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(targets, np.asarray(adv) + value, rtol=1e-5, atol=1e-5)
    assert truncated.any() and terminated.any()


def test_ppo_loss_hand_worked():
    """Two samples worked by hand (clip 0.2, vf 0.5, entropy 0.01):
    ratios 1.5 and 0.5, advantages +1 and -1 (already standardised) -> clipped surrogate
    terms -1.2 and +0.8 -> policy loss -0.2; new values 0.5 and -0.1 from old 0 and 0 with
    targets 1 and 0 -> clipped-value squared errors 0.64 and 0.01 -> value loss
    0.5 * 0.325 = 0.1625; entropies 1 and 2 -> 1.5; total -0.2 + 0.08125 - 0.015."""
    old = jnp.log(jnp.array([0.2, 0.4]))
    batch = Transition(
        obs=None,
        action=None,
        log_prob=old,
        value=jnp.zeros(2),
        reward=None,
        terminated=None,
        truncated=None,
        final_value=None,
    )
    new_log_prob = old + jnp.log(jnp.array([1.5, 0.5]))
    total, parts = ppo_loss(
        new_log_prob,
        jnp.array([0.5, -0.1]),
        jnp.array([1.0, 2.0]),
        batch,
        jnp.array([1.0, -1.0]),
        jnp.array([1.0, 0.0]),
        clip_eps=0.2,
        vf_coef=0.5,
        ent_coef=0.01,
    )
    np.testing.assert_allclose(parts["loss/policy"], -0.2, rtol=1e-6)
    np.testing.assert_allclose(parts["loss/value"], 0.1625, rtol=1e-6)
    np.testing.assert_allclose(parts["loss/entropy"], 1.5, rtol=1e-6)
    np.testing.assert_allclose(total, -0.13375, rtol=1e-6)


def test_apg_window_gradient_matches_finite_differences(x64):
    """d(-return)/d(policy params) of a 30-step window through the simulator and the
    observation normalisation, float64."""
    config = APGConfig(horizon=30, hidden=(8,))
    # No termination (limits no start reaches): a window that crosses one has a jump, and no
    # derivative to compare. A tenth of the initial weights keeps the closed loop near its
    # linearisation: with full-size random weights some seeds' 30-step loss curves so much
    # that central differences at eps 1e-6 miss by more than the tolerance (4 of 20 seeds by
    # 1e3-1e6 times it); scaled, the largest miss in 20 seeds was 0.6% of the tolerance.
    venv, params = rlcart.make_vec("balance", 8, theta_limit=100.0, x_limit=1e6)
    network, act = make_actor(config)
    obs, vstate = venv.reset(seeding.key(1), params)
    policy = network.init(seeding.key(1), obs[:1])
    policy = jax.tree.map(lambda p: 0.1 * p.astype(jnp.float64), policy)
    # The reward's -0.01 |force| has a kink at force 0, where a policy near zero crosses it
    # (down to 2e-6 from it in 40 draws, and within eps on some): the output bias of 0.5
    # pushes every action to about 0.46, and the premise is checked on the window's actions.
    last = policy["params"]["Dense_1"]
    last["bias"] = last["bias"] + 0.5
    stats = EpisodeStats.zeros(8)
    obs_norm = ObsNorm.identity(4).updated(obs)  # standardised inputs, as in training

    def loss(p):
        policy_params = (p, obs_norm)
        key = seeding.key(2)
        return window_loss(act, venv, params, config, policy_params, vstate, obs, stats, key)

    seen = loss(policy)[1][3]  # the observations after each step
    actions = act((policy, obs_norm), jnp.concatenate([obs[None], seen[:-1]]), None, True)
    eps = 1e-6
    assert float(jnp.abs(actions).min()) > 1e3 * eps  # every force clear of the kink
    check_grads(
        lambda p: loss(p)[0],
        (policy,),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-6,
        rtol=1e-6,
        eps=eps,
    )
    grad = jax.grad(lambda p: loss(p)[0])(policy)
    assert float(jnp.sqrt(sum(jnp.sum(g**2) for g in jax.tree.leaves(grad)))) > 1e-3


def test_obs_norm_matches_numpy():
    rng = seeding.rng(1)
    a, b = rng.normal(2.0, 3.0, size=(100, 4)), rng.normal(-1.0, 0.5, size=(50, 4))
    norm = ObsNorm.identity(4).updated(jnp.asarray(a)).updated(jnp.asarray(b))
    both = np.concatenate([a, b])
    np.testing.assert_allclose(norm.mean, both.mean(0), rtol=1e-4)
    np.testing.assert_allclose(norm.var, both.var(0), rtol=1e-4)
    assert float(norm.count) == 150


def test_episode_stats():
    stats = EpisodeStats.zeros(2)
    for reward, done in (
        ([1.0, 2.0], [False, False]),
        ([1.0, 2.0], [True, False]),
        ([5.0, 2.0], [False, True]),
    ):
        stats = stats.record(jnp.array(reward), jnp.array(done))
    stats, m = stats.summary()
    np.testing.assert_allclose(m["episode_return"], (2.0 + 6.0) / 2)
    np.testing.assert_allclose(m["episode_length"], (2 + 3) / 2)
    assert float(stats.done_count) == 0 and float(stats.ret[0]) == 5.0


def test_non_finite_gradient_is_skipped_and_counted():
    import optax

    from agents.parts import make_optimizer, skipped_updates

    opt = make_optimizer(1e-2, max_grad_norm=1.0)
    params = {"w": jnp.ones(3)}
    state = opt.init(params)
    bad = {"w": jnp.array([1.0, jnp.nan, 0.0])}
    updates, state = opt.update(bad, state, params)
    assert np.all(np.asarray(optax.apply_updates(params, updates)["w"]) == 1.0)
    assert int(skipped_updates(state)) == 1
    updates, state = opt.update({"w": jnp.ones(3)}, state, params)
    assert np.all(np.asarray(optax.apply_updates(params, updates)["w"]) < 1.0)
    assert int(skipped_updates(state)) == 1


def test_ppo_init_log_std_sets_the_initial_action_spread():
    """agent.init_log_std: PPO's learned log-std starts there (0 by default, as before), so
    a strong motor need not start from noise of its full size."""
    from agents.algorithms.ppo import PPOConfig, make_ppo

    venv, params = rlcart.make_vec("inverted_double_pendulum_v5", 4)
    for value in (0.0, -1.5):
        agent = make_ppo(PPOConfig(init_log_std=value, num_minibatches=1), venv, params, 512)
        state = agent.init(seeding.key(0))
        np.testing.assert_array_equal(np.asarray(state.params["params"]["log_std"]), [value])


def test_mixing_agents_build_on_the_double_pendulum():
    """SAPO, GI-PPO and SHAC with the mixed gradient build on the double pendulum (their
    other tests run on the cart-pole), and their update traces there to the state it started
    from (jax.eval_shape: no compile) with scalar metrics; a discrete task is refused by
    name. (bench/seeds.py trains them on every continuous task.)"""
    from agents.base import get_agent

    tasks = ("double_swingup",)
    small = {
        "sapo": dict(horizon=2, actor_hidden=(4,), critic_hidden=(4,), num_minibatches=1),
        "gippo": dict(horizon=2, hidden=(4,), critic_minibatches=1, fit_steps=1),
        "shac": dict(horizon=2, actor_hidden=(4,), critic_hidden=(4,), num_minibatches=1,
                     gradient="mixed"),
    }  # fmt: skip
    for name, values in small.items():
        spec = get_agent(name)
        for task in tasks:
            venv, params = rlcart.make_vec(task, 4)
            agent = spec.factory(spec.config_cls(**values), venv, params, 100)
            state = jax.eval_shape(agent.init, seeding.key(0))
            new, metrics = jax.eval_shape(agent.update, state)
            assert jax.tree.structure(new) == jax.tree.structure(state), (name, task)
            assert all(m.shape == () for m in metrics.values()), (name, task)
        venv, params = rlcart.make_vec("cartpole_v1", 4)
        with pytest.raises(ValueError, match=f"agent={name} needs a continuous action"):
            spec.factory(spec.config_cls(**values), venv, params, 100)
