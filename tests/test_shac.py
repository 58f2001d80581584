"""SHAC's pieces against references: TD(lambda) targets against a Python loop of weighted
n-step returns, the actor loss's gradient against float64 finite differences through a
termination and a truncation, the critic's bootstrap at a truncation; a short learning run
on swingup and its resume."""

import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from jax.test_util import check_grads

import rlcart
from agents.algorithms.shac import SHACConfig, actor_loss, make_networks, make_shac
from agents.short_horizon import Window, td_lambda_targets
from agents.training import run_directory
from agents.training.cli import compose_config
from agents.training.config import parse_config
from agents.training.trainer import Trainer, run

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _lambda_return_loop(reward, next_value, done, gamma, lam):
    """The lambda-return of each step of one env, written from its definition: the
    (1 - lam) lam^(n-1)-weighted average of the n-step returns inside the step's segment (up
    to its episode's end or the window's end), the segment's full return taking the
    remaining weight lam^(K-1). The n-step return from t sums n rewards and bootstraps from
    the value after the n-th step."""
    steps = len(reward)
    targets = np.zeros(steps)
    for t in range(steps):
        end = t
        while end < steps - 1 and not done[end]:
            end += 1
        k = end - t + 1  # steps from t to the segment's end, inclusive
        n_step = []
        for n in range(1, k + 1):
            ret = sum(gamma**i * reward[t + i] for i in range(n))
            n_step.append(ret + gamma**n * next_value[t + n - 1])
        weights = [(1 - lam) * lam ** (n - 1) for n in range(1, k)] + [lam ** (k - 1)]
        targets[t] = sum(w * g for w, g in zip(weights, n_step, strict=True))
    return targets


def test_td_lambda_targets_match_a_python_loop():
    rng = seeding.rng(0)
    steps, envs, gamma, lam = 9, 4, 0.97, 0.8
    reward = rng.normal(size=(steps, envs))
    next_value = rng.normal(size=(steps, envs))
    done = rng.random((steps, envs)) < 0.25
    done[3, 0] = done[8, 1] = True  # an episode end mid-window and one on the last step
    window = Window(
        obs=jnp.zeros((steps, envs, 1)),
        reward=jnp.asarray(reward),
        done=jnp.asarray(done),
        next_value=jnp.asarray(next_value),
    )
    got = np.asarray(td_lambda_targets(window, gamma, lam))
    for n in range(envs):
        want = _lambda_return_loop(reward[:, n], next_value[:, n], done[:, n], gamma, lam)
        np.testing.assert_allclose(got[:, n], want, rtol=1e-5, atol=1e-5)
    # lambda = 0: one-step TD targets. In float32 each of the two terms (|x| < 5) rounds by
    # up to 3e-7, so the bound is absolute: where they cancel (a target of 0.01 from terms
    # of 1, as seed offset 555 drew), a relative one fails on the last bit.
    np.testing.assert_allclose(
        td_lambda_targets(window, gamma, 0.0), reward + gamma * next_value, rtol=0, atol=1e-6
    )


def _state(task: str, num_envs: int, config: SHACConfig, total_steps: int = 10_000, **env):
    venv, params = rlcart.make_vec(task, num_envs, **env)
    agent = make_shac(config, venv, params, total_steps)
    return venv, params, agent, agent.init(seeding.key(0))


def _kinks(act, venv, params, actor, state, horizon: int):
    """(gaps [horizon, num_envs, 7], obs [horizon, num_envs, 4]): at each step of
    actor_loss's window (the same keys), how far the state the step reaches lies inside the
    termination limits (theta_limit - |theta|, x_limit - |x|), the action from 0 (the
    reward's |force|) and each normalised observation the actor sees from the normaliser's
    clip at 10: where a balance window's loss has a kink or a jump; and the observation
    after each step."""

    def env_step(carry, t):
        env_state, obs = carry
        key_act, key_env = jax.random.split(jax.random.fold_in(state.key, t))
        action = act((actor, state.obs_norm), obs, key_act, False)
        unclipped = 10.0 - jnp.abs(state.obs_norm.apply(obs))  # 0 where it clips
        obs, env_state, _, _, _, info = venv.step(key_env, env_state, action, params)
        reached = info["final_obs"]  # [x, x_dot, theta, theta_dot]
        limits = jnp.stack(
            [params.theta_limit - jnp.abs(reached[:, 2]), params.x_limit - jnp.abs(reached[:, 0])],
            -1,
        )
        return (env_state, obs), (jnp.concatenate([limits, action, unclipped], -1), obs)

    _, out = jax.lax.scan(env_step, (state.env_state, state.obs), jnp.arange(horizon))
    return out


# check_grads moves the actor by eps along a standard normal direction: the window's loss
# is smooth there if each kink's gap is far beyond what such a move changes it by, eps times
# the norm of the gap's gradient (times 100: a direction's projection seldom exceeds 4).
FD_EPS = 1e-6


def _clear_of_kinks(act, venv, params, state, horizon: int) -> bool:
    """Whether no step of the window lies within the differences' reach of a kink."""
    gaps_of = lambda actor: _kinks(act, venv, params, actor, state, horizon)[0]
    gaps, reach = jnp.abs(gaps_of(state.actor)), jax.jacrev(gaps_of)(state.actor)
    reach = jnp.sqrt(sum((leaf**2).sum(range(3, leaf.ndim)) for leaf in jax.tree.leaves(reach)))
    return bool(jnp.all(gaps > 100 * FD_EPS * reach))


def test_actor_loss_gradient_matches_finite_differences(x64):
    """d(loss)/d(actor) of a 16-step window through the simulator, the reparameterised
    noise, the observation normalisation and the target critic's bootstrap values, float64,
    on a window with terminations (a tight angle limit) and truncations (max_steps 10).

    Its premises, made true: the loss is smooth on the differences' scale. The normaliser's
    statistics are set (variance 0.1): those of the init's 8 starts (variance about 5e-4)
    multiply the policy's gain by some 45, and through 16 steps of that closed loop the loss
    turns over on a 1e-4 scale of the parameters, where a 1e-6 central difference is off by
    up to 1% (measured). And no step of the window lies within the differences' reach of a
    kink (a termination's limit, a force of 0, the normaliser's clip): checked, and a draw
    that misses it is drawn again."""
    config = SHACConfig(horizon=16, actor_hidden=(8,), critic_hidden=(8,), num_minibatches=1)
    venv, params, agent, _ = _state("balance", 8, config, theta_limit=0.1, max_steps=10)
    _, _, act, value = make_networks(config)
    f64 = lambda tree: jax.tree.map(lambda x: x.astype(jnp.float64), tree)
    for draw in range(10):
        state = agent.init(seeding.key(draw))
        obs_norm = state.obs_norm.replace(
            mean=jnp.array([0.01, -0.02, 0.005, 0.03]), var=jnp.full(4, 0.1)
        )
        critic = f64(state.critic)
        state = state.replace(actor=f64(state.actor), critic=critic, target=critic)
        # Env 0 starts where it crosses the angle limit on the first step (by 0.015 rad),
        # so the window has a termination whatever the draw; max_steps 10 in a 16-step
        # window gives the truncations.
        env = state.env_state.env
        env = env.replace(theta=env.theta.at[0].set(0.095), theta_dot=env.theta_dot.at[0].set(2.0))
        env_state = state.env_state.replace(env=env)
        state = state.replace(env_state=env_state, obs=venv.observation(env), obs_norm=obs_norm)
        if _clear_of_kinks(act, venv, params, state, config.horizon):
            break
    else:
        pytest.fail("no draw of 10 keeps the window clear of its kinks")

    def loss(actor):
        return actor_loss(act, value, venv, params, config, actor, state)

    _, (env_state, _, _, window, raw_obs) = loss(state.actor)
    replayed = _kinks(act, venv, params, state.actor, state, config.horizon)[1]
    np.testing.assert_array_equal(replayed[:-1], raw_obs[1:])  # the window the gaps are of
    terminated = window.done & (window.next_value == 0.0)
    truncated = window.done & ~terminated
    assert terminated.any() and truncated.any()
    objective = lambda actor: loss(actor)[0]
    check_grads(
        objective, (state.actor,), order=1, modes=("rev",), atol=1e-6, rtol=1e-6, eps=FD_EPS
    )
    grad = jax.grad(objective)(state.actor)
    assert float(jnp.abs(grad["log_std"]).sum()) > 0  # the std is learned through the return


def test_critic_bootstraps_a_truncation_from_final_obs():
    """swingup never terminates: the same window with max_steps 12 and 240 is the same
    trajectory until the time limit cuts the first; there its value after step 12 (index 11)
    is the target critic's value of the cut state (what the uncut run steps to), not of the
    reset state it continues from, and its TD(lambda) target bootstraps from that value."""
    config = SHACConfig(horizon=20, num_minibatches=1)
    runs = {}
    for max_steps in (12, 240):
        venv, params, _, state = _state("swingup", 4, config, max_steps=max_steps)
        state = state.replace(env_state=venv.reset(seeding.key(1), params)[1])
        state = state.replace(obs=venv.observation(state.env_state.env))
        _, _, act, value = make_networks(config)
        _, aux = actor_loss(act, value, venv, params, config, state.actor, state)
        runs[max_steps] = aux
    cut, whole = runs[12][3], runs[240][3]
    assert bool(cut.done[11].all()) and not bool(cut.done[:11].any()) and not whole.done.any()
    np.testing.assert_allclose(cut.next_value[:12], whole.next_value[:12], rtol=1e-5, atol=1e-6)
    assert not np.allclose(cut.obs[12], whole.obs[12])  # the cut run continues from a reset
    targets = td_lambda_targets(cut, config.gamma, config.td_lambda)
    np.testing.assert_allclose(
        targets[11], cut.reward[11] + config.gamma * whole.next_value[11], rtol=1e-5
    )


def test_shac_update_moves_actor_critic_and_target():
    """One update: actor and critic change, the target moves a (1 - alpha) part of the way
    to the critic, and the metrics are finite."""
    config = SHACConfig(horizon=8, critic_iterations=2, num_minibatches=2)
    _, _, agent, state = _state("swingup", 16, config)
    new, metrics = jax.jit(agent.update)(state)
    for name in ("actor", "critic"):
        before, after = jax.tree.leaves(getattr(state, name)), jax.tree.leaves(getattr(new, name))
        assert any(not np.allclose(a, b) for a, b in zip(before, after, strict=True)), name
    alpha = config.target_alpha
    leaves = map(jax.tree.leaves, (state.target, new.critic, new.target))
    for t0, c, t1 in zip(*leaves, strict=True):
        np.testing.assert_allclose(t1, alpha * t0 + (1 - alpha) * c, rtol=1e-5, atol=1e-7)
    assert all(np.isfinite(v) for k, v in metrics.items() if not k.startswith("train/episode"))


# A short SHAC run on swingup (its tuned config: 64 envs x 32-step windows = 2,048 env steps
# per update), 240 updates in 4 chunks of 60, a checkpoint after each.
SHAC_SMALL = (
    "agent=shac",
    "env=swingup",
    "num_envs=64",
    "total_steps=491_520",
    "log_every=60",
    "eval_envs=256",
    "checkpoint_every=1",
    "stop_when_solved=false",
)


def _cfg(*overrides: str) -> dict:
    return compose_config(CONFIGS, "progress=false", seeding.seed_arg(), *overrides)


def _final_params(run_dir: Path):
    newest = run_directory.latest_checkpoint(run_dir / "checkpoints")
    return jax.tree.leaves(run_directory.checkpoint_state(newest))


@pytest.fixture(scope="module")
def shac_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("shac")
    return run_dir, run(_cfg(*SHAC_SMALL), run_dir)


def test_shac_learns_swingup(shac_run):
    """Doing nothing scores about -1950 and the untrained policy as badly or worse (-30,800
    to -1,755 over 20 seeds, success at most 0.004); 240 SHAC updates (0.49 M env steps)
    bring the pole up: over 20 seeds (vmapped) the final return was -430 to -345 and the
    success 0.89-1.0. (At 0.33 M env steps, mid-way up the learning curve, the spread was
    -1,068 to -419 and 0.22-0.97: too wide for a bound with a margin.)"""
    trainer = Trainer(*parse_config(_cfg(*SHAC_SMALL)))
    state = trainer.init_fn()(trainer.data, trainer.seed_keys())
    untrained = jax.device_get(trainer.eval_fn()(trainer.data, state, trainer.seed_keys()))
    _, summary = shac_run
    final = summary["final_eval"]
    assert untrained["return_mean"][0] < -1200 and untrained["success"][0] < 0.05, untrained
    assert final["return_mean"][0] > -800 and final["success"][0] > 0.5, final


def test_shac_resume_equals_uninterrupted(shac_run, tmp_path):
    """Keep only the checkpoint after chunk 1, resume: the same actor, critic, target,
    optimiser and env state, bit for bit."""
    run_dir, _ = shac_run
    resumed = tmp_path / "resumed"
    shutil.copytree(run_dir / "checkpoints", resumed / "checkpoints")
    for later in sorted((resumed / "checkpoints").glob("ckpt_*.msgpack"))[1:]:
        later.unlink()
    summary = run(_cfg(*SHAC_SMALL, "resume=true"), resumed)
    assert summary["chunks_run"] == 2
    for a, b in zip(_final_params(run_dir), _final_params(resumed), strict=True):
        np.testing.assert_array_equal(a, b)


def test_mixed_gradient_estimators_agree_in_expectation(x64):
    """agent.gradient=mixed weighs two estimates of one gradient: the analytic one and the
    likelihood ratio's. Both are unbiased for the window return's gradient (swingup's
    dynamics and reward are continuous), so over 2,048 envs their per-env difference has
    mean 0 within its standard error, component by component (|z| < 5 for all of them; a
    sign or discount error in either moves many components by far more). The analytic
    gradient is the plain SHAC gradient (its mean is minus actor_loss's gradient, float64),
    and the
    likelihood ratio's per-env variance is the larger (why the mixed weight favours the
    analytic gradient on swingup)."""
    from agents.algorithms.shac import per_env_gradients

    config = SHACConfig(
        horizon=4, actor_hidden=(8,), critic_hidden=(8,), num_minibatches=1, gradient="mixed"
    )
    venv, params, _, state = _state("swingup", 2048, config)
    actor_net, _, act, value = make_networks(config)
    analytic, likelihood, loss, _ = jax.jit(
        lambda s: per_env_gradients(actor_net, value, venv, params, config, s)
    )(state)
    plain = jax.grad(lambda a: actor_loss(act, value, venv, params, config, a, state)[0])
    for a, p in zip(
        jax.tree.leaves(analytic), jax.tree.leaves(jax.jit(plain)(state.actor)), strict=True
    ):
        np.testing.assert_allclose(-a.mean(0), p, rtol=1e-9, atol=1e-12)
    n = 2048
    for a, lr in zip(jax.tree.leaves(analytic), jax.tree.leaves(likelihood), strict=True):
        diff = (a - lr).reshape(n, -1)
        z = diff.mean(0) / (diff.std(0) / np.sqrt(n) + 1e-12)
        assert float(jnp.abs(z).max()) < 5.0, z
    variance = lambda g: sum(float(x.reshape(n, -1).var(0).sum()) for x in jax.tree.leaves(g))
    assert variance(likelihood) > variance(analytic)
