"""A third-party agent, defined outside rlcart's packages and found through the
`rlcart.agents` entry-point group, trains through the trainer and through train.py, with
no config file of its own (its command-line defaults come from its config dataclass); the
registry's built-ins and overrides."""

import importlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import seeding

ROOT = Path(__file__).resolve().parents[1]

PLUGIN = textwrap.dedent(
    '''
    """Random search over a linear policy: a complete rlcart agent in a few lines."""
    import dataclasses
    import jax, jax.numpy as jnp
    from flax import struct
    from agents.base import Agent, register_agent
    from agents.hparams import hp
    from agents.parts import EpisodeStats

    @dataclasses.dataclass(frozen=True)
    class SearchConfig:
        sigma: float = hp(0.5, gt=0)
        horizon: int = hp(50, ge=1)

    @struct.dataclass
    class SearchState:
        weights: jax.Array
        best: jax.Array
        env_state: object
        obs: jax.Array
        stats: EpisodeStats
        key: jax.Array

    @register_agent("random_search", SearchConfig)
    def make(config, venv, env_params, total_steps):
        def act(w, obs, key, deterministic):
            return (obs @ w > 0).astype(jnp.int32)

        def window(w, env_state, obs, stats):
            # The mean over envs of the reward each env collects until its episode first
            # ends: every step scores 1 in CartPole-v1, so the steps survived from a start.
            def body(carry, _):
                env_state, obs, stats, alive, total = carry
                obs, env_state, r, te, tr, _ = venv.step(None, env_state, act(w, obs, None, True),
                                                         env_params)
                total = total + jnp.mean(r * alive)
                return (env_state, obs, stats.record(r, te | tr), alive & ~(te | tr), total), None
            carry = (env_state, obs, stats, jnp.ones(venv.num_envs, bool), 0.0)
            return jax.lax.scan(body, carry, None, length=config.horizon)[0]

        def init(key):
            key, key_env = jax.random.split(key)
            obs, env_state = venv.reset(key_env, env_params)
            n = venv.env.obs_size
            return SearchState(jnp.zeros(n), jnp.asarray(-jnp.inf), env_state, obs,
                               EpisodeStats.zeros(venv.num_envs), key)

        def update(state):
            key, key_noise, key_env = jax.random.split(state.key, 3)
            trial = state.weights + config.sigma * jax.random.normal(key_noise, state.weights.shape)
            trial = trial / jnp.linalg.norm(trial)  # sign(obs @ w) ignores |w|: steps stay sigma
            obs, env_state = venv.reset(key_env, env_params)  # every trial from fresh starts
            env_state, obs, stats, _, total = window(trial, env_state, obs, state.stats)
            better = total > state.best
            stats, m = stats.summary()
            new = SearchState(jnp.where(better, trial, state.weights),
                              jnp.maximum(total, state.best), env_state, obs, stats, key)
            return new, {"train/window_return": total, **{f"train/{k}": v for k, v in m.items()}}

        return Agent(init=init, update=update, act=act, policy_params=lambda s: s.weights,
                     steps_per_update=venv.num_envs * config.horizon)
    '''
)


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory):
    """A directory on sys.path holding the plugin module and its installed-distribution
    metadata (with the entry point)."""
    root = tmp_path_factory.mktemp("plugin")
    (root / "rlcart_search_plugin.py").write_text(PLUGIN)
    dist = root / "rlcart_search_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: rlcart-search-plugin\nVersion: 0.1\n"
    )
    (dist / "entry_points.txt").write_text(
        "[rlcart.agents]\nrandom_search = rlcart_search_plugin\n"
    )
    return root


def test_plugin_trains_through_the_trainer(plugin_dir, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(plugin_dir))
    importlib.invalidate_caches()
    from agents import base

    monkeypatch.setattr(base, "_entry_points_loaded", False)
    # The registration is undone afterwards: other tests in this worker list the agents.
    monkeypatch.setattr(base, "_AGENTS", dict(base._AGENTS))
    assert "random_search" in base.registered_agents()  # found through the entry point
    from agents.training.trainer import run

    cfg = {
        "agent": {"name": "random_search", "sigma": 0.5, "horizon": 100},
        "env": {"name": "cartpole_v1", "overrides": {}},
        "num_envs": 64,
        "total_steps": 64 * 100 * 30,
        "log_every": 10,
        "eval_envs": 64,
        "progress": False,
        "seed": seeding.seed(0),
    }
    summary = run(cfg, tmp_path)
    assert summary["agent"] == "random_search" and summary["env_steps"] == 192_000
    # A zero policy scores about 9.4. Over 40 seeds (20 vmapped from seed 0, 20 from 1000),
    # these 30 trials ended between 102.5 and 500: half the lowest is the bound.
    assert summary["final_eval"]["return_mean"][0] > 50


def test_plugin_trains_through_train_py(plugin_dir, tmp_path):
    env = dict(os.environ, PYTHONPATH=f"{plugin_dir}{os.pathsep}{ROOT}")
    cmd = [
        sys.executable,
        str(ROOT / "train.py"),
        "agent=random_search",
        "env=cartpole_v1",
        "agent.sigma=0.25",
        seeding.seed_arg(),
        "num_envs=64",
        "total_steps=32_000",
        "log_every=5",
        "eval_envs=64",
        "progress=false",
        f"run_dir={tmp_path / 'run'}",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "random_search on cartpole_v1" in result.stdout
    assert (tmp_path / "run" / "summary.json").is_file()
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["agent"]
    assert saved == {"name": "random_search", "sigma": 0.25, "horizon": 50}


def test_every_algorithm_module_registers_its_agent():
    """A built-in is one module in agents/algorithms/ (named as its agent): importing the
    package registers them all, with nothing else to edit."""
    import pkgutil

    import agents.algorithms
    from agents.base import get_agent

    names = [m.name for m in pkgutil.iter_modules(agents.algorithms.__path__)]
    assert {"apg", "ppo"} <= set(names)
    for name in names:
        assert get_agent(name).factory.__module__ == f"agents.algorithms.{name}"


OVERRIDE = textwrap.dedent(
    """
    import dataclasses
    from agents.base import get_agent, register_agent

    @dataclasses.dataclass(frozen=True)
    class Mine:
        pass

    @register_agent("apg", Mine, overwrite=True)  # before any get_agent call
    def make_mine(config, venv, env_params, total_steps):
        raise NotImplementedError

    assert get_agent("apg").factory is make_mine
    import agents.algorithms.apg  # noqa: F401  (the built-in does not come back)
    assert get_agent("apg").factory is make_mine
    try:
        register_agent("ppo", Mine)(make_mine)
    except ValueError as err:
        assert "agent 'ppo' is already registered; pass overwrite=True" in str(err)
    else:
        raise AssertionError("a second 'ppo' without overwrite=True should be refused")
    print("ok")
    """
)


def test_a_plugin_overrides_a_builtin_before_the_first_lookup():
    result = subprocess.run(
        [sys.executable, "-c", OVERRIDE], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-3000:]
