"""JAX's persistent compilation cache, on by default (`cache_dir`): a second process with the
same config, or with only numbers changed (data: float agent fields, physics constants, the
seed), compiles every program from it; a changed static field gets new entries (never a
wrong one); `cache_dir=null` turns it off. Outcomes are read from summary.json's
`programs` (JAX's cache-hit and cache-miss events), not from times."""

import json
import os

import seeding

from agents.training.config import TrainConfig, default_cache_dir

BASE = (
    "agent=apg",
    "num_envs=32",
    "agent.horizon=10",
    "total_steps=640",
    "log_every=2",
    "eval_envs=32",
    "progress=false",
)
TINY = (*BASE, seeding.seed_arg())
# Numbers are data: an agent's float field, a physics constant and the seed enter the
# programs as runtime values.
NUMBERS = (
    *BASE,
    "agent.learning_rate=0.02",
    "agent.lr_decay=0.99",
    "env.overrides.pole_mass=0.2",
    seeding.seed_arg(5),
)
# Static fields shape the programs: a batch size and the network's widths.
STATIC = (*TINY, "num_envs=64", "agent.hidden=[16,16]")


def _train(run_script, run_dir, *overrides, base=TINY):
    result = run_script("train.py", *base, *overrides, f"run_dir={run_dir}", cwd=run_dir.parent)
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

    # Changed numbers (a learning rate, a decay, a pole mass, the seed): every program from
    # the cache, and the result of the same numbers trained without it.
    changed = _train(run_script, tmp_path / "changed", f"cache_dir={cache}", base=NUMBERS)
    assert _outcomes(changed) == {"hit"}
    assert sorted(p.name for p in cache.iterdir()) == entries
    fresh = _train(run_script, tmp_path / "changed_uncached", "cache_dir=null", base=NUMBERS)
    assert _outcomes(fresh) == {"off"}
    assert fresh["policy_checksum"] == changed["policy_checksum"] != first["policy_checksum"]
    assert fresh["final_eval"] == changed["final_eval"]

    # Another batch size and other widths are other programs: new entries, and the same
    # result as no cache.
    static = _train(run_script, tmp_path / "static", f"cache_dir={cache}", base=STATIC)
    assert static["programs"]["init"]["cache"] == static["programs"]["chunk"]["cache"] == "miss"
    assert set(entries) < {p.name for p in cache.iterdir()}
    uncached = _train(run_script, tmp_path / "uncached", "cache_dir=null", base=STATIC)
    assert _outcomes(uncached) == {"off"}
    assert uncached["policy_checksum"] == static["policy_checksum"]
    assert uncached["final_eval"] == static["final_eval"]


def test_default_cache_dir_follows_xdg_cache_home(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == str(tmp_path / "rlcart" / "jax")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir().endswith("/.cache/rlcart/jax")
    assert TrainConfig().cache_dir is not None  # on by default


def test_a_cache_others_can_write_is_refused_and_the_run_goes_on(tmp_path, run_script):
    """A cache entry is a compiled program: one in a folder that other users can write (or
    own) is never loaded. The run warns once, naming the folder, and trains uncached."""
    shared = tmp_path / "shared_cache"
    shared.mkdir()
    if os.geteuid() == 0:
        os.chown(shared, 65534, 65534)  # another user's folder
    else:
        shared.chmod(0o777)
    run_dir = tmp_path / "run"
    result = run_script(
        "train.py", *TINY, f"cache_dir={shared}", f"run_dir={run_dir}", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]
    warned = [line for line in result.stderr.splitlines() if "compilation cache is off" in line]
    assert len(warned) == 1 and "shared_cache" in warned[0], result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert _outcomes(summary) == {"off"} and not list(shared.iterdir())
