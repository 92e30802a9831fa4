"""Logging for the library: what a module reports while it works goes to ``logging``
(``logging.getLogger(__name__)``); stdout is kept for the results a command exists to print
(tables, reports, what it wrote).

:func:`configure` is called once by the ``distill`` command line: messages go to stderr
through ``tqdm.write``, so they appear above a progress bar instead of breaking it. The
level is ``$DISTILL_LOG`` (``info`` by default; ``warning`` quiets the progress notes,
``debug`` shows more). A library caller configures logging as it likes.
"""

from __future__ import annotations

import logging
import os
import sys

from distill.core.errors import InputError

LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
          "error": logging.ERROR}


class TqdmHandler(logging.Handler):
    """Writes each record to the current ``sys.stderr`` with ``tqdm.write`` (plain ``print``
    where tqdm is not installed, as in the runtime-only install)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = self.format(record)
            try:
                from tqdm import tqdm
            except ImportError:
                print(msg, file=sys.stderr)
            else:
                tqdm.write(msg, file=sys.stderr)
        except Exception:  # noqa: BLE001 - logging must never raise (logging's own rule)
            self.handleError(record)


class _Format(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        if record.levelno >= logging.WARNING:
            return f"distill: {record.levelname.lower()}: {text}"
        return text


def configure(level: str | None = None) -> None:
    """Route the ``distill`` loggers to stderr above the progress bars (idempotent)."""
    name = (level or os.environ.get("DISTILL_LOG") or "info").lower()
    if name not in LEVELS:
        raise InputError(f"DISTILL_LOG={name!r}: one of {list(LEVELS)}")
    root = logging.getLogger("distill")
    root.setLevel(LEVELS[name])
    if not any(isinstance(h, TqdmHandler) for h in root.handlers):
        handler = TqdmHandler()
        handler.setFormatter(_Format())
        root.addHandler(handler)
