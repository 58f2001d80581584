"""SIGINT and SIGTERM while a run trains."""

from __future__ import annotations

import signal
import threading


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
