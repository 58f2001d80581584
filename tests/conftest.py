"""Shared fixtures. Float64 tests run inside `jax.enable_x64(True)`."""

import subprocess
import sys
from pathlib import Path

import jax
import pytest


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
