"""The UDP server: handshake, no amplification, leases, limits, rate limits, STATUS, fan-out."""

from __future__ import annotations

import json
import socket
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from protocol_check import validate

from mdcad.config import RateLimitConfig, ServerConfig
from mdcad.errors import MdcadError
from mdcad.server import protocol as P
from mdcad.server.server import PoseServer, RateLimiter, ServerThread, TokenBucket
from mdcad.tracker.pose import PoseEstimate


class Clock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


def make(clock=None, status=None, **kw) -> PoseServer:
    kw.setdefault("allow", ["0.0.0.0/0", "::/0"])  # these tests use documentation addresses
    cfg = ServerConfig(port=0, **kw)
    return PoseServer(
        cfg,
        status or (lambda: {"state": "running", "uptime_s": 1.0, "fps": 30.0}),
        clock or Clock(),
        P.CookieSigner(30, key=b"k" * 32, clock=lambda: 5000.0),
    )


A = ("192.0.2.1", 40000)


def cookie_of(replies) -> str:
    msgs = [json.loads(r) for r in replies]
    return next(m["cookie"] for m in msgs if m["class"] == "CHALLENGE")


def test_handshake_then_subscription():
    s = make()
    req = P.watch_request()
    replies = s.handle(req, A)
    msgs = [validate(r) for r in replies]
    assert [m["class"] for m in msgs] == ["VERSION", "CHALLENGE"]
    assert msgs[0]["proto_major"] == 1 and msgs[0]["lease_s"] == 10
    assert sum(map(len, replies)) <= len(req)
    assert A not in s.subs  # no pose yet, no state kept
    assert s.handle(P.watch_request(cookie=msgs[1]["cookie"]), A) == []
    assert A in s.subs


@pytest.mark.parametrize(
    "data",
    [
        P.watch_request(pad_to=0),
        P.watch_request(pad_to=255),
        b'{"class":"WATCH","enable":true,"cookie":"nope"}',
        b"garbage",
        b'{"class":"STATUS"}',
        b"{" * 300,
        b'{"class":"WATCH","enable":true,"cookie":"' + b"A" * 22 + b'"}',
        P.encode({"class": "STATUS", "pad": "x" * 300}),
    ],
)
def test_no_amplification_before_the_cookie(data):
    s = make()
    replies = s.handle(data, A)
    assert sum(map(len, replies)) <= len(data)
    for r in replies:
        validate(r)
    assert not s.subs


def test_unpadded_watch_gets_nothing_or_a_short_error():
    s = make()
    assert s.handle(P.watch_request(pad_to=0), A) == []  # 31 bytes: no ERROR fits
    req = P.encode({"class": "WATCH", "enable": True, "pad": "x" * 80})
    (err,) = s.handle(req, A)
    assert validate(err)["class"] == "ERROR" and len(err) <= len(req)


def test_bad_cookie_or_other_address_does_not_subscribe():
    s = make()
    c = cookie_of(s.handle(P.watch_request(), A))
    req = P.watch_request(cookie=c)
    assert sum(map(len, s.handle(req, ("192.0.2.2", 40000)))) <= len(req)
    assert ("192.0.2.2", 40000) not in s.subs
    (err,) = s.handle(req, ("192.0.2.1", 40001))  # same host, other port: not its cookie
    assert json.loads(err)["class"] == "ERROR" and len(err) <= len(req)
    assert not s.subs


def test_lease_expiry_and_renewal():
    clock = Clock()
    s = make(clock, lease_s=10.0)
    c = cookie_of(s.handle(P.watch_request(), A))
    s.handle(P.watch_request(cookie=c), A)
    clock.t += 8
    s.handle(P.watch_request(cookie=c), A)  # renew
    clock.t += 8  # 16 s after subscribing, 8 after renewal: alive
    s._expire(clock.t)
    assert A in s.subs
    clock.t += 2.5
    s._expire(clock.t)
    assert A not in s.subs and s.counters["expired"] == 1


def test_unsubscribe_only_ends_that_address():
    s = make()
    b = ("192.0.2.9", 1)
    for addr in (A, b):
        s.handle(P.watch_request(cookie=cookie_of(s.handle(P.watch_request(), addr))), addr)
    assert s.handle(P.watch_request(enable=False), ("192.0.2.7", 5)) == []
    assert set(s.subs) == {A, b}
    s.handle(P.watch_request(enable=False), A)
    assert set(s.subs) == {b}


def test_subscriber_limit():
    s = make(max_subscribers=3)
    addrs = [(f"192.0.2.{i}", 1000 + i) for i in range(5)]
    outcomes = []
    for a in addrs:
        c = cookie_of(s.handle(P.watch_request(), a))
        outcomes.append([json.loads(r)["class"] for r in s.handle(P.watch_request(cookie=c), a)])
    assert len(s.subs) == 3 and outcomes[:3] == [[], [], []]
    assert outcomes[3] == ["ERROR"] and s.counters["refused"] == 2


def test_status_rules():
    s = make()
    small = P.encode({"class": "STATUS"})
    assert sum(map(len, s.handle(small, A))) <= len(small)
    c = cookie_of(s.handle(P.watch_request(), A))
    (full,) = s.handle(P.encode({"class": "STATUS", "cookie": c}), A)
    msg = validate(full)
    assert msg["class"] == "STATUS" and msg["state"] == "running" and msg["subscribers"] == 0
    assert len(full) > len(P.encode({"class": "STATUS", "cookie": c}))  # verified: may be larger
    padded = P.encode({"class": "STATUS", "pad": "x" * 400})
    (r,) = s.handle(padded, A)
    assert validate(r)["class"] == "STATUS" and len(r) <= len(padded)


def test_error_replies_are_rate_limited_per_address_and_globally():
    clock = Clock()
    rl = RateLimitConfig(per_address_hz=5, per_address_burst=10, global_hz=20, global_burst=30, table_size=8)
    s = make(clock, rate_limit=rl)
    bad = b'{"class":"NOPE","pad":"xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx"}'
    got = sum(len(s.handle(bad, A)) for _ in range(100))
    assert got == 10  # the burst, then nothing at the same instant
    clock.t += 1.0
    assert sum(len(s.handle(bad, A)) for _ in range(100)) == 5
    many = sum(len(s.handle(bad, (f"198.51.100.{i}", 9))) for i in range(200))
    assert many <= 30  # global bucket
    assert len(s.limiter) <= 8  # bounded table


def test_token_bucket_and_limiter_table():
    b = TokenBucket(2, 3, 0.0)
    assert [b.take(0.0) for _ in range(4)] == [True, True, True, False]
    assert b.take(0.5) and not b.take(0.5)
    lim = RateLimiter(RateLimitConfig(table_size=4), 0.0)
    for i in range(100):
        lim.allow(f"h{i}", 0.0)
    assert len(lim) == 4


def _pose(seq):
    return PoseEstimate(seq, seq / 30, False, np.zeros(22), np.ones((14, 3)), 0.9, 100)


def test_publish_over_real_sockets_and_push():
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(2)
    cfg = ServerConfig(host="127.0.0.1", port=0)
    from mdcad.config import Destination

    cfg.push = [Destination("127.0.0.1", sink.getsockname()[1])]
    server = PoseServer(cfg, lambda: {"state": "running", "uptime_s": 0.0, "fps": 0.0})
    host, port = server.bind()
    stop = threading.Event()
    th = ServerThread(server, stop)
    th.start()
    cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cli.settimeout(2)
    try:
        cli.sendto(P.watch_request(), (host, port))
        got = [json.loads(cli.recvfrom(2048)[0]) for _ in range(2)]
        cookie = next(m["cookie"] for m in got if m["class"] == "CHALLENGE")
        cli.sendto(P.watch_request(cookie=cookie), (host, port))
        for _ in range(100):
            if server.subs:
                break
            stop.wait(0.01)
        assert server.publish(_pose(1)) == 2  # the subscriber and the push destination
        assert validate(cli.recvfrom(2048)[0])["seq"] == 1
        assert validate(sink.recvfrom(2048)[0])["seq"] == 1
        # a subscriber that went away does not stop the others
        cli.sendto(P.watch_request(enable=False), (host, port))
        for _ in range(100):
            if not server.subs:
                break
            stop.wait(0.01)
        assert server.publish(_pose(2)) == 1
    finally:
        stop.set()
        th.join(1)
        server.close()
        cli.close()
        sink.close()


# a handful of malformed datagrams (the large fuzz campaign is the reliability suite's)
_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=40),
    lambda kids: st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=10), kids, max_size=5),
    max_leaves=20,
)
_requestish = st.fixed_dictionaries(
    {"class": st.sampled_from(["WATCH", "STATUS", "POSE", "", "watch"]) | st.text(max_size=8)},
    optional={"enable": _json, "cookie": _json, "pad": _json},
)


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.binary(max_size=1600), _json.map(lambda v: json.dumps(v).encode()),
                 _requestish.map(lambda v: json.dumps(v).encode())))  # fmt: skip
def test_arbitrary_datagrams_never_raise_nor_amplify(data):
    s = make()
    replies = s.handle(data, A)
    assert sum(map(len, replies)) <= len(data)
    for r in replies:
        validate(r)
    assert not s.subs


def test_status_flood_is_cheap_and_bounded():
    calls = []

    def status():
        calls.append(1)
        return {"state": "running", "uptime_s": 1.0, "fps": 30.0}

    clock = Clock()
    s = make(clock, status=status)
    c = cookie_of(s.handle(P.watch_request(), A))
    req = P.encode({"class": "STATUS", "cookie": c})
    replies = sum(len(s.handle(req, A)) for _ in range(1000))
    assert replies == 20 - 1  # the per-address burst (one token went to the handshake)
    assert len(calls) == 1  # computed once per cache period, never once per request


def test_multicast_output():
    import struct

    from mdcad.config import MulticastConfig

    group = "239.255.71.10"
    r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    r.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    r.bind(("", 0))
    port = r.getsockname()[1]
    try:
        mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("127.0.0.1"))
        r.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
    except OSError as exc:
        r.close()
        pytest.skip(f"no multicast on loopback here: {exc}")
    r.settimeout(2)
    cfg = ServerConfig(host="127.0.0.1", port=0, multicast=MulticastConfig(group, port, 1, "127.0.0.1"),
                       allow=["127.0.0.0/8", group])
    server = PoseServer(cfg)
    server.bind()
    try:
        assert server.publish(_pose(5)) == 1
        assert validate(r.recvfrom(2048)[0])["seq"] == 5
    finally:
        server.close()
        r.close()


def test_reconfigure_rebinds_or_changes_nothing():
    server = PoseServer(ServerConfig(host="127.0.0.1", port=0, lease_s=10))
    server.bind()
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", 0))
    try:
        old = server.address
        with pytest.raises(MdcadError, match="cannot bind"):
            server.reconfigure(ServerConfig(host="127.0.0.1", port=blocker.getsockname()[1], lease_s=3))
        assert server.address == old and server.cfg.lease_s == 10
        free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
        free.close()
        server.reconfigure(ServerConfig(host="127.0.0.1", port=port, lease_s=3))
        assert server.cfg.lease_s == 3 and server.address == ("127.0.0.1", port)
        assert server.serve_once(0.01) == 0
    finally:
        server.close()
        blocker.close()


def test_expired_cookie_gets_an_error_that_fits():
    s = make()
    stale = P.CookieSigner(30, key=b"z" * 32).issue(A)  # e.g. from before a daemon restart
    req = P.watch_request(cookie=stale)
    (err,) = s.handle(req, A)
    msg = validate(err)
    assert msg["class"] == "ERROR" and "cookie" in msg["message"] and len(err) <= len(req)
    assert not s.subs


def test_a_live_lease_renews_with_its_cookie_beyond_the_cookie_window():
    clock = Clock()
    wall = [5000.0]
    s = make(clock, lease_s=10.0)
    s.cookies = P.CookieSigner(30, key=b"k" * 32, clock=lambda: wall[0])
    c = cookie_of(s.handle(P.watch_request(), A))
    renew = P.watch_request(cookie=c)
    s.handle(renew, A)
    for _ in range(30):  # 5 minutes of renewals every 10 s, far beyond the 30-60 s cookie life
        clock.t += 9.0
        wall[0] += 9.0
        assert s.handle(renew, A) == []
        s._expire(clock.t)
        assert A in s.subs
    assert not s.cookies.check(A, c)  # the cookie itself has long expired...
    clock.t += 11.0
    s._expire(clock.t)  # ...so once the lease lapses it cannot be revived with it
    (err,) = s.handle(renew, A)
    assert "cookie" in json.loads(err)["message"] and A not in s.subs


def test_bind_errors_say_whether_the_config_is_wrong():
    from mdcad.errors import ConfigError

    with pytest.raises(ConfigError) as ei:
        PoseServer(ServerConfig(host="192.0.2.77", port=7110)).bind()  # not an address of this host
    assert ei.value.key == "server.host"
    with pytest.raises(ConfigError, match="cannot resolve"):
        PoseServer(ServerConfig(host="no-such-host.invalid", port=7110)).bind()
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:  # in use: a plain error (it may pass, so systemd's restart is right)
        with pytest.raises(MdcadError, match="cannot bind") as ei:
            PoseServer(ServerConfig(host="127.0.0.1", port=busy.getsockname()[1])).bind()
        assert not isinstance(ei.value, ConfigError)
    finally:
        busy.close()


def test_the_wire_check_rejects_json_nulls_not_the_word():
    """The protocol's no-null rule is about JSON nulls: an ERROR that quotes a client's class
    "null" is a valid datagram (a case the fuzz test found), a field set to null is not."""
    from protocol_check import nulls

    ok = b'{"class":"ERROR","message":"unknown class \'null\'"}'
    assert validate(ok)["message"] == "unknown class 'null'"
    assert nulls({"class": "POSE", "markers": {"RW": None}, "dof": [0.0, None]}) == ["markers.RW", "dof[1]"]
    import jsonschema

    with pytest.raises((AssertionError, jsonschema.ValidationError)):  # the schema or the null check
        validate(b'{"class":"ERROR","message":null}')
