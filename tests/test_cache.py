"""The caches of `cache_dir` (on by default): JAX's persistent compilation cache and the
program store (agents.training.programs). A second process with the same config, or with
only numbers changed (data: float agent fields, physics constants, the seed), loads every
program from the store without lowering it; a changed static field gets new entries (never a
wrong one); a bad entry is compiled again; `cache_dir=null` turns both off. Outcomes are
read from summary.json's `programs` (JAX's cache-hit and cache-miss events, the store's
outcome), not from times."""

import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest
import seeding

from agents.hparams import data_fields
from agents.training.cli import compose_config
from agents.training.config import TrainConfig, default_cache_dir, parse_config
from agents.training.programs import ProgramStore, static_config
from agents.training.trainer import Trainer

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
    return {
        **json.loads((run_dir / "summary.json").read_text()),
        "stderr": result.stderr.splitlines(),
    }


def _outcomes(summary, kind: str = "cache") -> set[str]:
    return {program[kind] for program in summary["programs"].values()}


def test_second_process_compiles_from_the_cache(tmp_path, run_script):
    cache = tmp_path / "cache"
    first = _train(run_script, tmp_path / "first", f"cache_dir={cache}")
    entries = sorted(p.name for p in cache.iterdir())
    stored = sorted(p.name for p in (cache / "programs").iterdir())
    assert set(first["programs"]) == {"init", "chunk", "evaluate"}
    assert _outcomes(first) == _outcomes(first, "store") == {"miss"} and entries
    assert [name.split("-")[0] for name in stored] == ["chunk", "evaluate", "init"]

    # The same config: every program loaded from the store, nothing lowered or compiled.
    second = _train(run_script, tmp_path / "second", f"cache_dir={cache}")
    assert _outcomes(second) == _outcomes(second, "store") == {"hit"}
    assert {program["lower_s"] for program in second["programs"].values()} == {0.0}
    assert sorted(p.name for p in cache.iterdir()) == entries  # nothing new to write
    assert sorted(p.name for p in (cache / "programs").iterdir()) == stored
    assert second["policy_checksum"] == first["policy_checksum"]

    # Changed numbers (a learning rate, a decay, a pole mass, the seed): every program from
    # the cache, and the result of the same numbers trained without it.
    changed = _train(run_script, tmp_path / "changed", f"cache_dir={cache}", base=NUMBERS)
    assert _outcomes(changed) == _outcomes(changed, "store") == {"hit"}
    assert sorted(p.name for p in cache.iterdir()) == entries
    assert sorted(p.name for p in (cache / "programs").iterdir()) == stored
    fresh = _train(run_script, tmp_path / "changed_uncached", "cache_dir=null", base=NUMBERS)
    assert _outcomes(fresh) == {"off"}
    assert fresh["policy_checksum"] == changed["policy_checksum"] != first["policy_checksum"]
    assert fresh["final_eval"] == changed["final_eval"]

    # Another batch size and other widths are other programs: new entries, and the same
    # result as no cache.
    static = _train(run_script, tmp_path / "static", f"cache_dir={cache}", base=STATIC)
    for name in ("init", "chunk"):
        assert static["programs"][name]["cache"] == static["programs"][name]["store"] == "miss"
    assert set(entries) < {p.name for p in cache.iterdir()}
    assert set(stored) < {p.name for p in (cache / "programs").iterdir()}
    uncached = _train(run_script, tmp_path / "uncached", "cache_dir=null", base=STATIC)
    assert _outcomes(uncached) == _outcomes(uncached, "store") == {"off"}
    assert uncached["policy_checksum"] == static["policy_checksum"]
    assert uncached["final_eval"] == static["final_eval"]

    # Bad entries (one overwritten, one that others could write): each refused with a
    # warning naming it and removed, the program compiled again (from JAX's cache), and the
    # result the first run's.
    programs = cache / "programs"
    (programs / stored[0]).write_bytes(b"not a program")
    (programs / stored[1]).chmod(0o666)
    again = _train(run_script, tmp_path / "again", f"cache_dir={cache}")
    for name in stored[:2]:
        assert any(name in line and "not loaded" in line for line in again["stderr"]), name
        assert not (programs / name).exists()
    assert again["programs"][stored[2].split("-")[0]]["store"] == "hit"
    assert again["policy_checksum"] == first["policy_checksum"]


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


# Every number the program store's key leaves out (agents.training.programs.static_config),
# changed at once: each agent's data fields, every float physics constant, the
# randomisation ranges and the seed.
_PHYSICS = ("gravity", "cart_mass", "pole_mass", "pole_half_length", "force_max", "dt")
_AGENTS = {
    "apg": ("agent=apg", "num_envs=8", "agent.horizon=4", "total_steps=64", "log_every=2"),
    "ppo": ("agent=ppo", "env=cartpole_v1", "num_envs=8", "agent.num_steps=4",
            "agent.num_minibatches=2", "total_steps=64", "log_every=2"),
    "shac": ("agent=shac", "env=swingup", "num_envs=8", "agent.horizon=4",
             "agent.critic_iterations=2", "total_steps=64", "log_every=2"),
}  # fmt: skip


def _changed_numbers(spec, agent_config, params) -> list[str]:
    """Overrides moving every data field of the agent and every float physics constant."""
    changed = []
    for name in data_fields(spec.config_cls):
        value = getattr(agent_config, name)
        changed.append(f"agent.{name}={value * 0.9 + 0.01 if value <= 1 else value * 1.1}")
    changed += [f"env.overrides.{n}={float(getattr(params, n)) * 1.05}" for n in _PHYSICS]
    return changed


@pytest.mark.parametrize("agent", sorted(_AGENTS))
def test_numbers_the_store_key_leaves_out_lower_to_the_same_programs(agent):
    """The store's key leaves out what enters the programs as data; so changing all of that
    at once must lower init, chunk and evaluate to the very same text (a number baked into
    a program as a constant would show here), under the same key."""
    configs = Path(__file__).resolve().parents[1] / "configs"
    base = (*_AGENTS[agent], "eval_envs=8", "env.randomize.cart_mass=[0.9,1.1]")
    first = parse_config(compose_config(configs, *base, seeding.seed_arg()))
    trainer = Trainer(*first)
    changed = (
        *base[:-1],
        "env.randomize.cart_mass=[0.8,1.3]",
        *_changed_numbers(first[1], first[2], trainer.env_params),
        seeding.seed_arg(7),
    )
    second = parse_config(compose_config(configs, *changed))
    assert second[0] != first[0] and second[2] != first[2]
    store = ProgramStore(Path("/nonexistent"), static_config(*first))
    programs, keys = [], []  # the init program's store key: its arguments are real arrays
    for config in (first, second):
        trainer = Trainer(*config)
        assert static_config(*config) == static_config(*first)
        seed_keys = trainer.seed_keys()
        state = jax.eval_shape(trainer.init_fn(), trainer.data, seed_keys)
        chunk_index = jnp.int32(0)
        lowered = {
            "init": trainer.init_fn().lower(trainer.data, seed_keys),
            "chunk": trainer.chunk_fn().lower(trainer.data, state),
            "evaluate": trainer.chunk_eval_fn().lower(trainer.data, state, seed_keys, chunk_index),
        }
        programs.append({name: low.as_text() for name, low in lowered.items()})
        keys.append(store.key("init", (trainer.data, seed_keys)))
    for name in ("init", "chunk", "evaluate"):
        assert programs[0][name] == programs[1][name], name
    assert keys[0] == keys[1]
