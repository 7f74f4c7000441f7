"""Issue 7 item 6: soak. ``mdcad run`` on the simulated rig at full camera rate with a subscriber and
a fake systemd notify socket (``tools/soak.py``); the 10-minute figures are in
``docs/reliability.md``, CI runs 60 seconds."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import soak  # noqa: E402


@pytest.mark.slow
def test_soak_60_seconds():
    """RSS growth <= 5 % after a 15 s warm-up, no fd growth, WATCHDOG=1 at most 3 intervals apart
    (interval 1 s), every datagram schema-valid, every seq gap a counted drop, SIGTERM: exit 0 in 2 s."""
    r = soak.run_soak(60.0, warmup_s=15.0, sample_s=2.0, watchdog_usec=2_000_000,
                      config_text=soak.CHEAP_CONFIG, log=lambda s: None)  # fmt: skip
    assert r.get("crashed") is None
    assert r["ready"] and r["stopping"]
    assert r["rss_growth"] <= 0.05, r
    assert r["fds_end"] <= r["fds_after_warmup"], r
    assert r["watchdog_pings"] >= 60 / 1.0 * 0.5, r  # one per second expected; a loaded machine may lag
    assert r["watchdog_max_gap_s"] is not None and r["watchdog_max_gap_s"] <= 3.0, r
    assert r["invalid"] == 0, r["invalid_examples"]
    assert r["poses"] >= 60, r
    assert r["seq_gaps_in_window"] <= r["policy_drops"] + r["seq_gap_slack"], r
    assert r["exit_status"] == 0 and r["stop_s"] <= soak.STOP_LIMIT_S, r
    assert soak.verdict(r) == []


def test_a_port_taken_before_the_daemon_binds_it_is_tried_again(monkeypatch):
    """free_port's port is free when asked, not reserved: a daemon that finds it taken exits
    ("Address already in use") and the soak starts it again on another port, instead of
    waiting two minutes for a handshake nobody answers."""
    import socket

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    busy = taken.getsockname()[1]
    ports = iter([busy, soak.free_port()])
    monkeypatch.setattr(soak, "free_port", lambda: next(ports))
    said = []
    try:
        r = soak.run_soak(2.0, warmup_s=0.5, sample_s=0.5, config_text=soak.CHEAP_CONFIG, log=said.append)
    finally:
        taken.close()
    assert any("was taken before the daemon bound it" in s for s in said)
    assert r["port"] != busy
    assert r["poses"] > 0 and r["exit_status"] == 0


def test_free_ports_lie_outside_the_kernels_ephemeral_range():
    from mdcad.server.client import _ephemeral_range, free_udp_port

    lo, hi = _ephemeral_range()
    ports = {free_udp_port() for _ in range(20)}
    assert all(not lo <= p <= hi for p in ports) and len(ports) > 10
