"""Runs that survive faults: signals mid-run, a run directory that belongs to one run (its
lock, a resume's allowed changes) and training that diverges."""

import functools
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import fault_inject
import numpy as np
import pytest
import seeding
from conftest import _run_script

from agents.training import run_directory
from agents.training.cli import compose_config
from agents.training.trainer import run

ROOT = Path(__file__).resolve().parents[1]

# Twelve chunks of one update (80 env steps each). A signalled run pauses in its third
# chunk (tests/fault_inject.py pause) until the signal comes, so it is still training then
# however fast this machine runs it.
SIGNALLED = (
    seeding.seed_arg(),
    "agent=apg",
    "num_envs=16",
    "agent.horizon=5",
    "total_steps=960",
    "log_every=1",
    "eval_envs=16",
    "checkpoint_every=0",
    "stop_when_solved=false",
    "progress=false",
)
CHUNK_STEPS = 16 * 5
TINY = (
    seeding.seed_arg(),
    "agent=apg",
    "num_envs=16",
    "agent.horizon=5",
    "total_steps=800",
    "log_every=5",
)
# Eight chunks of one update, a checkpoint after each: the fifth write prunes the first.
STRUCK = (
    seeding.seed_arg(),
    "agent=apg",
    "num_envs=16",
    "agent.horizon=5",
    "total_steps=640",
    "log_every=1",
    "eval_envs=16",
    "checkpoint_every=1",
    "progress=false",
)


def _cfg(*overrides: str) -> dict:
    return compose_config(ROOT / "configs", "progress=false", seeding.seed_arg(), *overrides)


def _train_py(run_dir: Path, cache: Path, *extra: str, pause_in: int | None = None):
    """train.py with SIGNALLED as a process, its stderr in run_dir's sibling `.err` file;
    with `pause_in`, paused in that chunk until signalled (tests/fault_inject.py)."""
    script = ["train.py"] if pause_in is None else ["tests/fault_inject.py", "pause", str(pause_in)]
    cmd = [sys.executable, str(ROOT / script[0]), *script[1:], *SIGNALLED, f"run_dir={run_dir}"]
    cmd += [f"cache_dir={cache}", *extra]
    with open(run_dir.with_suffix(".err"), "w") as err:
        return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=err, text=True)


def _finished(proc: subprocess.Popen, run_dir: Path) -> tuple[int, str]:
    """(exit code, stderr) once `proc` (from _train_py) ends."""
    proc.communicate(timeout=600)
    return proc.returncode, run_dir.with_suffix(".err").read_text()


def _script(script: str, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return _run_script(script, *args, cwd=cwd, timeout=300)


def _struck(point: str, run_dir: Path, cache: Path) -> subprocess.CompletedProcess:
    """The STRUCK run with a fault at `point` of its fifth checkpoint write."""
    where = (f"run_dir={run_dir}", f"cache_dir={cache}")
    return _script("tests/fault_inject.py", point, "5", *STRUCK, *where)


def _summary(run_dir: Path) -> dict:
    text = (run_dir / "summary.json").read_text()
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))


@pytest.fixture(scope="module")
def struck_reference(tmp_path_factory) -> tuple[str, Path]:
    """(policy checksum of the uninterrupted STRUCK run, the compilation cache it filled)."""
    base = tmp_path_factory.mktemp("struck")
    done = _script("train.py", *STRUCK, f"run_dir={base / 'run'}", f"cache_dir={base / 'cache'}")
    assert done.returncode == 0, done.stderr[-2000:]
    return _summary(base / "run")["policy_checksum"], base / "cache"


def _resumes_and_evaluates(run_dir: Path, cache: Path, checksum: str) -> None:
    """resume=true ends where the uninterrupted run ends, bit for bit; evaluate.py works."""
    resumed = _script(
        "train.py", *STRUCK, "resume=true", f"run_dir={run_dir}", f"cache_dir={cache}"
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "Traceback" not in resumed.stderr
    assert _summary(run_dir)["policy_checksum"] == checksum
    evaluated = _script("evaluate.py", f"run_dir={run_dir}", f"cache_dir={cache}")
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    assert json.loads((run_dir / "eval.json").read_text())["env_steps"] == 640


@pytest.mark.parametrize("point", ["open", "write", "fsync", "rename", "renamed", "prune"])
def test_a_kill_at_any_point_of_a_checkpoint_write_loses_nothing(tmp_path, struck_reference, point):
    """SIGKILL at each step of the fifth checkpoint write (tests/fault_inject.py): the
    directory keeps a whole, verified newest checkpoint, and resuming reaches the
    uninterrupted run's policy."""
    checksum, cache = struck_reference
    run_dir = tmp_path / "run"
    killed = _struck(point, run_dir, cache)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    newest = run_directory.latest_checkpoint(run_dir / "checkpoints")
    assert newest is not None and newest in run_directory.checkpoint_files(run_dir / "checkpoints")
    _resumes_and_evaluates(run_dir, cache, checksum)
    # TensorBoard's reader sees every update once: the events after the checkpoint resumed
    # from were purged, and those before it were on disk before the kill.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"))
    events.Reload()
    steps = [e.step for e in events.Scalars("loss/total")]
    assert steps == list(range(80, 641, 80)), steps


def test_a_full_disk_stops_in_one_line_and_the_run_resumes(tmp_path, struck_reference):
    checksum, cache = struck_reference
    run_dir = tmp_path / "run"
    full = _struck("enospc", run_dir, cache)
    assert full.returncode == 2 and "Traceback" not in full.stderr, full.stderr[-2000:]
    assert "No space left on device; the older checkpoints are intact" in full.stderr
    assert not list((run_dir / "checkpoints").glob("*.tmp"))
    _resumes_and_evaluates(run_dir, cache, checksum)


@pytest.mark.parametrize("damage", ["truncated", "garbage in the middle"])
def test_a_corrupt_newest_checkpoint_is_named_and_the_run_resumes(
    tmp_path, struck_reference, damage
):
    checksum, cache = struck_reference
    run_dir = tmp_path / "run"
    killed = _struck("renamed", run_dir, cache)
    assert killed.returncode == -signal.SIGKILL
    newest = run_directory.checkpoint_files(run_dir / "checkpoints")[-1]
    data = bytearray(newest.read_bytes())
    if damage == "truncated":
        del data[len(data) // 2 :]
    else:
        data[len(data) // 2 : len(data) // 2 + 100] = os.urandom(100)
    newest.write_bytes(bytes(data))
    evaluated = _script("evaluate.py", f"run_dir={run_dir}", f"cache_dir={cache}")
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    assert f"{newest.name}' is corrupt" in evaluated.stderr and "using an older" in evaluated.stderr
    assert json.loads((run_dir / "eval.json").read_text())["checkpoint"] != newest.name
    _resumes_and_evaluates(run_dir, cache, checksum)


def test_a_fresh_run_into_a_used_directory_stops_and_keeps_it(tmp_path, struck_reference):
    checksum, cache = struck_reference
    run_dir = tmp_path / "run"
    killed = _struck("renamed", run_dir, cache)
    assert killed.returncode == -signal.SIGKILL
    before = {
        p.name: p.read_bytes() for p in run_directory.checkpoint_files(run_dir / "checkpoints")
    }
    again = _script("train.py", *STRUCK, f"run_dir={run_dir}", f"cache_dir={cache}")
    assert again.returncode == 2 and "Traceback" not in again.stderr
    assert "already holds a run's checkpoints" in again.stderr and "overwrite=true" in again.stderr
    after = {
        p.name: p.read_bytes() for p in run_directory.checkpoint_files(run_dir / "checkpoints")
    }
    assert after == before
    _resumes_and_evaluates(run_dir, cache, checksum)
    fresh = _script(
        "train.py", *STRUCK, "overwrite=true", f"run_dir={run_dir}", f"cache_dir={cache}"
    )
    assert fresh.returncode == 0, fresh.stderr[-2000:]
    assert _summary(run_dir)["policy_checksum"] == checksum


def _signal_in_pause(proc: subprocess.Popen, run_dir: Path, sig: int) -> tuple[int, str]:
    """Send `sig` once the run (started with pause_in) waits in its chunk; (exit code,
    stderr)."""
    for line in proc.stdout:
        if line.strip() == fault_inject.PAUSED:
            proc.send_signal(sig)
            break
    else:
        code, err = _finished(proc, run_dir)
        pytest.fail(f"the run ended (exit code {code}) before its pause: {err[-2000:]}")
    return _finished(proc, run_dir)


def test_sigterm_then_sigint_then_resume_reaches_the_uninterrupted_run(tmp_path):
    """SIGTERM (what a scheduler sends) and later SIGINT, each while a chunk runs, end the
    run after that chunk with a checkpoint, the summary and one line on how to resume, with
    the shell's exit code; resuming twice ends where the uninterrupted run ends, bit for
    bit."""
    cache, whole, stopped = tmp_path / "cache", tmp_path / "whole", tmp_path / "stopped"
    code, err = _finished(_train_py(whole, cache), whole)
    assert code == 0, err[-2000:]
    reference = json.loads((whole / "summary.json").read_text())
    assert reference["env_steps"] == 12 * CHUNK_STEPS

    # Each signalled process pauses in the third chunk it runs: chunk 3, then chunk 6.
    for sig, extra, chunks in ((signal.SIGTERM, (), 3), (signal.SIGINT, ("resume=true",), 6)):
        code, err = _signal_in_pause(_train_py(stopped, cache, *extra, pause_in=3), stopped, sig)
        summary = json.loads((stopped / "summary.json").read_text())
        assert code == 128 + sig, err[-2000:]
        assert "Traceback" not in err and f"stopped by {sig.name}" in err and "resume=true" in err
        assert summary["interrupted"] == sig.name
        assert summary["env_steps"] == chunks * CHUNK_STEPS
        assert run_directory.latest_checkpoint(stopped / "checkpoints") is not None
    code, err = _finished(_train_py(stopped, cache, "resume=true"), stopped)
    assert code == 0, err[-2000:]
    final = json.loads((stopped / "summary.json").read_text())
    assert final["policy_checksum"] == reference["policy_checksum"]
    assert final["interrupted"] is None and final["env_steps"] == reference["env_steps"]
    evaluated = _script("evaluate.py", f"run_dir={stopped}", f"cache_dir={cache}")
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]


def test_a_second_writer_stops_and_a_stale_lock_is_taken_over(tmp_path, capsys):
    run_dir = tmp_path / "run"
    with run_directory.Lock(run_dir):
        holder = _script("train.py", *TINY, f"run_dir={run_dir}")
    assert holder.returncode == 2 and f"is in use by process {os.getpid()}" in holder.stderr
    assert not (run_dir / "config.json").exists()  # it wrote nothing
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    (run_dir / run_directory.LOCK).write_text(
        json.dumps({"host": os.uname().nodename, "pid": gone.pid})
    )
    run(_cfg(*TINY), run_dir)
    assert "is gone" in capsys.readouterr().err
    assert not (run_dir / run_directory.LOCK).exists()  # released at the end
    evaluated = _script("evaluate.py", f"run_dir={run_dir}")
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]


def test_resume_refuses_a_changed_config_and_allows_watching_keys(tmp_path, struck_reference):
    checksum, cache = struck_reference
    run_dir = tmp_path / "run"
    killed = _struck("renamed", run_dir, cache)
    assert killed.returncode == -signal.SIGKILL
    before = (run_dir / "config.json").read_bytes()
    for change, names in (
        ("agent.learning_rate=0.5", "agent.learning_rate (0.01 -> 0.5)"),
        ("num_envs=32", "num_envs (16 -> 32)"),
        ("agent.hidden=[8]", "agent.hidden ([32, 32] -> [8])"),
        ("env.overrides.pole_mass=0.2", "env.overrides.pole_mass (None -> 0.2)"),
        ("agent=ppo", "agent.name ('apg' -> 'ppo')"),
    ):
        base = [o for o in STRUCK if change != "agent=ppo" or not o.startswith("agent")]
        where = (f"run_dir={run_dir}", f"cache_dir={cache}")
        refused = _script("train.py", *base, "resume=true", change, *where)
        assert refused.returncode == 2 and "Traceback" not in refused.stderr, refused.stderr
        assert "with a changed config: " in refused.stderr and names in refused.stderr
        assert (run_dir / "config.json").read_bytes() == before
    # Watching keys may change: the same policy, evaluated on more envs.
    allowed = ("resume=true", "eval_envs=32", "checkpoint_every=2", "progress=false")
    resumed = _script("train.py", *STRUCK, *allowed, f"run_dir={run_dir}", f"cache_dir={cache}")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert _summary(run_dir)["policy_checksum"] == checksum


def _all_finite(tree) -> bool:
    if isinstance(tree, dict):
        return all(_all_finite(v) for v in tree.values())
    leaf = np.asarray(tree)
    return leaf.dtype.kind != "f" or bool(np.all(np.isfinite(leaf)))


# swingup's soft track wall is stiff enough to blow up a 0.1 s step; with the wall at 5 cm
# nearly every start (x within pi / 2 of the centre) lies past it, so every update sees a
# diverged env. At 4 m a gentle policy may not reach it within the first window (measured:
# APG's first update clean on 4 of 48 seeds).
SWINGUP_BLOWS_UP = ("env.overrides.dt=0.1", "env.overrides.x_limit=0.05")


@pytest.mark.parametrize(
    "overrides",
    [
        ("agent=apg", "env=swingup", "agent.horizon=20", *SWINGUP_BLOWS_UP),
        ("agent=apg", "agent.horizon=20", "env.overrides.force_max=1e30"),
        ("agent=shac", "env=swingup", "agent.horizon=20", *SWINGUP_BLOWS_UP),
    ],
    ids=["apg-swingup-dt", "apg-balance-force", "shac-swingup-dt"],
)
def test_diverging_physics_ends_with_a_message_and_strict_json(tmp_path, overrides):
    """dt = 0.1 on swingup with its soft track wall, or a 1e30 N force on balance, blows the
    simulation up in every update, whatever the policy does: the
    diverged envs are reset (a non-finite state ends its episode), every update that saw NaN
    is skipped (counted), nothing non-finite enters a checkpoint, and train.py ends with one
    line and status 2; summary.json and eval.json are strict JSON with null for what is not
    finite, and evaluate.py says so with status 2."""
    run_dir, cache = tmp_path / "run", tmp_path / "cache"
    common = ("num_envs=64", "total_steps=5120", "log_every=2", "eval_envs=64", "progress=false")
    common += (seeding.seed_arg(),)
    trained = _script("train.py", *overrides, *common, f"run_dir={run_dir}", f"cache_dir={cache}")
    assert trained.returncode == 2, trained.stderr[-2000:]
    assert "Traceback" not in trained.stderr and "error: training diverged: " in trained.stderr
    summary = _summary(run_dir)
    assert summary["non_finite_values"] > 0 and summary["final_eval"]["return_mean"] == [None]
    # every update of the first chunk skipped: the run stops there, not at its budget
    assert summary["skipped_updates"] == summary["updates"] == 2 and summary["diverged"]
    assert summary["env_steps"] < 5120
    for path in run_directory.checkpoint_files(run_dir / "checkpoints"):
        assert _all_finite(run_directory.checkpoint_state(path)), path.name
    evaluated = _script("evaluate.py", f"run_dir={run_dir}", f"cache_dir={cache}")
    assert evaluated.returncode == 2 and "Traceback" not in evaluated.stderr
    assert "values of the evaluation are not finite" in evaluated.stderr
    result = json.loads(
        (run_dir / "eval.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in eval")
    )
    assert result["return_mean"] == [None] and result["non_finite_values"] > 0


def test_a_run_dir_that_is_a_file_is_refused_in_one_line(tmp_path):
    """By the library, and by train.py and evaluate.py (Hydra makes no directory of its
    own: configs/config.yaml)."""
    path = tmp_path / "a_file"
    path.write_text("not a run")
    with pytest.raises(ValueError, match=r"run_dir='.*a_file' is a file; expected a directory"):
        run(_cfg(*TINY), path)
    for script, run_dir in (
        ("train.py", path),
        ("train.py", path / "inside"),
        ("evaluate.py", path),
    ):
        done = _script(script, *TINY if script == "train.py" else (), f"run_dir={run_dir}")
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
        assert f"error: run_dir={str(run_dir)!r}" in done.stderr and "a file" in done.stderr
    assert path.read_text() == "not a run"


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under `folder` with its bytes (None for a folder)."""
    return {
        str(p.relative_to(folder)): None if p.is_dir() else p.read_bytes()
        for p in sorted(folder.rglob("*"))
    }


def test_a_refused_run_changes_nothing_in_its_run_dir(tmp_path):
    """A second run into a folder a live run holds, a bad value into an existing run, and a
    resume that changes what is trained: each ends in one line with status 2, and the run
    directory is byte for byte what it was (no Hydra record rewritten, no log)."""
    run_dir = tmp_path / "run"
    done = _script("train.py", *TINY, "eval_envs=16", "progress=false", f"run_dir={run_dir}")
    assert done.returncode == 0, done.stderr[-2000:]
    before = _tree(run_dir)
    assert "config.json" in before and not any(".hydra" in p or p.endswith(".log") for p in before)
    cases = {
        "in use by process": ("total_steps=1600",),
        "config.num_envs=0 is invalid": ("num_envs=0", "overwrite=true"),
        "resume=true in": ("resume=true", "agent.horizon=10"),
    }
    lock = run_dir / ".lock"
    for message, overrides in cases.items():
        if message == "in use by process":  # a live holder: this test's own process
            lock.write_text(json.dumps({"host": socket.gethostname(), "pid": os.getpid()}))
        refused = _script("train.py", *TINY, "progress=false", *overrides, f"run_dir={run_dir}")
        lock.unlink(missing_ok=True)
        errors = [line for line in refused.stderr.splitlines() if line.startswith("error: ")]
        assert refused.returncode == 2 and len(errors) == 1 and message in errors[0], refused.stderr
        assert _tree(run_dir) == before, message


def test_the_default_command_path_is_checked_and_warns_of_nothing(tmp_path):
    """As a user runs them, from a fresh working directory with the default run_dir:
    train.py trains with no Python warning and Hydra leaves nothing of its own (no .hydra/,
    no log), evaluate.py and plot.py on that run warn of nothing either; with `runs` a
    file, train.py ends in one line, status 2."""
    work = tmp_path / "work"
    work.mkdir()
    script = functools.partial(_script, cwd=work)
    done = script("train.py", *TINY, "eval_envs=16", "progress=false")
    assert done.returncode == 0 and "Warning" not in done.stderr, done.stderr[-3000:]
    (run_dir,) = (work / "runs").iterdir()
    assert sorted(p.name for p in run_dir.iterdir()) == [
        "checkpoints", "config.json", "summary.json", "tensorboard"
    ]  # fmt: skip
    assert sorted(p.name for p in work.iterdir()) == ["runs"]
    evaluated = script("evaluate.py", f"run_dir={run_dir}", "eval_envs=16")
    assert evaluated.returncode == 0 and "Warning" not in evaluated.stderr, evaluated.stderr
    plotted = script("plot.py", f"runs=[{run_dir}]", f"out={tmp_path / 'curves.png'}")
    assert plotted.returncode == 0 and "Warning" not in plotted.stderr, plotted.stderr
    missing = script("evaluate.py", f"run_dir={work / 'missing'}")
    assert missing.returncode == 2 and "has no config.json" in missing.stderr
    assert not (work / "missing").exists()
    shutil.rmtree(work / "runs")
    (work / "runs").write_text("a file where the runs go")
    refused = script("train.py", *TINY, "progress=false")
    errors = [line for line in refused.stderr.splitlines() if line.strip()]
    assert refused.returncode == 2 and len(errors) == 1, refused.stderr
    assert errors[0].startswith("error: run_dir=") and "is inside a file" in errors[0]


def test_values_that_fail_in_float32_are_refused_or_stop_at_the_first_chunk(tmp_path):
    """pole1_mass=1e39 is inf in float32, the dtype the programs compute in: refused by name
    before anything is compiled or written. pole1_length=1e30 is finite but blows up every
    step's dynamics: every update of the first chunk is skipped, and the run stops there
    with "training diverged" instead of spending its budget."""
    double = ("env=inverted_double_pendulum_v5", "num_envs=16", "agent.horizon=5")
    double += ("total_steps=8000", "log_every=2", "eval_envs=16", "progress=false")
    double += (seeding.seed_arg(), "cache_dir=null")
    refused = _script(
        "train.py", *double, "env.overrides.pole1_mass=1e39", f"run_dir={tmp_path / 'a'}"
    )
    assert refused.returncode == 2, refused.stderr[-2000:]
    assert "error: DoublePendulumParams.pole1_mass=1e+39 is not finite in float32" in refused.stderr
    assert not (tmp_path / "a").exists()
    run_dir = tmp_path / "b"
    stopped = _script("train.py", *double, "env.overrides.pole1_length=1e30", f"run_dir={run_dir}")
    assert stopped.returncode == 2, stopped.stderr[-2000:]
    assert "error: training diverged: every one of the first chunk's 2 updates" in stopped.stderr
    summary = _summary(run_dir)
    assert summary["updates"] == summary["skipped_updates"] == 2 and summary["env_steps"] == 160
