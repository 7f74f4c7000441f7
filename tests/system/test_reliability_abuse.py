"""Issue 7 item 2: abuse of the UDP service. A running daemon (in-process, the real simulated rig,
fusion and tracker) is sent WATCH and STATUS requests of many sizes from addresses that never return
the cookie; floods of WATCHes and STATUS requests; more subscribers than allowed; leases left to
lapse. Everything is sent to 127.0.0.1 only."""

from __future__ import annotations

import dataclasses
import json
import socket
import sys
import threading
import time
from pathlib import Path

import pytest
from protocol_check import validate

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

from fuzz_daemon import udp_queue  # noqa: E402
from soak import Subscriber, udp_local_address  # noqa: E402

from mdcad.config import RateLimitConfig, default_config, load_config, parse_config  # noqa: E402
from mdcad.server import protocol as P  # noqa: E402
from mdcad.server.daemon import Daemon  # noqa: E402
from mdcad.server.notify import Notifier  # noqa: E402

LEASE_S = 2.0
MAX_SUBS = 4
#: high enough that no reply of the size sweep is suppressed (the true reply sizes are measured)
OPEN_LIMITS = RateLimitConfig(per_address_hz=1e4, per_address_burst=1e4, global_hz=1e5, global_burst=1e5)


@pytest.fixture(scope="module")
def daemon():
    cfg = parse_config(
        {
            # every client here is 127.0.0.1: the per-address share is the global table (the
            # per-address limits have tests of their own, tests/server/test_server_access.py)
            "server": {"max_subscribers": MAX_SUBS, "lease_s": LEASE_S, "max_per_address": 3 * MAX_SUBS,
                       "max_per_network": 3 * MAX_SUBS},
            "tracker": {"particles": 200, "max_points": 600},
        }
    )
    d = Daemon(cfg, port=0, notifier=Notifier(""))
    d.start()
    try:
        yield d
    finally:
        d.stop()


def set_limits(d: Daemon, limits: RateLimitConfig) -> None:
    """Apply a server section with other rate limits (the SIGHUP path; fresh buckets)."""
    d.server.reconfigure(dataclasses.replace(d.server.cfg, rate_limit=limits))


class ControlSubscriber:
    """A well-behaved subscriber pumping in a thread (proves the POSE stream is flowing)."""

    def __init__(self, port: int):
        self.sub = Subscriber(port)
        self.sub.handshake(timeout=60.0)
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self):
        while not self._stop.is_set():
            self.sub.pump(0.1)

    def wait_poses(self, n: int, timeout: float = 90.0) -> None:
        end = time.monotonic() + timeout
        start = self.sub.poses
        while self.sub.poses - start < n:
            assert time.monotonic() < end, "no POSE stream"
            time.sleep(0.05)

    def close(self):
        self._stop.set()
        self._th.join(2.0)
        self.sub.close()


def sized(cls: str, size: int, **fields) -> bytes:
    """A request of class ``cls`` of exactly ``size`` bytes (padded with ``pad``; ``size`` must be
    at least the unpadded length + 8)."""
    base = {"class": cls, **fields, "pad": ""}
    n = size - len(json.dumps(base, separators=(",", ":")))
    assert n >= 0, (cls, size)
    base["pad"] = "x" * n
    data = json.dumps(base, separators=(",", ":")).encode()
    assert len(data) == size
    return data


def requests_of_many_sizes() -> list[tuple[str, bytes]]:
    out = [
        ("WATCH unpadded", b'{"class":"WATCH","enable":true}'),
        ("WATCH unpadded, spaces", b'{ "class" : "WATCH" , "enable" : true }'),
        ("WATCH enable false", b'{"class":"WATCH","enable":false}'),
        ("WATCH forged cookie", P.watch_request(cookie="A" * 22)),
        ("WATCH wrong-length cookie", P.watch_request(cookie="abc")),
        ("STATUS bare", b'{"class":"STATUS"}'),
        ("STATUS forged cookie", P.encode({"class": "STATUS", "cookie": "B" * 22})),
        ("bad JSON", b'{"class":'),
        ("random byte", b"\x01"),
    ]
    for n in (48, 64, 100, 128, 150, 160, 180, 200, 255, 256, 257, 300, 512, 1024, 1400):
        out.append((f"WATCH padded {n}", sized("WATCH", n, enable=True)))
    for n in (32, 64, 128, 256, 400, 600, 800, 1000, 1200, 1400):
        out.append((f"STATUS padded {n}", sized("STATUS", n)))
    return out


def collect(socks: list[socket.socket], wait: float) -> list[list[bytes]]:
    """Every datagram each socket receives within ``wait`` seconds (generous on a loaded machine)."""
    got: list[list[bytes]] = [[] for _ in socks]
    for s in socks:
        s.setblocking(False)
    end = time.monotonic() + wait
    while time.monotonic() < end:
        for i, s in enumerate(socks):
            try:
                while True:
                    got[i].append(s.recv(65536))
            except (BlockingIOError, ConnectionRefusedError):
                pass
        time.sleep(0.02)
    return got


def test_no_amplification_over_many_request_sizes(daemon):
    """Each request from a fresh address that never returns its cookie: the replies total no more
    bytes than the request (factor <= 1), the 256-byte WATCH gets VERSION + CHALLENGE and no shorter
    WATCH does, and no POSE ever arrives, while a subscriber with the cookie gets the stream."""
    set_limits(daemon, OPEN_LIMITS)
    addr = daemon.server.address
    ctl = ControlSubscriber(addr[1])
    socks = []
    rows = []
    try:
        ctl.wait_poses(3)
        reqs = requests_of_many_sizes()
        for _, data in reqs:  # one fresh address per request, all sent first, replies collected after
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
            s.sendto(data, addr)
        got = collect(socks, 1.5)
        for (label, data), replies in zip(reqs, got, strict=True):
            out = sum(len(r) for r in replies)
            classes = [json.loads(validate(r) and r)["class"] for r in replies]
            rows.append((label, len(data), out, out / len(data), classes))
            assert out <= len(data), (label, replies)
            assert "POSE" not in classes
            if label.startswith("WATCH padded"):
                n = len(data)
                assert (classes == ["VERSION", "CHALLENGE"]) == (n >= P.MIN_WATCH_SIZE), (label, classes)
        # the stream keeps flowing to the subscriber, never to the others
        ctl.wait_poses(3)
        time.sleep(0.5)
        for s in socks:
            s.settimeout(0.01)
            while True:
                try:
                    msg = json.loads(s.recv(65536))
                except (TimeoutError, ConnectionRefusedError):
                    break
                assert msg["class"] != "POSE"
        assert daemon.status()["subscribers"] == 1
    finally:
        for s in socks:
            s.close()
        ctl.close()
    worst = max(r[3] for r in rows)
    total_in, total_out = sum(r[1] for r in rows), sum(r[2] for r in rows)
    print("\nrequest                      bytes_in bytes_out factor  replies")
    for label, n_in, n_out, f, classes in rows:
        print(f"{label:28s} {n_in:8d} {n_out:9d} {f:6.3f}  {','.join(classes) or '-'}")
    print(f"worst factor {worst:.3f}; aggregate {total_out}/{total_in} = {total_out / total_in:.3f}")
    assert worst <= 1.0


def test_flood_keeps_no_state_and_rate_limits_replies(daemon):
    """5,000 padded WATCHes and 5,000 STATUS requests from 64 source ports within a few seconds:
    no subscription, a rate-limit table of one entry (the host), replies within the per-address
    bucket (burst 20 + 10/s), and the subscriber's stream goes on."""
    set_limits(daemon, RateLimitConfig())  # the defaults
    addr = daemon.server.address
    ctl = ControlSubscriber(addr[1])
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(64)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
    c0 = dict(daemon.server.counters)
    try:
        ctl.wait_poses(2)
        poses0 = ctl.sub.poses
        watch, status = P.watch_request(), sized("STATUS", 1400)
        t0 = time.monotonic()
        replies = 0
        for i in range(10_000):
            socks[i % 64].sendto(watch if i % 2 else status, addr)
            if i % 64 == 63:
                time.sleep(0.002)
                t_q = time.monotonic() + 2.0
                while (udp_queue(addr[1]) or (0, 0))[0] > 65536 and time.monotonic() < t_q:
                    time.sleep(0.002)  # the daemon's receive queue never overflows: it sees every one
                for s in socks:
                    try:
                        while s.recv(65536):
                            replies += 1
                    except (BlockingIOError, ConnectionRefusedError):
                        pass
        time.sleep(0.5)
        for s in socks:
            try:
                while s.recv(65536):
                    replies += 1
            except (BlockingIOError, ConnectionRefusedError):
                pass
        elapsed = time.monotonic() - t0
        handled = daemon.server.counters["requests"] - c0["requests"]
        assert handled >= 9_900, handled  # the daemon saw (nearly) all of them
        assert daemon.status()["subscribers"] == 1
        assert len(daemon.server.limiter) == 1
        # a WATCH answer is 2 datagrams per token; STATUS 1
        assert replies <= 2 * (20 + 10 * elapsed) + 2, (replies, elapsed)
        assert daemon.server.counters["suppressed"] - c0["suppressed"] >= 9_000
        ctl.wait_poses(2)
        assert ctl.sub.poses > poses0
        print(f"\nflood: {handled} requests in {elapsed:.1f} s -> {replies} replies; stream kept")
    finally:
        for s in socks:
            s.close()
        ctl.close()


def test_subscriber_limit_holds_under_a_flood_of_handshakes(daemon):
    """3 x max_subscribers clients do the full handshake: exactly max_subscribers leases exist, the
    others get ERROR 'subscriber limit', and the limit frees up when a lease ends."""
    set_limits(daemon, OPEN_LIMITS)
    addr = daemon.server.address
    subs = []
    try:
        for _ in range(3 * MAX_SUBS):
            s = Subscriber(addr[1])
            s.handshake(timeout=10.0)  # sends the WATCH with the cookie
            subs.append(s)
        time.sleep(0.3)
        for s in subs:
            s.pump(0.1)
        assert daemon.status()["subscribers"] == MAX_SUBS
        assert not any(s.errors for s in subs[:MAX_SUBS])
        assert all(s.errors for s in subs[MAX_SUBS:])
        errors = [e for s in subs for e in s.errors]
        assert all(e == f"subscriber limit ({MAX_SUBS}) reached" for e in errors), errors
        # the first MAX_SUBS are the subscribers
        for s in subs[:MAX_SUBS]:
            s.renew()
        t_end = time.monotonic() + 30
        while not all(s.poses for s in subs[:MAX_SUBS]) and time.monotonic() < t_end:
            for s in subs:
                s.pump(0.05)
        assert all(s.poses > 0 for s in subs[:MAX_SUBS])
        assert not any(s.poses for s in subs[MAX_SUBS:])
        subs[0].sock.sendto(P.watch_request(enable=False), addr)
        time.sleep(0.2)
        assert daemon.status()["subscribers"] == MAX_SUBS - 1
        subs[-1].errors.clear()
        subs[-1].renew()
        time.sleep(0.2)
        assert daemon.status()["subscribers"] == MAX_SUBS
    finally:
        for s in subs:
            s.close()
    time.sleep(0.2)


def test_leases_expire(daemon):
    """A subscriber that stops renewing stops getting POSE within the lease; STATUS counts it out."""
    set_limits(daemon, OPEN_LIMITS)
    addr = daemon.server.address
    s = Subscriber(addr[1])
    try:
        s.handshake(timeout=10.0)
        end = time.monotonic() + 60
        while s.poses < 2:
            assert time.monotonic() < end
            s.pump(0.1)
        assert daemon.status()["subscribers"] == 1
        # stop renewing: read without renewing
        t_last_renew = s.renew_at - s.lease_s / 3
        last_pose = None
        s.sock.settimeout(0.1)
        stop_at = time.monotonic() + LEASE_S + 2.5
        while time.monotonic() < stop_at:
            try:
                msg = s.handle(s.sock.recv(4096))
            except (TimeoutError, ConnectionRefusedError):
                continue
            if msg and msg["class"] == "POSE":
                last_pose = time.monotonic()
        assert last_pose is not None
        assert last_pose - t_last_renew <= LEASE_S + 0.5, last_pose - t_last_renew
        assert daemon.status()["subscribers"] == 0
        assert daemon.server.counters["expired"] >= 1
    finally:
        s.close()


def test_service_binds_loopback_unless_configured(daemon, tmp_path):
    """The default config, the shipped config/mdcad.yaml, and a running daemon without --host: bound to
    127.0.0.1 (checked in /proc/net/udp too), not the wildcard address."""
    assert default_config().server.host == "127.0.0.1"
    assert load_config(ROOT / "config" / "mdcad.yaml").server.host == "127.0.0.1"
    host, port = daemon.server.address
    assert host == "127.0.0.1"
    assert udp_local_address(port) == "127.0.0.1"
    # configured otherwise: the config's address is used
    f = tmp_path / "lan.yaml"
    f.write_text("server: {host: 0.0.0.0}\n")
    assert load_config(f).server.host == "0.0.0.0"
