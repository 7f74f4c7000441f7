"""Who may talk to mdcad: fair leases per address and per network, allowed networks (issue 24)."""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from mdcad.config import Destination, MulticastConfig, ServerConfig
from mdcad.errors import ConfigError
from mdcad.server import protocol as P
from mdcad.server.access import AllowList, network_of, reclaim_from
from mdcad.server.server import PoseServer, ServerThread


class Clock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


def make(clock=None, **kw) -> PoseServer:
    return PoseServer(ServerConfig(port=0, **kw), lambda: {"state": "running"}, clock or Clock(),
                      P.CookieSigner(30, key=b"k" * 32, clock=lambda: 5000.0))  # fmt: skip


def subscribe(s: PoseServer, addr) -> list[dict]:
    """The full handshake from ``addr``; the replies to the WATCH with the cookie."""
    challenge = [json.loads(r) for r in s.handle(P.watch_request(), addr)]
    cookie = next(m["cookie"] for m in challenge if m["class"] == "CHALLENGE")
    return [json.loads(r) for r in s.handle(P.watch_request(cookie=cookie), addr)]


def test_allow_list_defaults_to_loopback_and_maps_ipv4_in_ipv6():
    a = AllowList([])
    assert a.permits("127.0.0.1") and a.permits("127.3.2.1") and a.permits("::1")
    assert a.permits("::ffff:127.0.0.1")  # a dual-stack socket's view of an IPv4 client
    assert not a.permits("192.168.1.5") and not a.permits("::ffff:192.168.1.5") and not a.permits("x")
    lan = AllowList(["192.168.1.0/24"])
    assert lan.permits("192.168.1.200") and not lan.permits("192.168.2.1") and not lan.permits("127.0.0.1")


def test_network_of_is_the_slash_24_or_slash_64():
    assert network_of("10.1.2.3") == "10.1.2.0/24"
    assert network_of("::ffff:10.1.2.3") == "10.1.2.0/24"
    assert network_of("2001:db8:1:2:3:4:5:6") == "2001:db8:1:2::/64"


def test_reclaim_only_from_an_address_holding_two_more():
    assert reclaim_from(["a"] * 4, "b") == "a"
    assert reclaim_from(["a", "b"], "c") is None  # everyone holds one: no one is greedy
    assert reclaim_from(["a", "a", "b"], "b") is None  # a holds one more than b: even enough
    assert reclaim_from(["a", "a", "a", "b"], "b") == "a"
    assert reclaim_from(["a"] * 4, "a") is None  # never from oneself
    assert reclaim_from([], "a") is None


def test_per_address_limit_names_the_limit():
    s = make(allow=["0.0.0.0/0"], max_per_address=4)
    results = [subscribe(s, ("192.0.2.1", 1000 + i)) for i in range(6)]
    assert results[:4] == [[]] * 4
    for r in results[4:]:
        assert [m["class"] for m in r] == ["ERROR"]
        assert "per-address lease limit (4)" in r[0]["message"]
    assert len(s.subs) == 4
    assert subscribe(s, ("192.0.2.2", 1000)) == []  # another address is still served


def test_per_network_limit():
    s = make(allow=["0.0.0.0/0"], max_per_address=2, max_per_network=3)
    for i in range(3):
        assert subscribe(s, (f"192.0.2.{i}", 1000)) == []
    (err,) = subscribe(s, ("192.0.2.9", 1000))
    assert err["class"] == "ERROR"
    assert "per-network lease limit (3) reached for 192.0.2.0/24" in err["message"]
    assert subscribe(s, ("198.51.100.1", 1000)) == []  # another /24


def test_full_table_gives_a_new_address_the_oldest_lease_of_the_greediest():
    clock = Clock()
    s = make(clock, allow=["0.0.0.0/0"], max_subscribers=4, max_per_address=4)
    greedy = [("192.0.2.1", 1000 + i) for i in range(4)]
    for a in greedy:
        clock.t += 1
        assert subscribe(s, a) == []
    assert subscribe(s, ("198.51.100.7", 5)) == []  # served although the table was full
    assert ("198.51.100.7", 5) in s.subs and greedy[0] not in s.subs  # the oldest one went
    assert s.counters["reclaimed"] == 1
    # the greedy host cannot take it back: it still holds more than the newcomer
    (err,) = subscribe(s, greedy[0])
    assert err["class"] == "ERROR" and "subscriber limit (4)" in err["message"]
    assert ("198.51.100.7", 5) in s.subs
    # newcomers take the greedy host's leases until every address holds one, then are refused
    assert subscribe(s, ("203.0.113.1", 5)) == []
    assert subscribe(s, ("203.0.113.2", 5)) == []
    (err,) = subscribe(s, ("203.0.113.3", 5))
    assert err["class"] == "ERROR" and "subscriber limit (4)" in err["message"]
    assert sorted(str(a[0]) for a in s.subs) == ["192.0.2.1", "198.51.100.7", "203.0.113.1", "203.0.113.2"]
    assert s.counters["reclaimed"] == 3
    st = s.status()
    assert st["leases_reclaimed"] == 3 and st["leases_refused"] == 2 and st["denied"] == 0


def test_outside_the_allowed_networks_gets_no_reply_at_all():
    s = make(allow=["192.168.7.0/24"])
    for data in (P.watch_request(), b"garbage", P.encode({"class": "STATUS", "pad": "x" * 300})):
        assert s.handle(data, ("10.0.0.1", 5)) == []
    assert s.counters["denied"] == 3 and s.counters["requests"] == 0
    assert subscribe(s, ("192.168.7.20", 5)) == []
    s2 = make()  # default: loopback only
    assert s2.handle(P.watch_request(), ("192.0.2.1", 5)) == []
    assert len(s2.handle(P.watch_request(), ("127.0.0.1", 5))) == 2


def test_reconfigure_narrowing_allow_ends_leases_outside_it():
    s = make(allow=["0.0.0.0/0"])
    subscribe(s, ("192.0.2.1", 5))
    subscribe(s, ("127.0.0.1", 5))
    s.reconfigure(ServerConfig(port=0, allow=["127.0.0.0/8"]))
    assert set(s.subs) == {("127.0.0.1", 5)}


@pytest.mark.parametrize("key", ["push", "multicast"])
def test_outputs_outside_allow_are_refused_unless_overridden(key):
    out = {"push": [Destination("192.0.2.50", 9000)]} if key == "push" else {
        "multicast": MulticastConfig(group="239.255.71.10")}  # fmt: skip
    with pytest.raises(ConfigError, match="outside server.allow"):
        PoseServer(ServerConfig(port=0, **out)).bind()
    s = PoseServer(ServerConfig(port=0, outputs_outside_allow=True, **out))
    s.bind()
    s.close()
    s = PoseServer(ServerConfig(port=0, allow=["127.0.0.0/8", "192.0.2.0/24", "239.255.71.10"], **out))
    s.bind()
    s.close()


def test_bad_allow_entry_is_a_config_error():
    with pytest.raises(ValueError, match=r"server.allow\[1\]: 'lan' is not an address"):
        ServerConfig(allow=["127.0.0.0/8", "lan"])
    with pytest.raises(ValueError, match="max_per_network"):
        ServerConfig(max_per_address=4, max_per_network=2)


def _can_bind(host: str) -> bool:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as t:
            t.bind((host, 0))
        return True
    except OSError:
        return False


def _handshake(sock, server, server_addr, deadline) -> tuple[bool, dict | None]:
    """VERSION/CHALLENGE then WATCH with the cookie, retried as clients do (replies may be
    rate-limited); (subscribed?, the ERROR reply if one came)."""
    cookie, err = None, None
    sock.settimeout(0.3)
    while time.monotonic() < deadline:
        sock.sendto(P.watch_request(cookie=cookie) if cookie else P.watch_request(), server_addr)
        try:
            m = json.loads(sock.recvfrom(2048)[0])
        except TimeoutError:
            m = {}
        if m.get("class") == "CHALLENGE":
            cookie = m["cookie"]
        elif m.get("class") == "ERROR":
            err = m
            break
        if cookie and sock.getsockname() in server.subs:
            return True, None
    return sock.getsockname() in server.subs, err


@pytest.mark.skipif(not _can_bind("127.0.0.2"), reason="cannot bind 127.0.0.2 on this machine")
def test_twenty_sockets_of_one_host_do_not_lock_out_another_over_real_sockets():
    server = PoseServer(ServerConfig(host="127.0.0.1", port=0), lambda: {"state": "running"})
    host, port = server.bind()
    stop = threading.Event()
    th = ServerThread(server, stop)
    th.start()
    socks = []
    try:
        deadline = time.monotonic() + 60
        results = []
        for _ in range(20):
            c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            c.bind(("127.0.0.1", 0))
            socks.append(c)
            results.append(_handshake(c, server, (host, port), deadline))
        assert sum(ok for ok, _ in results) == 4
        errors = [e for ok, e in results if e is not None]
        assert errors and all("per-address lease limit (4) reached for 127.0.0.1" in e["message"]
                              for e in errors)  # fmt: skip
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other.bind(("127.0.0.2", 0))
        socks.append(other)
        assert _handshake(other, server, (host, port), deadline) == (True, None)
        other.settimeout(10)
        assert server.publish(P.encode({"class": "POSE", "seq": 1})) == 5
        # replies to WATCHes the handshake sent again (its 0.3 s waits run out on a loaded
        # machine) may come first; the POSE follows them
        m = json.loads(other.recvfrom(2048)[0])
        while m.get("class") != "POSE":
            assert m.get("class") in ("VERSION", "CHALLENGE"), m
            m = json.loads(other.recvfrom(2048)[0])
        assert m["seq"] == 1
    finally:
        stop.set()
        th.join(2)
        server.close()
        for c in socks:
            c.close()
