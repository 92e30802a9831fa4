"""Stopping a training run cleanly: SIGINT and SIGTERM ask the loop to stop at the next step
boundary, after it saves ``last.pt``; a second signal stops at once."""

from __future__ import annotations

import logging
from typing import Any

log = logging.getLogger(__name__)


class TrainingInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped the run at a step boundary, after saving ``last.pt``. The
    message says where and how to resume; ``exit_code`` is 128 + the signal (130, 143)."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


class StopSignals:
    """While active, SIGINT and SIGTERM ask the loop to stop at the next step boundary (it
    saves ``last.pt`` first); a second signal stops at once. Only the main thread can
    install handlers; elsewhere the signals keep Python's defaults."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: Any) -> None:
        if self.received is not None:
            raise KeyboardInterrupt
        self.received = signum
        log.warning("stopping after this step to save last.pt (again to stop at once)")

    def __exit__(self, *exc: Any) -> None:
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
