"""Logging set-up: records go to the stderr of the moment, journal priorities under systemd."""

from __future__ import annotations

import io
import logging
import sys

import pytest

from mdcad.log import setup_logging


@pytest.fixture(autouse=True)
def _restore_logging():
    """setup_logging reconfigures the "mdcad" logger: give it back as it was."""
    logger = logging.getLogger("mdcad")
    saved = (logger.handlers[:], logger.level, logger.propagate)
    yield
    logger.handlers[:], logger.level, logger.propagate = saved[0], saved[1], saved[2]


def _emit(monkeypatch, text: str) -> str:
    out = io.StringIO()
    monkeypatch.setattr(sys, "stderr", out)
    logging.getLogger("mdcad.test").info(text)
    return out.getvalue()


def test_records_follow_stderr_when_it_is_replaced(monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    setup_logging()
    first = _emit(monkeypatch, "one")
    closed = io.StringIO()
    closed.close()
    monkeypatch.setattr(sys, "stderr", closed)  # the stderr of set-up is gone (a test's capture)
    second = _emit(monkeypatch, "two")
    assert first.endswith("INFO mdcad.test: one\n") and second.endswith("INFO mdcad.test: two\n")


def test_journal_lines_carry_the_syslog_priority(monkeypatch):
    monkeypatch.setenv("JOURNAL_STREAM", "8:1234")
    setup_logging()
    assert _emit(monkeypatch, "ready") == "<6>mdcad.test: ready\n"
    out = io.StringIO()
    monkeypatch.setattr(sys, "stderr", out)
    logging.getLogger("mdcad.test").warning("two\nlines")
    assert out.getvalue() == "<4>mdcad.test: two | lines\n"  # one journal line per record
