"""Stress for the hang of issue 27: many short `train.py` runs of the configuration that
once hung for good (`agent=shac env=balance num_seeds=3 num_envs=1024`), alternating one
device and every device of a two-device CPU platform, each under a time limit.

A run that passes its limit is a hang: its native threads are dumped with gdb (when gdb
is installed) into `<workdir>/hang<i>.gdb.txt` before it is killed. Each run's watchdog
(`stall_warning_s`) reports the stall on stderr first, which the table quotes.
docs/training.md has what it found before and after `rlcart/linalg.py`.

    python tests/repro/stress_hang.py [--runs 40] [--timeout 300] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

ROOT = Path(__file__).resolve().parents[2]
CONFIG = [
    "agent=shac",
    "env=balance",
    "num_seeds=3",
    "num_envs=1024",
    "total_steps=262144",
    "log_every=2",
    "stall_warning_s=60",
    "progress=false",
]


def _cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.machine()


def one_run(i: int, devices: str, workdir: Path, timeout_s: float) -> dict:
    """Run `train.py` once; its outcome, seconds and the watchdog's lines."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    ).strip()
    run_dir = workdir / f"run{i}"
    cmd = [sys.executable, str(ROOT / "train.py"), *CONFIG, f"seed={i}", f"devices={devices}"]
    cmd += [f"run_dir={run_dir}", f"cache_dir={workdir / 'cache'}"]
    start = time.perf_counter()
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
        outcome = "ok" if proc.returncode == 0 else f"rc={proc.returncode}"
    except subprocess.TimeoutExpired:
        outcome = "hang"
        if shutil.which("gdb"):
            dump = subprocess.run(
                ["gdb", "-p", str(proc.pid), "-batch", "-ex", "thread apply all bt"],
                capture_output=True,
                text=True,
                check=False,
            )
            (workdir / f"hang{i}.gdb.txt").write_text(dump.stdout + dump.stderr)
        proc.kill()
        _, stderr = proc.communicate()
    seconds = time.perf_counter() - start
    stalls = [line for line in stderr.splitlines() if "no progress for" in line]
    return {"run": i, "devices": devices, "outcome": outcome, "s": seconds, "stalls": stalls}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per run")
    parser.add_argument("--out", default="tests/repro/results/stress_hang.json")
    parser.add_argument("--workdir", default=None, help="keep run folders here")
    args = parser.parse_args()
    workdir = Path(args.workdir or tempfile.mkdtemp(prefix="rlcart-stress-"))
    workdir.mkdir(parents=True, exist_ok=True)
    rows = []
    print(f"{'run':>4} {'devices':>8} {'outcome':>8} {'s':>7}")
    for i in range(args.runs):
        row = one_run(i, "null" if i % 2 == 0 else "all", workdir, args.timeout)
        rows.append(row)
        print(f"{i:>4} {row['devices']:>8} {row['outcome']:>8} {row['s']:>7.1f}", flush=True)
    summary = {}
    for devices in ("null", "all"):
        mine = [r for r in rows if r["devices"] == devices]
        outcomes = [r["outcome"] for r in mine]
        summary[devices] = {
            "runs": len(mine),
            "hangs": outcomes.count("hang"),
            "failures": len(mine) - outcomes.count("hang") - outcomes.count("ok"),
            "median_s": statistics.median(r["s"] for r in mine) if mine else None,
        }
    for devices, s in summary.items():
        print(
            f"devices={devices}: {s['hangs']} hangs, {s['failures']} failures "
            f"in {s['runs']} runs (median {s['median_s']} s)"
        )
    report = {
        "config": CONFIG,
        "timeout_s": args.timeout,
        "jax": jax.__version__,
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "summary": summary,
        "rows": rows,
    }
    out = ROOT / args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
