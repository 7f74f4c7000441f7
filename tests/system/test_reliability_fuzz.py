"""Issue 7 item 1: malformed datagrams against a running daemon (``tools/fuzz_daemon.py``).

The CI size is 15,000 datagrams (the 100,000-datagram figures are in ``docs/reliability.md``):
the daemon is ``mdcad run`` as a subprocess on the simulated rig with the real fusion and tracker,
and a well-behaved subscriber keeps its lease throughout.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import fuzz_daemon  # noqa: E402

from mdcad.config import ServerConfig  # noqa: E402
from mdcad.errors import ProtocolError  # noqa: E402
from mdcad.server import protocol as P  # noqa: E402
from mdcad.server.server import PoseServer  # noqa: E402

#: Kinds that can be well-formed requests (an unknown extra field, a long pad, a forged cookie, a
#: byte flip that keeps the JSON valid): the parser may accept them; the server refuses them later.
MAY_PARSE = {"flipped_json", "huge_number", "huge_string", "non_finite", "file_path", "forged_cookie"}


def test_every_kind_is_refused_by_the_parser():
    """Each malformed kind is a ProtocolError (never another exception), the others parse or are
    ProtocolErrors; the generator is deterministic for a seed and makes every kind."""
    rng = np.random.default_rng(1)
    for kind in fuzz_daemon.KINDS:
        for _ in range(60):
            data = fuzz_daemon.bad_datagram(rng, kind)
            if kind in MAY_PARSE:
                try:
                    req = P.parse_request(data)
                except ProtocolError:
                    continue
                assert req.cls in P.REQUEST_CLASSES
                continue
            with pytest.raises(ProtocolError):
                P.parse_request(data)
    a = [d for _, d in fuzz_daemon.bad_datagrams(7, 300)]
    b = [d for _, d in fuzz_daemon.bad_datagrams(7, 300)]
    assert a == b and len({k for k, _ in fuzz_daemon.bad_datagrams(7, 300)}) == len(fuzz_daemon.KINDS)


def test_handle_never_raises_amplifies_or_subscribes():
    """20,000 generated datagrams through the protocol logic: no exception, no reply larger than its
    request, no subscription, a bounded rate-limit table, errors counted."""
    server = PoseServer(ServerConfig(port=0), lambda: {"state": "running", "uptime_s": 1.0, "fps": 30.0})
    t = 100.0
    n_replies = 0
    for i, (kind, data) in enumerate(fuzz_daemon.bad_datagrams(3, 20_000)):
        addr = ("127.0.0.1", 40000 + i % 50)
        replies = server.handle(data[:2048], addr, now=t + i * 1e-4)  # what recvfrom(2048) hands over
        assert sum(len(r) for r in replies) <= len(data[:2048]), (kind, data[:60], replies)
        n_replies += len(replies)
    assert not server.subs
    assert len(server.limiter) == 1
    assert server.counters["bad_requests"] > 15_000
    # 2 s of simulated time: per-address burst 20 + 10/s
    assert n_replies <= 20 + 10 * 2.0 + 1


def test_fuzz_running_daemon_ci_size():
    """15,000 bad datagrams to `mdcad run`: alive, RSS bounded, replies rate-limited and never
    amplifying, the subscriber's POSE stream has no seq gap that STATUS does not count, a path in a
    datagram is never created, SIGTERM exits 0 within 2 s."""
    r = fuzz_daemon.run_fuzz(15_000, seed=11, log=lambda s: None)
    assert r["sent"] == 15_000
    assert r["alive"]
    assert r["amplification"] < 1.0
    assert r["replies"] <= 20 + 10 * (r["fuzz_s"] + 3.5) + 2, r
    assert r["rss_kb_after"] - r["rss_kb_before"] <= max(0.10 * r["rss_kb_before"], 16384), r
    assert r["poses_during"] > 0, r
    assert r["invalid_datagrams_to_subscriber"] == 0
    assert r["seq_gaps_in_window"] is not None
    assert r["seq_gaps_in_window"] <= r["policy_drops"] + r["seq_gap_slack"], r
    assert r["status_after"]["subscribers"] == 1 and r["status_after"]["state"] in ("running", "degraded")
    assert not r["file_probe_created"]
    assert r["exit_status"] == 0 and r["stop_s"] <= 2.0, r
    assert fuzz_daemon.verdict(r) == []
