"""Shared fixtures. Float64 tests run inside `jax.enable_x64(True)`."""

import jax
import pytest


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield
