"""Checkpoints as one verified file each: whatever is damaged or half-written is named and
passed over, pruning touches only the same run's files, and a state of another shape is
refused with a message."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding

from agents.training import run_directory
from agents.training.run_directory import CheckpointError


def _state(scale: float):
    return {"params": {"w": jnp.arange(6.0).reshape(2, 3) * scale}, "key": seeding.key(7)}


def _save(directory, index, run_id="a"):
    return run_directory.save_checkpoint(
        directory, index, _state(index), {"chunk": index, "run_id": run_id}
    )


def test_round_trip_keeps_keys_and_meta(tmp_path):
    path = _save(tmp_path, 4)
    state, meta = run_directory.restore_checkpoint(path, _state(0.0))
    np.testing.assert_array_equal(state["params"]["w"], _state(4)["params"]["w"])
    assert (
        jax.random.key_data(state["key"]).tolist() == jax.random.key_data(_state(0)["key"]).tolist()
    )
    assert meta == {"chunk": 4, "run_id": "a"}
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt_000004.msgpack"]  # one file, no .tmp


@pytest.mark.parametrize(
    "damage",
    [
        lambda data: data[: len(data) // 2],  # truncated: a write cut short
        lambda data: b"",  # empty
        lambda data: data[:100] + bytes(100) + data[200:],  # zeroed bytes in the middle
        lambda data: data[:-30] + bytes(seeding.rng(0).integers(0, 256, 30, np.uint8)),
        lambda data: bytes(seeding.rng(1).integers(0, 256, 500, np.uint8)),
    ],
)
def test_a_damaged_newest_checkpoint_is_named_and_passed_over(tmp_path, capsys, damage):
    for index in (1, 2, 3):
        _save(tmp_path, index)
    newest = tmp_path / "ckpt_000003.msgpack"
    newest.write_bytes(damage(newest.read_bytes()))
    (tmp_path / "ckpt_000004.tmp").write_bytes(b"half a checkpoint")  # killed before the rename
    assert run_directory.latest_checkpoint(tmp_path) == tmp_path / "ckpt_000002.msgpack"
    assert "ckpt_000003.msgpack" in capsys.readouterr().err
    with pytest.raises(CheckpointError, match=r"ckpt_000003.msgpack' is corrupt"):
        run_directory.restore_checkpoint(newest, _state(0.0))


def test_pruning_keeps_the_newest_three_of_this_run_only(tmp_path):
    for index in (17, 18, 19):
        _save(tmp_path, index, run_id="old")
    for index in range(5):
        _save(tmp_path, index, run_id="new")
    names = sorted(p.name for p in tmp_path.glob("*.msgpack"))
    assert names == [f"ckpt_{i:06d}.msgpack" for i in (2, 3, 4, 17, 18, 19)]


def test_a_state_of_another_shape_is_refused(tmp_path):
    path = _save(tmp_path, 1)
    other = {"params": {"w": jnp.zeros((3, 3))}, "key": seeding.key(0)}
    with pytest.raises(CheckpointError, match=r"does not fit this config's training state"):
        run_directory.restore_checkpoint(path, other)


def test_a_full_disk_leaves_the_older_checkpoints_intact(tmp_path, monkeypatch):
    _save(tmp_path, 1)

    def no_space(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(run_directory.os, "fsync", no_space)
    with pytest.raises(CheckpointError, match=r"could not write .*No space left on device"):
        _save(tmp_path, 2)
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt_000001.msgpack"]  # no .tmp
    assert run_directory.latest_checkpoint(tmp_path) == tmp_path / "ckpt_000001.msgpack"
