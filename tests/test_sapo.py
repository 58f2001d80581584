"""SAPO's pieces: the soft return's gradient against float64 finite differences, the
temperature moving towards the target entropy from either side, the critics' soft targets,
and a short learning run on swingup."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import seeding
from jax.test_util import check_grads

import rlcart
from agents.algorithms.sapo import SAPOConfig, actor_loss, make_networks, make_sapo
from agents.training.cli import compose_config
from agents.training.trainer import run

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SMALL = dict(actor_hidden=(8,), critic_hidden=(8,), num_minibatches=1, critic_iterations=2)


def _agent(task: str, num_envs: int, config: SAPOConfig, **env):
    venv, params = rlcart.make_vec(task, num_envs, **env)
    return venv, params, make_sapo(config, venv, params, 10_000)


def test_soft_return_gradient_matches_finite_differences(x64):
    """d(loss)/d(actor) of a 4-step double swing-up window, float64: through the simulator,
    the actions' and the entropy's reparameterised draws (the tanh's log-determinant) and the
    two critics' mean bootstrap values. double_swingup's reward is smooth everywhere and
    nothing terminates it; its premises, made true: no truncation cuts the window (every
    clock starts at 0), the log-std sits inside its clip's bounds and the normalised
    observations inside the normaliser's clip."""
    config = SAPOConfig(horizon=4, **SMALL)
    venv, params, agent = _agent("double_swingup", 2, config)
    f64 = lambda tree: jax.tree.map(lambda x: x.astype(jnp.float64), tree)
    state = agent.init(seeding.key(0))
    env = state.env_state.env.replace(time=jnp.zeros_like(state.env_state.env.time))
    size = state.obs.shape[-1]
    obs_norm = state.obs_norm.replace(mean=jnp.zeros(size), var=jnp.full(size, 100.0))
    state = state.replace(
        actor=f64(state.actor),
        critics=f64(state.critics),
        env_state=state.env_state.replace(env=env),
        obs_norm=obs_norm,
    )
    networks = make_networks(config)
    # One compile for the premises' window and every evaluation of the differences.
    loss = jax.jit(lambda actor: actor_loss(networks, venv, params, config, actor, state))
    _, (_, _, _, window, raw_obs, entropy) = loss(state.actor)
    assert not bool(window.done.any())
    assert float(jnp.abs(obs_norm.apply(raw_obs)).max()) < 9.0
    log_std = networks[0].apply(state.actor, obs_norm.apply(raw_obs))[..., 1]
    assert (
        config.min_log_std + 0.5
        < float(log_std.min())
        < float(log_std.max())
        < config.max_log_std - 0.5
    )
    assert bool(jnp.all(jnp.isfinite(entropy))) and float(jnp.abs(entropy).max()) > 0
    check_grads(
        lambda actor: loss(actor)[0], (state.actor,), order=1, modes=("rev",), atol=1e-6,
        rtol=1e-6, eps=1e-6,
    )  # fmt: skip


def _with_log_std(actor, value: float):
    """The actor with its log-std head's weights 0 and bias `value`: every state's log-std
    is `value` (clipped to the config's bounds)."""
    dense = sorted(k for k in actor["params"] if k.startswith("Dense"))[-1]
    last = actor["params"][dense]
    kernel, bias = last["kernel"].at[:, 1].set(0.0), last["bias"].at[1].set(value)
    params = {**actor["params"], dense: {"kernel": kernel, "bias": bias}}
    return {**actor, "params": params}


def test_temperature_moves_towards_the_target_entropy():
    """With std 1 (log-std 0) the policy's entropy is above the target (-0.5 for one
    action): one update lowers alpha. With std e^-5 (the clip's floor) it is far below:
    alpha rises. The critics each move, and every metric is finite."""
    config = SAPOConfig(horizon=4, **SMALL)
    _, _, agent = _agent("swingup", 8, config)
    update = jax.jit(agent.update)
    for log_std, direction in ((0.0, -1), (-5.0, 1)):
        state = agent.init(seeding.key(1))
        state = state.replace(actor=_with_log_std(state.actor, log_std))
        new, metrics = update(state)
        above = float(metrics["train/entropy"]) > float(metrics["train/target_entropy"])
        assert above == (direction < 0), (log_std, metrics["train/entropy"])
        moved = float(new.log_alpha) - float(state.log_alpha)
        assert np.sign(moved) == direction, (log_std, moved)
        leaves = zip(*map(jax.tree.leaves, (state.critics, new.critics)), strict=True)
        for before, after in leaves:  # [num_critics, ...]: each critic moved
            assert all(not np.allclose(a, b) for a, b in zip(before, after, strict=True))
        finite = [np.isfinite(v) for k, v in metrics.items() if not k.startswith("train/ep")]
        assert all(finite), metrics


# A short SAPO run on swingup (its tuned config: 64 envs x 32-step windows = 2,048 env steps
# per update), 120 updates in 2 chunks of 60.
SAPO_SMALL = (
    "agent=sapo",
    "env=swingup",
    "total_steps=245_760",
    "log_every=60",
    "eval_envs=256",
    "stop_when_solved=false",
)


def test_sapo_learns_swingup(tmp_path):
    """Doing nothing scores about -1950; 120 SAPO updates (0.25 M env steps) bring the pole
    up: over 10 seeds (500-509, vmapped) the final return was -468 to -401 and the success
    0.988-1.0."""
    cfg = compose_config(CONFIGS, "progress=false", seeding.seed_arg(), *SAPO_SMALL)
    summary = run(cfg, tmp_path / "sapo")
    final = summary["final_eval"]
    assert final["return_mean"][0] > -700 and final["success"][0] > 0.8, final
