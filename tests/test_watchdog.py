"""No silent hang: a wait longer than `stall_warning_s` is reported on stderr and in
run_dir/watchdog.log, naming what the run waits on, with every Python thread's stack; the
run goes on."""

import re
import time
from pathlib import Path

import jax
import seeding

from agents.training.cli import compose_config
from agents.training.driver import run
from agents.training.watchdog import Watchdog

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _sleep_in_here(seconds: float) -> None:
    time.sleep(seconds)


def test_a_long_wait_is_reported_with_what_it_waits_on(tmp_path, capsys):
    log = tmp_path / "watchdog.log"
    with Watchdog(0.2, log, poll_s=0.05) as watch:
        with watch.waiting("quick work"):
            pass
        with watch.waiting("the slow thing"):
            _sleep_in_here(0.7)  # 0.2 s, then again each 0.2 s: three reports
        time.sleep(0.3)  # nothing waited on: no report
    assert 2 <= watch.reports <= 4
    err = capsys.readouterr().err
    assert re.search(r"rlcart: no progress for 0\.\d s: the run is waiting on the slow thing", err)
    assert "quick work" not in err
    text = log.read_text()
    assert text.count("waiting on the slow thing") == watch.reports
    assert "_sleep_in_here" in text and "most recent call first" in text  # the stacks


def test_no_timeout_no_thread():
    with Watchdog(0, None) as watch, watch.waiting("anything"):
        time.sleep(0.05)
    assert watch.reports == 0 and watch._thread is None


def test_a_stalled_chunk_is_named_and_the_run_finishes(tmp_path, monkeypatch, capsys):
    """The first chunk's device_get takes 1.5 s against stall_warning_s=0.5: the run says
    it waits on chunk 0, and then ends as usual."""
    real = jax.device_get
    calls = []

    def slow_device_get(tree):
        calls.append(1)
        if len(calls) == 1:
            _sleep_in_here(1.5)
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
    log = (tmp_path / "watchdog.log").read_text()
    assert "waiting on chunk 0" in log and "_sleep_in_here" in log and "_train_chunk" in log
