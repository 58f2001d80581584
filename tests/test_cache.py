"""The caches of `cache_dir` (on by default): JAX's persistent compilation cache and the
program store (agents.training.compilation). A second process with the same config, or with
only numbers changed (data: float agent fields, physics constants, the seed), loads every
program from the store without lowering it; a changed static field gets new entries (never a
wrong one); a bad entry is compiled again; `cache_dir=null` turns both off. Outcomes are
read from summary.json's `programs` (JAX's cache-hit and cache-miss events, the store's
outcome), not from times."""

import ast
import json
import os
import pickle
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest
import seeding

from agents.hparams import data_fields
from agents.training import compilation
from agents.training.cli import compose_config
from agents.training.compilation import ProgramStore, static_config
from agents.training.config import TrainConfig, default_cache_dir, parse_config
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


def _key_kind(entry: Path) -> str:
    """ "config" or "lowered": which key a store entry holds, read from the entry itself."""
    body = entry.read_bytes()[len(compilation._MAGIC) + compilation._DIGEST_SIZE :]
    return ast.literal_eval(pickle.loads(body)["key"])[0]


def _entries(cache: Path) -> dict[tuple[str, str], Path]:
    """The store's entries by (program, key kind), for a store that holds one config."""
    entries = {}
    for path in sorted((cache / "programs").glob("*.bin")):
        entries[path.name.split("-")[0], _key_kind(path)] = path
    return entries


def test_second_process_compiles_from_the_cache(tmp_path, run_script):
    cache = tmp_path / "cache"
    first = _train(run_script, tmp_path / "first", f"cache_dir={cache}")
    # The store is the run's one cache: JAX's own holds nothing (compilation.open_store).
    assert sorted(p.name for p in cache.iterdir()) == ["programs"]
    stored = sorted(p.name for p in (cache / "programs").iterdir())
    assert set(first["programs"]) == {"init", "chunk", "evaluate"}
    assert _outcomes(first) == _outcomes(first, "store") == {"miss"}
    # Each program under its config key and under its lowered text.
    first_entries = _entries(cache)
    assert sorted(first_entries) == [
        (name, kind) for name in ("chunk", "evaluate", "init") for kind in ("config", "lowered")
    ]

    # The same config: every program loaded from the store, nothing lowered or compiled.
    second = _train(run_script, tmp_path / "second", f"cache_dir={cache}")
    assert _outcomes(second) == _outcomes(second, "store") == {"hit"}
    assert {program["lower_s"] for program in second["programs"].values()} == {0.0}
    assert sorted(p.name for p in (cache / "programs").iterdir()) == stored
    assert second["policy_checksum"] == first["policy_checksum"]

    # Changed numbers (a learning rate, a decay, a pole mass, the seed): every program from
    # the cache, and the result of the same numbers trained without it.
    changed = _train(run_script, tmp_path / "changed", f"cache_dir={cache}", base=NUMBERS)
    assert _outcomes(changed) == _outcomes(changed, "store") == {"hit"}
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
    assert set(stored) < {p.name for p in (cache / "programs").iterdir()}
    uncached = _train(run_script, tmp_path / "uncached", "cache_dir=null", base=STATIC)
    assert _outcomes(uncached) == _outcomes(uncached, "store") == {"off"}
    assert uncached["policy_checksum"] == static["policy_checksum"]
    assert uncached["final_eval"] == static["final_eval"]

    # Bad entries (one overwritten, one that others could write): each refused with a
    # warning naming it and removed, the program found by its lowered text instead, and the
    # result the first run's.
    overwritten = first_entries["chunk", "config"]
    shared = first_entries["evaluate", "config"]
    overwritten.write_bytes(b"not a program")
    shared.chmod(0o666)
    again = _train(run_script, tmp_path / "again", f"cache_dir={cache}")
    for path in (overwritten, shared):
        assert any(path.name in line and "not loaded" in line for line in again["stderr"])
    assert again["programs"]["init"]["store"] == "hit"
    assert again["policy_checksum"] == first["policy_checksum"]
    # written again, from this run
    assert _key_kind(overwritten) == _key_kind(shared) == "config"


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


# Every number the program store's key leaves out
# (agents.training.compilation.static_config), changed at once: each agent's data fields,
# every float physics constant, the randomisation ranges and the seed.
_PHYSICS = ("gravity", "cart_mass", "pole_mass", "pole_half_length", "force_max", "dt")
_AGENTS = {
    "apg": ("agent=apg", "num_envs=8", "agent.horizon=4", "total_steps=64", "log_every=2"),
    "ppo": ("agent=ppo", "env=cartpole_v1", "num_envs=8", "agent.num_steps=4",
            "agent.num_minibatches=2", "total_steps=64", "log_every=2"),
    "shac": ("agent=shac", "env=swingup", "num_envs=8", "agent.horizon=4",
             "agent.critic_iterations=2", "total_steps=64", "log_every=2"),
    "gippo": ("agent=gippo", "env=swingup", "num_envs=8", "agent.horizon=4",
              "agent.critic_iterations=2", "agent.fit_steps=2", "agent.update_epochs=2",
              "total_steps=64", "log_every=2"),
    "sapo": ("agent=sapo", "env=swingup", "num_envs=8", "agent.horizon=4",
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


def _flip_bit(path: Path, bit: int) -> None:
    data = bytearray(path.read_bytes())
    data[bit // 8] ^= 1 << (bit % 8)
    path.write_bytes(bytes(data))


def test_damaged_and_misplaced_entries_never_change_the_result(tmp_path, run_script):
    """As an attacker of the store would: a bit flipped inside a stored chunk, and another
    config's entries (agent.horizon=5, log_every=1) copied under this config's names. Each
    run equals the uncached run (policy checksum, evaluation), saying what it refused."""
    reference = _train(run_script, tmp_path / "reference", "cache_dir=null")
    cache, other = tmp_path / "cache", tmp_path / "other"
    _train(run_script, tmp_path / "first", f"cache_dir={cache}")
    entries = _entries(cache)
    _train(run_script, tmp_path / "horizon", f"cache_dir={other}", "agent.horizon=5")
    horizon = _entries(other)

    def same_as_reference(summary):
        assert summary["policy_checksum"] == reference["policy_checksum"]
        assert summary["final_eval"] == reference["final_eval"]
        assert summary["env_steps"] == reference["env_steps"]

    chunk = entries["chunk", "config"]
    _flip_bit(chunk, 8 * chunk.stat().st_size // 2)  # inside the pickled executable
    damaged = _train(run_script, tmp_path / "damaged", f"cache_dir={cache}")
    assert any(chunk.name in line and "sha256" in line for line in damaged["stderr"])
    same_as_reference(damaged)

    # Another config's chunk under both of this chunk's names: refused, compiled here.
    for kind in ("config", "lowered"):
        entries["chunk", kind].write_bytes(horizon["chunk", kind].read_bytes())
    misplaced = _train(run_script, tmp_path / "misplaced", f"cache_dir={cache}")
    refused = [line for line in misplaced["stderr"] if "another key's program" in line]
    assert len(refused) == 2, misplaced["stderr"]
    assert misplaced["programs"]["chunk"]["store"] == "miss"
    same_as_reference(misplaced)

    for path in (other / "programs").iterdir():
        path.unlink()
    _train(run_script, tmp_path / "log_every", f"cache_dir={other}", "log_every=1")
    log_every = _entries(other)
    for name in ("chunk", "evaluate"):
        entries[name, "config"].write_bytes(log_every[name, "config"].read_bytes())
    swapped = _train(run_script, tmp_path / "swapped", f"cache_dir={cache}")
    assert sum("another key's program" in line for line in swapped["stderr"]) == 2
    same_as_reference(swapped)


def test_a_changed_total_steps_loads_its_programs_from_the_store(tmp_path, run_script):
    """APG's programs do not depend on total_steps, which its store key holds: the first run
    with another total_steps finds them by their lowered text (lowered, not compiled), and
    the second by its own key (not even lowered)."""
    cache = tmp_path / "cache"
    _train(run_script, tmp_path / "first", f"cache_dir={cache}")
    longer = "total_steps=1280"
    found = _train(run_script, tmp_path / "found", f"cache_dir={cache}", longer)
    assert _outcomes(found, "store") == {"hit"}
    assert all(program["lower_s"] > 0 for program in found["programs"].values())
    second = _train(run_script, tmp_path / "second", f"cache_dir={cache}", longer)
    assert _outcomes(second, "store") == {"hit"}
    assert {program["lower_s"] for program in second["programs"].values()} == {0.0}
    uncached = _train(run_script, tmp_path / "uncached", "cache_dir=null", longer)
    assert second["policy_checksum"] == found["policy_checksum"] == uncached["policy_checksum"]


def test_any_flipped_bit_or_another_keys_entry_is_refused_and_removed(tmp_path):
    """An entry's magic, digest, key and program: one bit flipped anywhere (64 places across
    it, its first and last byte among them), or another key's entry under its name, and the
    store refuses it with a warning and removes it; the intact entry loads and runs."""
    from rlcart.folders import private_folder

    store = ProgramStore(private_folder(tmp_path / "programs"), "a static config")
    device = jax.devices()[0]
    x, y = jnp.arange(8.0), jnp.arange(4.0)
    program = jax.jit(lambda v: jnp.sin(v) * 3.0)
    key, other = store.key("f", (x,)), store.key("f", (y,))
    payload = store.serialize(program.lower(x).compile())
    store.write(other, store.serialize(program.lower(y).compile()))
    path = tmp_path / "programs" / key.file_name

    def fails():
        raise AssertionError("a loaded program's first call failed")

    store.write(key, payload)
    size = path.stat().st_size
    loaded = store.load(key, device, fails)
    assert loaded is not None
    assert jnp.array_equal(loaded(x), program(x))
    for bit in sorted({0, 8 * size - 1, *seeding.rng(3).integers(0, 8 * size, 62)}):
        store.write(key, payload)
        _flip_bit(path, int(bit))
        with pytest.warns(UserWarning, match="not loaded .*; removed, compiling it"):
            assert store.load(key, device, fails) is None, bit
        assert not path.exists(), bit
    path.write_bytes((tmp_path / "programs" / other.file_name).read_bytes())
    path.chmod(0o600)
    with pytest.warns(UserWarning, match="another key's program"):
        assert store.load(key, device, fails) is None
    assert not path.exists()


def test_a_stored_program_whose_first_call_fails_is_dropped_and_compiled(tmp_path):
    """An entry that loads but whose first call fails (as a program JAX loaded from its own
    cache and then serialized does: "Function ... not found"): removed, the program compiled
    here for that call, and stored in its place."""
    from rlcart.folders import private_folder

    store = ProgramStore(private_folder(tmp_path / "programs"), "a static config")
    x = jnp.linspace(0.0, 1.0, 3)
    key = store.key("f", (x,))
    path = tmp_path / "programs" / key.file_name
    store.write(key, b"a program")

    def broken(x):
        raise RuntimeError("Function copy_fusion not found")

    rebuilt = []

    def rebuild():
        rebuilt.append(1)
        return jax.jit(jnp.cos).lower(x).compile()

    stored = compilation.Stored(broken, store, key, b"a program", rebuild)
    with pytest.warns(UserWarning, match="its first call failed: Function copy_fusion not found"):
        assert jnp.array_equal(stored(x), jnp.cos(x))
    assert jnp.array_equal(stored(x), jnp.cos(x)) and rebuilt == [1]  # compiled once
    assert path.is_file()
    again = store.load(key, jax.devices()[0], rebuild)  # the rebuilt program, stored
    assert jnp.array_equal(again(x), jnp.cos(x)) and rebuilt == [1]


def test_an_entry_that_cannot_be_removed_is_ignored_and_reported_once(tmp_path, monkeypatch):
    from rlcart.folders import private_folder

    store = ProgramStore(private_folder(tmp_path / "programs"), "a static config")
    x = jnp.zeros(3)
    key = store.key("f", (x,))
    store.write(key, b"not the program")  # a sound entry holding a payload that is no program

    def refuse(self, missing_ok=False):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "unlink", refuse)
    with pytest.warns(
        UserWarning, match=r"cannot be removed \(.*Permission denied\), so it is ign"
    ):
        assert store.load(key, jax.devices()[0], None) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # reported once: not read, nor warned of, again
        assert store.load(key, jax.devices()[0], None) is None
        store.write(key, b"another")  # nor written over
