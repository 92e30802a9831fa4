"""Library messages go through logging, above the progress bars; stdout keeps the results."""

from __future__ import annotations

import logging

import pytest

from distill import log as dlog


def test_messages_go_to_stderr_with_the_level_and_stdout_stays_clean(capsys, monkeypatch):
    monkeypatch.setenv("DISTILL_LOG", "info")
    dlog.configure()
    dlog.configure()   # idempotent: one handler
    logger = logging.getLogger("distill.something")
    logger.info("resuming from last.pt at step 4")
    logger.warning("no validation")
    out, err = capsys.readouterr()
    assert out == ""
    assert err.splitlines() == ["resuming from last.pt at step 4",
                                "distill: warning: no validation"]
    monkeypatch.setenv("DISTILL_LOG", "warning")
    dlog.configure()
    logger.info("hidden")
    assert capsys.readouterr().err == ""
    with pytest.raises(ValueError, match="DISTILL_LOG='loud'"):
        dlog.configure("loud")
    dlog.configure("info")
