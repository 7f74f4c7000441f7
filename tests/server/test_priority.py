"""pipeline.nice: the daemon raises its priority at start where allowed, never lowers it."""

import os
import subprocess
import sys
import textwrap

import pytest

from mdcad import config as C
from mdcad.errors import ConfigError
from mdcad.server import priority


def _in_child(code: str) -> str:
    """Run ``code`` in a fresh interpreter (the test process's own priority stays as it is)."""
    cmd = [sys.executable, "-c", textwrap.dedent(code)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_none_and_a_lower_priority_leave_the_process_as_it_is():
    now = priority.current_nice()
    assert priority.apply_nice(None) == (now, None)
    assert priority.apply_nice(now + 3) == (now, None)  # never made nicer than it was started
    assert priority.current_nice() == now


@pytest.mark.skipif(os.geteuid() != 0, reason="raising a priority needs root here")
def test_raised_once_and_kept_and_inherited_by_threads():
    out = _in_child("""
        import threading
        from mdcad.server.priority import apply_nice, current_nice
        start = current_nice()
        a = apply_nice(start - 4)
        b = apply_nice(start - 2)          # a weaker request keeps the higher priority
        seen = []
        t = threading.Thread(target=lambda: seen.append(current_nice())); t.start(); t.join()
        print(start, a[0], a[1], b[0], seen[0])
    """)
    start, a, why, b, thread = out.split()
    assert int(a) == int(start) - 4 and why == "None"
    assert int(b) == int(a) and int(thread) == int(a)


def test_a_refusal_is_one_reason_and_no_change(monkeypatch, caplog):
    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(priority.os, "setpriority", refuse)
    now = priority.current_nice()
    got, why = priority.apply_nice(now - 5)
    assert got == now
    assert why == f"the system refused nice {now - 5} (Operation not permitted); running at nice {now}"


@pytest.mark.parametrize("value", [20, -21, 1.5, "high", True])
def test_config_rejects_a_nice_out_of_range(tmp_path, value):
    f = tmp_path / "c.yaml"
    f.write_text(f"pipeline:\n  nice: {value!r}\n".replace("'", ""))
    with pytest.raises(ConfigError) as ei:
        C.load_config(f)
    assert "pipeline.nice" in str(ei.value)


def test_config_default_and_null(tmp_path):
    assert C.load_config(None).pipeline.nice == -5
    f = tmp_path / "c.yaml"
    f.write_text("pipeline:\n  nice: null\n")
    assert C.load_config(f).pipeline.nice is None
