"""No silent hang: a run that makes no progress for `stall_warning_s` says so.

The training loop names what it waits on (`Watchdog.waiting("chunk 7")` around a chunk, an
evaluation, a compile, a checkpoint write); a daemon thread checks the clock. When one wait
has lasted `stall_warning_s`, it writes one report to stderr and to `run_dir/watchdog.log`:
what the run waits on, since when, and every Python thread's stack (`faulthandler`); the
report is repeated each further `stall_warning_s` the wait lasts. It only reports: the run
goes on waiting (SIGINT or SIGTERM still stop it after the current chunk, a second signal
at once). XLA's own threads are native code and do not appear in the stacks; a native
backtrace needs `gdb -p PID` or `py-spy dump --native --pid PID`, which the report names.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import sys
import threading
import time
from pathlib import Path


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
