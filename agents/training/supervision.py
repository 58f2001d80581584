"""Watching over a run as it trains: where it is (`Progress`), the signals that stop it
(`Signals`, `Interrupted`), and the watchdog that says when it makes no progress.

SIGINT or SIGTERM asks the loop to stop after the current chunk, which then checkpoints and
writes the summary, and `Interrupted` says how to resume; a second signal stops at once.

No silent hang: a run that makes no progress for `stall_warning_s` says so. The training loop
names what it waits on (`Watchdog.waiting("chunk 7")` around a chunk, an evaluation, a
compile, a checkpoint write); a daemon thread checks the clock. When one wait has lasted
`stall_warning_s`, it writes one report to stderr and to `run_dir/watchdog.log`: what the run
waits on, since when, and every Python thread's stack (`faulthandler`); the report is
repeated each further `stall_warning_s` the wait lasts. It only reports: the run goes on
waiting (SIGINT or SIGTERM still stop it after the current chunk, a second signal at once).
XLA's own threads are native code and do not appear in the stacks; a native backtrace needs
`gdb -p PID` or `py-spy dump --native --pid PID`, which the report names.
"""

from __future__ import annotations

import contextlib
import dataclasses
import faulthandler
import os
import signal
import sys
import threading
import time
import uuid
from pathlib import Path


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


class Signals:
    """SIGINT and SIGTERM while training: the first asks the loop to stop after the current
    chunk (which then checkpoints and writes the summary); a second stops at once."""

    def __init__(self):
        self.received: signal.Signals | None = None
        self._previous = {}

    def __enter__(self) -> Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.received is not None:
            raise KeyboardInterrupt
        self.received = signal.Signals(signum)

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class Interrupted(Exception):
    """A run stopped by SIGINT or SIGTERM after a chunk, its checkpoint and summary written;
    `exit_code` is the shell's convention (128 + the signal's number)."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


class Watchdog:
    """Reports waits longer than `timeout_s` (None or 0: never) on stderr and in `log_path`."""

    def __init__(self, timeout_s: float | None, log_path: Path | None, poll_s: float = 1.0):
        self.timeout_s = timeout_s or None
        self.log_path = log_path
        self.poll_s = min(poll_s, self.timeout_s or poll_s)
        self.reports = 0  # how many reports were written (tests read it)
        self._what: str | None = None
        self._since = 0.0
        self._next_report = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> Watchdog:
        if self.timeout_s is not None:
            self._thread = threading.Thread(target=self._watch, name="rlcart-watchdog", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    @contextlib.contextmanager
    def waiting(self, what: str):
        """Inside: the run waits on `what` (e.g. "chunk 3: its updates and metrics")."""
        with self._lock:
            self._what, self._since = what, time.monotonic()
            self._next_report = self._since + (self.timeout_s or 0.0)
        try:
            yield
        finally:
            with self._lock:
                self._what = None

    def _watch(self) -> None:
        while not self._stop.wait(self.poll_s):
            with self._lock:
                what, since, due = self._what, self._since, self._next_report
                if what is None or time.monotonic() < due:
                    continue
                self._next_report = due + self.timeout_s
            self._report(what, time.monotonic() - since)

    def _report(self, what: str, waited: float) -> None:
        started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(time.time() - waited))
        message = (
            f"rlcart: no progress for {waited:.1f} s: the run is waiting on {what} (since "
            f"{started}, stall_warning_s={self.timeout_s:g}). It goes on waiting; Ctrl-C stops "
            f"it after the current chunk. Every Python thread's stack is in "
            f"{self.log_path or 'this report'}; for XLA's native threads run "
            f"`gdb -p {os.getpid()} -batch -ex 'thread apply all bt'` or `py-spy dump --native "
            f"--pid {os.getpid()}`"
        )
        print(message, file=sys.stderr, flush=True)
        if self.log_path is not None:
            try:
                self.log_path.parent.mkdir(parents=True, exist_ok=True)
                with open(self.log_path, "a") as log:
                    log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {message}\n")
                    log.flush()
                    faulthandler.dump_traceback(log, all_threads=True)
                    log.write("\n")
            except OSError as err:  # a full disk must not end the run: say so and go on
                print(f"rlcart: could not write {self.log_path}: {err}", file=sys.stderr)
        else:
            faulthandler.dump_traceback(sys.stderr, all_threads=True)
        self.reports += 1
