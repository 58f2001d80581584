"""Two processes on this machine train one model together through jax.distributed (the
coordinator on 127.0.0.1), each holding half of the env batch on its one CPU device: both
end with identical parameters, equal to a one-process run on two devices, and only
process 0 writes logs and checkpoints."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import seeding

ROOT = Path(__file__).resolve().parents[1]
TINY = (
    seeding.seed_arg(),
    "agent=apg",
    "num_envs=64",
    "agent.horizon=20",
    "total_steps=6400",
    "log_every=5",
    "eval_envs=64",
    "agent.normalize_obs=false",
    "stop_when_solved=false",
    "progress=false",
    "devices=all",
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(devices: int, **extra) -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1", **extra)
    env["XLA_FLAGS"] = seeding.xla_flags(f"--xla_force_host_platform_device_count={devices}")
    return env


def _checksum(stdout: str) -> str:
    lines = [x for x in stdout.splitlines() if x.startswith("policy checksum: ")]
    assert len(lines) == 1, stdout[-2000:]
    return lines[0].split(": ")[1]


def test_two_processes_train_identical_parameters(tmp_path, run_script):
    run_dir = tmp_path / "two"
    address = f"127.0.0.1:{_free_port()}"
    procs = [
        subprocess.Popen(
            [sys.executable, str(ROOT / "train.py"), *TINY, "distributed.enabled=true"]
            + [f"run_dir={run_dir}"],
            env=_env(
                1,
                RLCART_COORDINATOR_ADDRESS=address,
                RLCART_NUM_PROCESSES="2",
                RLCART_PROCESS_ID=str(i),
            ),
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outputs = []
    try:
        for p in procs:
            outputs.append(p.communicate(timeout=600))
    finally:
        for p in procs:
            p.kill()
    for p, (out, err) in zip(procs, outputs, strict=True):
        assert p.returncode == 0, out[-2000:] + err[-3000:]
    # Both processes apply the same all-reduced gradient to the same parameters in the same
    # program, so they agree bit for bit whatever the seed; and a sum of two shards is the
    # same in either order, so the one-process run below agrees with them too.
    sums = [_checksum(out) for out, _ in outputs]
    assert sums[0] == sums[1]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["processes"] == 2 and summary["devices"] == 2
    assert len(list((run_dir / "tensorboard").glob("events.out.tfevents.*"))) == 1
    assert list((run_dir / "checkpoints").glob("ckpt_*.msgpack"))

    # The same run in one process on two devices.
    one = run_script("train.py", *TINY, f"run_dir={tmp_path / 'one'}", cwd=tmp_path, env=_env(2))
    assert one.returncode == 0, one.stderr[-3000:]
    single = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert single["devices"] == 2 and single["processes"] == 1
    for k, v in single["final_eval"].items():
        assert abs(v[0] - summary["final_eval"][k][0]) <= 1e-5 * max(1.0, abs(v[0])), k


def test_bad_distributed_settings_stop_with_a_message(tmp_path, run_script):
    import pytest

    from agents.training.config import start_runtime

    for dist, message in (
        ({"enabled": True, "num_processes": "two"}, "distributed.num_processes='two'"),
        ({"port": 1}, "unknown key distributed.port"),
        ({"enabled": "yes"}, "distributed.enabled='yes' is invalid"),
    ):
        with pytest.raises(ValueError, match=message):
            start_runtime({"distributed": dist})
    # Enabled with nothing to find the coordinator by: JAX's own error, exit status 2.
    result = run_script(
        "train.py", "distributed.enabled=true", f"run_dir={tmp_path / 'bad'}", cwd=tmp_path
    )
    assert result.returncode == 2, result.stderr[-2000:]
    assert "distributed.enabled=true but jax.distributed.initialize" in result.stderr
    assert not (tmp_path / "bad" / "checkpoints").exists()
