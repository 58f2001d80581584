"""Runs that survive faults: signals mid-run, a run directory that belongs to one run (its
lock, a resume's allowed changes) and training that diverges."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.training import checkpoint, rundir
from agents.training.cli import compose_config
from agents.training.driver import run

ROOT = Path(__file__).resolve().parents[1]

# About 0.3 s per chunk here: long enough to be signalled mid-run, 12 chunks in all.
SIGNALLED = (
    "agent=apg",
    "num_envs=2048",
    "agent.horizon=50",
    "total_steps=2_457_600",
    "log_every=2",
    "eval_envs=64",
    "checkpoint_every=0",
    "stop_when_solved=false",
    "progress=false",
)
TINY = ("agent=apg", "num_envs=16", "agent.horizon=5", "total_steps=800", "log_every=5")


def _cfg(*overrides: str) -> dict:
    return compose_config(ROOT / "configs", "progress=false", *overrides)


def _train_py(run_dir: Path, cache: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, str(ROOT / "train.py"), *SIGNALLED, f"run_dir={run_dir}"]
    cmd += [f"cache_dir={cache}", *extra]
    return subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _event_files(run_dir: Path) -> int:
    return len(list((run_dir / "tensorboard").glob("events.out.tfevents.*")))


def _signal_mid_run(proc: subprocess.Popen, run_dir: Path, sig: int, before: int):
    """Send `sig` once the run is training (it has opened its own event file, the
    `before + 1`-th); (exit code, stderr)."""
    deadline = time.monotonic() + 300
    while _event_files(run_dir) <= before and time.monotonic() < deadline:
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    return proc.returncode, err


def test_sigterm_then_sigint_then_resume_reaches_the_uninterrupted_run(tmp_path):
    """SIGTERM (what a scheduler sends) and later SIGINT each end the run after the current
    chunk with a checkpoint, the summary and one line on how to resume, with the shell's
    exit code; resuming twice ends where the uninterrupted run ends, bit for bit."""
    cache, whole, stopped = tmp_path / "cache", tmp_path / "whole", tmp_path / "stopped"
    proc = _train_py(whole, cache)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    reference = json.loads((whole / "summary.json").read_text())

    seen = []
    for sig, extra in ((signal.SIGTERM, ()), (signal.SIGINT, ("resume=true",))):
        before = _event_files(stopped)
        code, err = _signal_mid_run(_train_py(stopped, cache, *extra), stopped, sig, before)
        summary = json.loads((stopped / "summary.json").read_text())
        assert code == 128 + sig, err[-2000:]
        assert "Traceback" not in err and f"stopped by {sig.name}" in err and "resume=true" in err
        assert summary["interrupted"] == sig.name
        assert 0 < summary["env_steps"] < reference["env_steps"]
        assert checkpoint.latest(stopped / "checkpoints") is not None
        seen.append(summary["env_steps"])
    assert seen[1] > seen[0]
    proc = _train_py(stopped, cache, "resume=true")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    final = json.loads((stopped / "summary.json").read_text())
    assert final["policy_checksum"] == reference["policy_checksum"]
    assert final["interrupted"] is None and final["env_steps"] == reference["env_steps"]
    evaluated = subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), f"run_dir={stopped}", f"cache_dir={cache}"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]


def test_a_second_writer_stops_and_a_stale_lock_is_taken_over(tmp_path, capsys):
    run_dir = tmp_path / "run"
    with rundir.Lock(run_dir):
        holder = subprocess.run(
            [sys.executable, str(ROOT / "train.py"), *TINY, f"run_dir={run_dir}"],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=300,
        )
    assert holder.returncode == 2 and f"is in use by process {os.getpid()}" in holder.stderr
    assert not (run_dir / "config.json").exists()  # it wrote nothing
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    (run_dir / rundir.LOCK).write_text(json.dumps({"host": os.uname().nodename, "pid": gone.pid}))
    run(_cfg(*TINY), run_dir)
    assert "is gone" in capsys.readouterr().err
    assert not (run_dir / rundir.LOCK).exists()  # released at the end


def test_resume_refuses_a_changed_config_and_allows_watching_keys(tmp_path):
    run_dir = tmp_path / "run"
    run(_cfg(*TINY, "checkpoint_every=1"), run_dir)
    before = (run_dir / "config.json").read_bytes()
    for change, names in (
        (("agent.learning_rate=0.5",), "agent.learning_rate (0.01 -> 0.5)"),
        (("num_envs=32",), "num_envs (16 -> 32)"),
        (("env.overrides.pole_mass=0.2",), "env.overrides.pole_mass (None -> 0.2)"),
    ):
        with pytest.raises(ValueError, match=r"resume=true in .* with a changed config: "):
            try:
                run(_cfg(*TINY, "checkpoint_every=1", "resume=true", *change), run_dir)
            except ValueError as err:
                assert names in str(err), err
                raise
        assert (run_dir / "config.json").read_bytes() == before
    summary = run(_cfg(*TINY, "checkpoint_every=2", "eval_envs=32", "resume=true"), run_dir)
    assert summary["chunks_run"] == 0  # nothing left: the same run, re-evaluated


def test_diverging_physics_ends_with_a_message_and_strict_json(tmp_path):
    """dt = 0.1 on swingup blows the simulation up: every update is skipped (counted), the
    observation statistics stay finite, the run ends with a ValueError (train.py: status 2),
    and summary.json is strict JSON with null for what is not finite."""
    overrides = ("agent=apg", "env=swingup", "num_envs=64", "agent.horizon=20")
    overrides += ("total_steps=5120", "log_every=2", "eval_envs=64", "env.overrides.dt=0.1")
    with pytest.raises(ValueError, match=r"training diverged: .* updates were skipped"):
        run(_cfg(*overrides), tmp_path)
    text = (tmp_path / "summary.json").read_text()
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    assert summary["non_finite_values"] > 0 and summary["final_eval"]["return_mean"] == [None]
    assert summary["skipped_updates"] == summary["updates"] == 4
    saved = checkpoint.state_dict(checkpoint.latest(tmp_path / "checkpoints"))
    for leaf in saved["obs_norm"].values():
        assert np.all(np.isfinite(leaf))


def test_a_run_dir_that_is_a_file_is_refused_in_one_line(tmp_path):
    """(Through train.py, Hydra makes the directory first and reports the file itself.)"""
    path = tmp_path / "a_file"
    path.write_text("not a run")
    with pytest.raises(ValueError, match=r"run_dir='.*a_file' is a file; expected a directory"):
        run(_cfg(*TINY), path)
    assert path.read_text() == "not a run"
