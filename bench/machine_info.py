"""What a benchmark ran on, for its JSON: platform, CPU model, core count, JAX backend and
the versions of the packages it compares (Gymnasium and gymnax included, so that a row's
anchor version is on record); and where a result came from (`provenance`: the command,
the commit and whether the tree was clean, the date), which `write_report` puts into
every JSON a benchmark or study writes."""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import jax


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return None


def scheduler() -> dict:
    """What the OS says about waking idle cores, where it says it (Linux): the cpuidle
    driver, the kernel's command line settings for halt polling, and a guest kernel's
    vCPU packing setting where it has one. A virtual machine whose idle vCPUs halt
    without polling takes long to wake them, which makes multi-device CPU timings vary."""
    cmdline = _read("/proc/cmdline") or ""
    return {
        "cpuidle_driver": _read("/sys/devices/system/cpu/cpuidle/current_driver"),
        "halt_poll_settings": [p for p in cmdline.split() if "halt_poll" in p or "idle=" in p],
        "sched_vcpu_pack": _read("/proc/sys/kernel/sched_vcpu_pack"),
    }


PACKAGES = (
    "jax",
    "jaxlib",
    "flax",
    "optax",
    "numpy",
    "gymnasium",
    "mujoco",
    "gymnax",
    "brax",
)
ROOT = Path(__file__).resolve().parents[1]
RESULTS = ("bench/results", "studies/results", "docs/media")  # what benchmarks write


def versions() -> dict[str, str | None]:
    """Installed version of each of PACKAGES (None where it is not installed)."""
    found = {}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def machine(**extra) -> dict:
    """The machine's description, with `extra` entries added."""
    return {
        "platform": platform.platform(),
        "processor": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "versions": versions(),
        "scheduler": scheduler(),
        **extra,
    }


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
    except OSError:
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def accelerator() -> str | None:
    """The kind of JAX's first accelerator (e.g. "NVIDIA H100 80GB HBM3"); None on a CPU."""
    device = jax.devices()[0]
    return None if device.platform == "cpu" else device.device_kind


def provenance() -> dict:
    """Where a result comes from: the command that made it (the script's path from the
    project's root and its arguments), the commit checked out and whether the tree was
    clean (no change, tracked or untracked, outside the RESULTS folders), the UTC date,
    the machine (CPU model, cores, accelerator) and the versions of jax, jaxlib and the
    anchors."""
    script = Path(sys.argv[0]).resolve()
    shown = script.relative_to(ROOT) if script.is_relative_to(ROOT) else script
    # Results written by earlier benchmarks of the same sitting do not make the code unclean.
    status = _git("status", "--porcelain", "--", ".", *(f":!{d}" for d in RESULTS))
    return {
        "command": shlex.join(["python", str(shown), *sys.argv[1:]]),
        "commit": _git("rev-parse", "HEAD"),
        "clean": None if status is None else status == "",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": {
            "cpu": _cpu_model(),
            "cores": os.cpu_count(),
            "accelerator": accelerator(),
        },
        "versions": versions(),
    }


def write_report(out: Path, report: dict) -> None:
    """Write a benchmark's JSON `report` to `out` (making its folder), with its
    `provenance` first, and say where."""
    out.parent.mkdir(parents=True, exist_ok=True)
    rest = {k: v for k, v in report.items() if k != "provenance"}  # a report read back
    out.write_text(json.dumps({"provenance": provenance(), **rest}, indent=2))
    print(f"wrote {out}")
