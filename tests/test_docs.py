"""The docs stay true: every Python block of README.md and docs/*.md runs as written (each
in a fresh interpreter), every relative link and image resolves, and docs/training.md's
tables of every key are the config dataclasses' (agents.training.config.key_tables)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
import seeding

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TRAINING = ROOT / "docs" / "training.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
BLOCKS = [
    (page.relative_to(ROOT).as_posix(), block)
    for page in PAGES
    for block in re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)
]
# [text](target) and ![alt](target), the target without a #fragment; code spans left out.
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def test_readme_is_short_and_has_examples():
    assert len(README.read_text().splitlines()) <= 250
    assert sum(name == "README.md" for name, _ in BLOCKS) >= 3


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_relative_links_and_images_resolve(page):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    text = re.sub(r"`[^`]*`", "", text)
    missing = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a web address or a heading on the same page
        if not (page.parent / target.split("#")[0]).exists():
            missing.append(target)
    assert not missing, f"{page.name}: {missing}"


def _shifted(block: str) -> str:
    """The block with its seeds and keys shifted by RLCART_TEST_SEED (tests/seeding.py)."""
    block = re.sub(
        r"jax\.random\.key\((\d+)\)", lambda m: f"jax.random.key({seeding.seed(int(m[1]))})", block
    )
    return re.sub(r"\bseed=(\d+)\b", lambda m: f"seed={seeding.seed(int(m[1]))}", block)


@pytest.mark.parametrize(
    "index", range(len(BLOCKS)), ids=[f"{name}-{k}" for k, (name, _) in enumerate(BLOCKS)]
)
def test_python_block_runs(index):
    name, block = BLOCKS[index]
    result = subprocess.run(
        [sys.executable, "-c", _shifted(block)], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, f"{name}: {result.stderr[-3000:]}"


def test_training_page_has_every_key_as_the_dataclasses_declare_it():
    """docs/training.md's key tables are agents.training.config.key_tables()'s output."""
    import agents  # noqa: F401  (registers the built-in agents)
    from agents.training.config import key_tables

    text = TRAINING.read_text()
    found = re.search(r"<!-- key tables: .*? -->\n(.*?)<!-- end of key tables -->", text, re.S)
    assert found, "docs/training.md has no key tables"
    assert found[1] == key_tables(), (
        "docs/training.md's key tables are stale: paste agents.training.config.key_tables()"
    )


def test_license_and_citation_match_the_package():
    """LICENSE is the Apache License 2.0 that pyproject.toml declares, and CITATION.cff
    cites the package's name and version under that licence."""
    import tomllib

    import yaml

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "Apache-2.0" and project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert citation["cff-version"] == "1.2.0" and citation["type"] == "software"
    assert citation["version"] == project["version"]
    assert citation["license"] == project["license"]
    assert citation["title"].startswith(project["name"] + ":") and citation["authors"]


def test_rendered_blocks_are_what_their_data_renders():
    """Every rendered block of README.md and docs/ (bench/render.py: the tables and quoted
    figures, from the JSON that measured them, and the tasks table, from the registry) is
    what its data renders now; `make docs` renders them again."""
    result = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "render.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr[-3000:]
    assert "<!-- rendered: tasks -->" in README.read_text()


# What a page must not hold: it says what is, and what was tried lives in commit messages.
HISTORY = {
    "a commit hash": re.compile(
        r"(?<![\w.])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}(?![\w.])"
    ),
    "'not kept'": re.compile(r"\bnot kept\b", re.I),
    "'earlier'": re.compile(r"\bearlier\b", re.I),
    "the VM's vCPUs": re.compile(r"\bvCPUs?\b"),
}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_pages_say_what_is(page):
    """No commit hash, 'not kept', 'earlier' or account of the VM's vCPUs in README.md or
    docs/ (code blocks included: a hash there is history too)."""
    found = [
        f"line {number}: {what}: {line.strip()[:100]}"
        for number, line in enumerate(page.read_text().splitlines(), 1)
        for what, pattern in HISTORY.items()
        if pattern.search(line)
    ]
    assert not found, "\n".join(found)


def test_history_patterns_catch_what_they_name():
    assert HISTORY["a commit hash"].search("measured at 73fc991 on")
    for fact in ("x = 0.00019021", "theta = -7.0970666e-05", "a tolerance of 1e-15", "decade"):
        assert not HISTORY["a commit hash"].search(fact)
    assert HISTORY["'earlier'"].search("the earlier defaults")
    assert HISTORY["the VM's vCPUs"].search("idle vCPUs halt")
