"""No silent hang: a wait longer than `stall_warning_s` is reported on stderr and in
run_dir/watchdog.log, naming what the run waits on, with every Python thread's stack; the
run goes on."""

import re
import time
from pathlib import Path

import jax
import seeding

from agents.training.cli import compose_config
from agents.training.supervision import Watchdog
from agents.training.trainer import run

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _sleep_in_here(until, limit_s: float = 60.0) -> None:
    """Wait here until `until()` holds: however slowly a loaded machine schedules the
    watchdog's thread, the wait lasts until what the test looks for has happened."""
    deadline = time.monotonic() + limit_s
    while not until():
        assert time.monotonic() < deadline, "the watchdog never reported"
        time.sleep(0.01)


def test_a_long_wait_is_reported_with_what_it_waits_on(tmp_path, capsys):
    log = tmp_path / "watchdog.log"
    with Watchdog(0.2, log, poll_s=0.05) as watch:
        with watch.waiting("quick work"):
            pass
        with watch.waiting("the slow thing"):
            _sleep_in_here(lambda: watch.reports >= 2)  # after 0.2 s, then each 0.2 s
        reported = watch.reports
        time.sleep(0.3)  # nothing waited on: no report
    assert watch.reports == reported
    err = capsys.readouterr().err
    assert re.search(
        r"rlcart: no progress for \d+\.\d s: the run is waiting on the slow thing", err
    )
    assert "quick work" not in err
    text = log.read_text()
    assert text.count("waiting on the slow thing") == watch.reports
    assert "_sleep_in_here" in text and "most recent call first" in text  # the stacks


def test_no_timeout_no_thread():
    with Watchdog(0, None) as watch, watch.waiting("anything"):
        time.sleep(0.05)
    assert watch.reports == 0 and watch._thread is None


def test_a_stalled_chunk_is_named_and_the_run_finishes(tmp_path, monkeypatch, capsys):
    """The first chunk's device_get waits until the watchdog has reported it (after
    stall_warning_s=0.5): the run says it waits on chunk 0, and then ends as usual."""
    real = jax.device_get
    calls = []
    log = tmp_path / "watchdog.log"

    def slow_device_get(tree):
        calls.append(1)
        if len(calls) == 1:
            # the stacks follow the report's line: wait until this frame is among them
            _sleep_in_here(lambda: log.exists() and "_sleep_in_here" in log.read_text())
        return real(tree)

    cfg = compose_config(
        CONFIGS,
        "progress=false",
        seeding.seed_arg(),
        "num_envs=16",
        "agent.horizon=5",
        "total_steps=160",
        "log_every=1",
        "eval_envs=16",
        "stall_warning_s=0.5",
    )
    monkeypatch.setattr(jax, "device_get", slow_device_get)
    summary = run(cfg, tmp_path)
    monkeypatch.undo()
    assert summary["env_steps"] == 160
    err = capsys.readouterr().err
    assert "the run is waiting on chunk 0 (1 updates; device_get of its metrics)" in err
    log = log.read_text()
    assert "waiting on chunk 0" in log and "_sleep_in_here" in log and "_train_chunk" in log
