"""A third-party agent, defined outside rlcart's packages and found through the
`rlcart.agents` entry-point group, trains through the driver and through train.py."""

import importlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PLUGIN = textwrap.dedent(
    '''
    """Random search over a linear policy: a complete rlcart agent in a few lines."""
    import dataclasses
    import jax, jax.numpy as jnp
    from flax import struct
    from agents.base import Agent, register_agent, require
    from agents.common import EpisodeStats

    @dataclasses.dataclass(frozen=True)
    class SearchConfig:
        sigma: float = 0.5
        horizon: int = 50

        def validate(self, where):
            require(self.sigma > 0, f"{where}.sigma", self.sigma, "> 0")

    @struct.dataclass
    class SearchState:
        weights: jax.Array
        best: jax.Array
        env_state: object
        obs: jax.Array
        stats: EpisodeStats
        key: jax.Array

    @register_agent("random_search", SearchConfig)
    def make(config, venv, env_params, num_updates):
        def act(w, obs, key, deterministic):
            return (obs @ w > 0).astype(jnp.int32)

        def window(w, env_state, obs, stats):
            def body(carry, _):
                env_state, obs, stats, total = carry
                obs, env_state, r, te, tr, _ = venv.step(None, env_state, act(w, obs, None, True),
                                                         env_params)
                return (env_state, obs, stats.record(r, te | tr), total + r.mean()), None
            carry = (env_state, obs, stats, 0.0)
            return jax.lax.scan(body, carry, None, length=config.horizon)[0]

        def init(key):
            key, key_env = jax.random.split(key)
            obs, env_state = venv.reset(key_env, env_params)
            n = venv.env.obs_size
            return SearchState(jnp.zeros(n), jnp.asarray(-jnp.inf), env_state, obs,
                               EpisodeStats.zeros(venv.num_envs), key)

        def update(state):
            key, key_noise = jax.random.split(state.key)
            trial = state.weights + config.sigma * jax.random.normal(key_noise, state.weights.shape)
            env_state, obs, stats, total = window(trial, state.env_state, state.obs, state.stats)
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
    """A directory on sys.path holding the plugin module, its installed-distribution
    metadata (with the entry point) and its Hydra config group entry."""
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
    (root / "configs" / "agent").mkdir(parents=True)
    (root / "configs" / "agent" / "random_search.yaml").write_text(
        "name: random_search\nsigma: 0.5\nhorizon: 50\n"
    )
    return root


def test_plugin_trains_through_the_driver(plugin_dir, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(plugin_dir))
    importlib.invalidate_caches()
    from agents import base

    monkeypatch.setattr(base, "_entry_points_loaded", False)
    assert "random_search" in base.registered_agents()  # found through the entry point
    import train

    cfg = {
        "agent": {"name": "random_search", "sigma": 0.5, "horizon": 50},
        "env": {
            "name": "cartpole_v1",
            "overrides": {},
            "solved_metric": "",
            "solved_threshold": 0.0,
        },
        "num_envs": 64,
        "total_steps": 64 * 50 * 20,
        "log_every": 10,
        "eval_envs": 64,
        "progress": False,
    }
    summary = train.run(cfg, tmp_path)
    assert summary["agent"] == "random_search" and summary["env_steps"] == 64_000
    assert summary["final_eval"]["return_mean"][0] > 50  # a zero policy scores about 9


def test_plugin_trains_through_train_py(plugin_dir, tmp_path):
    env = dict(os.environ, PYTHONPATH=f"{plugin_dir}{os.pathsep}{ROOT}")
    cmd = [
        sys.executable,
        str(ROOT / "train.py"),
        "agent=random_search",
        "env=cartpole_v1",
        f"hydra.searchpath=[file://{plugin_dir / 'configs'}]",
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
