"""JAX's persistent compilation cache, on by default (`cache_dir`): a second process with the
same config compiles every program from it, a changed config gets new entries (never a
wrong one), `cache_dir=null` turns it off. Outcomes are read from summary.json's
`programs` (JAX's cache-hit and cache-miss events), not from times."""

import json

from agents.training.config import TrainConfig, default_cache_dir

TINY = (
    "agent=apg",
    "num_envs=32",
    "agent.horizon=10",
    "total_steps=640",
    "log_every=2",
    "eval_envs=32",
    "progress=false",
)


def _train(run_script, run_dir, *overrides):
    result = run_script("train.py", *TINY, *overrides, f"run_dir={run_dir}", cwd=run_dir.parent)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads((run_dir / "summary.json").read_text())


def _outcomes(summary) -> set[str]:
    return {program["cache"] for program in summary["programs"].values()}


def test_second_process_compiles_from_the_cache(tmp_path, run_script):
    cache = tmp_path / "cache"
    first = _train(run_script, tmp_path / "first", f"cache_dir={cache}")
    entries = sorted(p.name for p in cache.iterdir())
    assert set(first["programs"]) == {"init", "chunk", "evaluate"}
    assert _outcomes(first) == {"miss"} and entries

    second = _train(run_script, tmp_path / "second", f"cache_dir={cache}")
    assert _outcomes(second) == {"hit"}
    assert sorted(p.name for p in cache.iterdir()) == entries  # nothing new to write
    assert second["policy_checksum"] == first["policy_checksum"]

    # Another batch size is another program: new entries, and the same result as no cache.
    wider = _train(run_script, tmp_path / "wider", f"cache_dir={cache}", "num_envs=64")
    assert wider["programs"]["chunk"]["cache"] == "miss"
    assert set(entries) < {p.name for p in cache.iterdir()}
    uncached = _train(run_script, tmp_path / "uncached", "cache_dir=null", "num_envs=64")
    assert _outcomes(uncached) == {"off"}
    assert uncached["policy_checksum"] == wider["policy_checksum"]
    assert uncached["final_eval"] == wider["final_eval"]


def test_default_cache_dir_follows_xdg_cache_home(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == str(tmp_path / "rlcart" / "jax")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir().endswith("/.cache/rlcart/jax")
    assert TrainConfig().cache_dir is not None  # on by default
