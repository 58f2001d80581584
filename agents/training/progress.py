"""A run's progress as the loop keeps it: env steps, seconds, the evaluations' outcome,
the last checkpoint, and what a resumed run carries over."""

from __future__ import annotations

import dataclasses
import os
import time
import uuid


def process_age() -> float | None:
    """Seconds since this process started (Linux's /proc/self/stat against the boot-time
    clock, 10 ms resolution), or None where neither is available."""
    try:
        with open("/proc/self/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()  # after the command name
        start_ticks = int(fields[19])  # the 22nd field: start time in clock ticks after boot
        return time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


@dataclasses.dataclass
class Progress:
    """What the host loop knows about the run so far."""

    start: float  # perf_counter() at the start of this process's run
    startup_s: float | None = None  # seconds from the process's start to `start`
    first_chunk: int = 0  # the chunk this process starts at (after a resume: the next one)
    env_steps: int = 0  # env steps per seed done so far
    elapsed_before: float = 0.0  # wall-clock seconds of the runs this one resumes
    last_chunk: int = -1
    train_s: float = 0.0  # seconds inside the chunks, in this process
    eval_s: float = 0.0  # seconds in evaluations (with diagnostics and videos), in this process
    evaluations: int = 0
    solved_at: dict | None = None  # when every member first met the task's bar
    solved_combinations: list | None = None  # a sweep's: when each combination's seeds did
    final_eval: dict | None = None
    run_id: str = dataclasses.field(default_factory=lambda: uuid.uuid4().hex)
    skipped_updates: int | None = None  # updates skipped for non-finite gradients (if counted)
    diverged: bool = False  # every update of the first chunk skipped, for every seed
    checkpoint: str | None = None  # the last checkpoint this process wrote

    def elapsed(self) -> float:
        return time.perf_counter() - self.start + self.elapsed_before

    def since_process_start(self) -> float | None:
        """Seconds since this process started (imports and compiles included)."""
        if self.startup_s is None:
            return None
        return self.startup_s + time.perf_counter() - self.start

    def meta(self) -> dict:
        """What a checkpoint records besides the state: where the run is, since when it was
        solved, and which run it is (a resume continues the same run)."""
        return {
            "run_id": self.run_id,
            "chunk": self.last_chunk,
            "env_steps": self.env_steps,
            "elapsed_s": self.elapsed(),
            "solved": self.solved_at,
            "solved_combinations": self.solved_combinations,
        }
