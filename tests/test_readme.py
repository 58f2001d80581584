"""The README's code examples run as written (each in a fresh interpreter)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
import seeding

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_examples():
    assert len(BLOCKS) >= 2


def _shifted(block: str) -> str:
    """The block with its seeds and keys shifted by RLCART_TEST_SEED (tests/seeding.py)."""
    block = re.sub(
        r"jax\.random\.key\((\d+)\)", lambda m: f"jax.random.key({seeding.seed(int(m[1]))})", block
    )
    return re.sub(r"\bseed=(\d+)\b", lambda m: f"seed={seeding.seed(int(m[1]))}", block)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index):
    result = subprocess.run(
        [sys.executable, "-c", _shifted(BLOCKS[index])], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]


def test_readme_lists_each_agents_data_and_static_fields():
    """The README's table of what recompiles is the config dataclasses' (data_fields)."""
    import dataclasses

    import agents  # noqa: F401  (registers the built-in agents)
    from agents.base import get_agent
    from agents.hparams import data_fields

    rows = dict(
        (m[1], (m[2], m[3]))
        for m in re.finditer(r"^\| `(\w+)` \| (`.*?`) \| (`.*?`) \|$", README.read_text(), re.M)
    )
    names = lambda cell: re.findall(r"`(\w+)`", cell)
    for agent in ("apg", "ppo", "shac"):
        cls = get_agent(agent).config_cls
        data, static = rows[agent]
        assert names(data) == list(data_fields(cls)), agent
        others = [f.name for f in dataclasses.fields(cls) if f.name not in data_fields(cls)]
        assert names(static) == others, agent
