"""A system and its task from outside rlcart: the module docs/adding_a_system.md shows,
installed as a package of its own with an `rlcart.tasks` entry point, is found by
`rlcart.make`, `gymnasium.make`, `rlcart.render`, `train.py env=pendulum` and `evaluate.py`
with no edit to rlcart; and every registered system, built in or plugged in, is one module."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import seeding

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "adding_a_system.md"


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory):
    """The environment of a process with the page's module installed: on sys.path, with
    its distribution's metadata naming the entry point."""
    root = tmp_path_factory.mktemp("system_plugin")
    (module,) = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)
    (root / "my_pendulum.py").write_text(module)
    dist = root / "my_pendulum-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-pendulum\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[rlcart.tasks]\npendulum = my_pendulum\n")
    return dict(os.environ, PYTHONPATH=f"{root}{os.pathsep}{ROOT}")


def _run(args, env, cwd, timeout=300):
    result = subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


CHECK = """
import dataclasses, inspect
import gymnasium, jax, jax.numpy as jnp, numpy as np
import rlcart, rlcart.adapters.gym
import my_pendulum

task = rlcart.get_task("pendulum")  # through the entry point: nothing imported it by name
assert task is my_pendulum.PENDULUM
for name in rlcart.registered():  # one module per system: its params, state and step
    system = rlcart.get_task(name).system
    home = inspect.getmodule(system.params_cls).__name__
    assert inspect.getmodule(system.state_cls).__name__ == home, name
    assert inspect.getmodule(system.step).__name__ == home, name
    assert home.startswith("rlcart.systems.") or home == "my_pendulum", (name, home)

env = gymnasium.make("plugin/Pendulum-v0")
obs, _ = env.reset(seed=SEED)
obs, reward, terminated, truncated, _ = env.step(np.ones(1, np.float32))
assert obs.shape == (3,) and np.isfinite(reward) and not terminated
envs = gymnasium.make_vec("plugin/Pendulum-v0", num_envs=4)
obs, _ = envs.reset(seed=SEED)
assert envs.step(np.ones((4, 1), np.float32))[0].shape == (4, 3)

venv, params = rlcart.make_vec("pendulum", 8, mass=1.5)
obs, state = venv.reset(jax.random.key(SEED), params)
frames = rlcart.render.render(params, state.env, width=64, height=48)
assert frames.shape == (8, 48, 64, 3) and frames.std() > 0
try:
    rlcart.make("pendulum", mass=-1.0)
except ValueError as err:
    assert "PendulumParams.mass=-1.0 is invalid" in str(err), err
else:
    raise AssertionError("a negative mass should be refused")
print("ok")
"""


def test_the_plugged_in_system_works_as_a_built_in_one(plugin_env, tmp_path):
    out = _run(["-c", CHECK.replace("SEED", str(seeding.seed(0)))], plugin_env, tmp_path)
    assert out.strip().endswith("ok")


def test_the_plugged_in_task_trains_with_train_py_and_evaluates(plugin_env, tmp_path):
    run_dir = tmp_path / "run"
    out = _run(
        [
            str(ROOT / "train.py"),
            "agent=ppo",
            "env=pendulum",
            "env.overrides.mass=1.2",
            seeding.seed_arg(),
            "num_envs=16",
            "agent.num_steps=16",
            "total_steps=2048",
            "eval_envs=16",
            "progress=false",
            f"run_dir={run_dir}",
        ],
        plugin_env,
        tmp_path,
    )
    assert "ppo on pendulum" in out
    config = json.loads((run_dir / "config.json").read_text())
    assert config["env"]["name"] == "pendulum" and config["env"]["overrides"]["mass"] == 1.2
    out = _run(
        [str(ROOT / "evaluate.py"), f"run_dir={run_dir}", "eval_envs=8", "render=true"],
        plugin_env,
        tmp_path,
    )
    result = json.loads((run_dir / "eval.json").read_text())
    assert len(result["return_mean"]) == 1 and result["non_finite_values"] == 0
    assert list((run_dir / "videos").iterdir())
