"""Shared fixtures. Float64 tests run inside `jax.enable_x64(True)`."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest

# No test renders with MuJoCo's OpenGL: without a GL backend, `import mujoco` does not load
# glfw, whose import runs a Python subprocess to read the library's version (in one CI run
# that spawn failed with EFAULT inside an xdist worker at collection).
os.environ.setdefault("MUJOCO_GL", "disable")


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


ROOT = Path(__file__).resolve().parents[1]


def _run_script(name: str, *args: str, cwd, env=None, timeout: int = 600):
    """`python <repo>/<name> args...` in `cwd`, its output captured."""
    return subprocess.run(
        [sys.executable, str(ROOT / name), *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


@pytest.fixture(scope="session")
def run_script():
    """The function that runs one of the repository's scripts (train.py, plot.py, ...)."""
    return _run_script
