"""Protocol v1: encoding rules, the JSON Schema, cookies, size limits."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from protocol_check import SCHEMA, VALIDATOR, validate

from mdcad.errors import ProtocolError
from mdcad.model.kinematics import JOINTS, MARKERS
from mdcad.server import protocol as P
from mdcad.tracker.pose import PoseEstimate


def test_schema_is_valid_draft_2020_12():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    assert set(SCHEMA["$defs"]) >= {"WATCH", "STATUS", "VERSION", "CHALLENGE", "POSE", "ERROR"}


def test_every_class_validates_and_wrong_ones_do_not():
    msgs = [
        P.watch_request(),
        P.watch_request(cookie="abc"),
        P.watch_request(enable=False),
        P.encode({"class": "STATUS"}),
        P.encode(P.version_message(10.0)),
        P.encode(P.challenge_message("x" * 22)),
        P.encode(P.error_message("bad")),
    ]
    classes = [validate(m)["class"] for m in msgs]
    assert classes == ["WATCH", "WATCH", "WATCH", "STATUS", "VERSION", "CHALLENGE", "ERROR"]
    for bad in [
        {"class": "POSE", "seq": 1},
        {"class": "VERSION", "proto_major": 2, "proto_minor": 0},
        {"class": "WATCH"},
        {"class": "NOPE"},
        {"class": "ERROR"},
    ]:
        with pytest.raises(jsonschema.ValidationError):
            VALIDATOR.validate(bad)


def test_watch_padding_reaches_the_minimum():
    w = P.watch_request()
    assert len(w) == P.MIN_WATCH_SIZE
    assert json.loads(w)["pad"]
    assert len(P.watch_request(pad_to=400)) == 400


def _pose(scale: float, seq=7, t=12.5, lost=False, n=22) -> PoseEstimate:
    rng = np.random.default_rng(0)
    return PoseEstimate(
        seq, t, lost, rng.uniform(-scale, scale, n), rng.uniform(-scale, scale, (14, 3)), 0.8123456, 1234
    )


def test_pose_round_trip_fields_and_units():
    p = _pose(3.0)
    msg = validate(P.encode_pose(p.to_message()))
    assert msg["frame"] == "world" and msg["seq"] == 7 and msg["t"] == 12.5 and msg["lost"] is False
    assert list(msg["markers"]) == list(MARKERS)
    assert set(msg["joints"]) == set(JOINTS) | {"head"}  # head: protocol 1.1
    np.testing.assert_allclose(msg["dof"], p.dof, atol=1e-5)
    np.testing.assert_allclose(msg["joints"]["rwrist"], p.joints[JOINTS.index("rwrist")], atol=1e-4)
    assert msg["markers"]["RW"] == msg["joints"]["rwrist"]


@pytest.mark.parametrize("scale", [1.0, 1e3, 1e6, 1e12])
def test_worst_case_pose_fits_the_datagram(scale):
    p = _pose(scale, seq=2**53, t=1.7e9 + 0.123456)
    p.extra = {"body": "x" * 300, "note": list(range(50))}
    data = P.encode_pose(p.to_message())
    msg = validate(data)
    assert len(data) <= P.MAX_DATAGRAM
    assert msg["t"] == pytest.approx(1.7e9 + 0.123456, abs=1e-6)
    # precision is only traded when needed: 0.1 mm at room scale
    if scale == 1.0:
        np.testing.assert_allclose(msg["dof"], p.dof, atol=1e-5)
    elif scale >= 1e12:  # nonsense coordinates cannot fit: sent as a lost frame without a pose
        assert msg["lost"] is True and "joints" not in msg
    else:
        np.testing.assert_allclose(msg["joints"]["pelvis"], p.joints[0], rtol=1e-6, atol=0.01)


def test_pose_with_non_finite_numbers_is_lost_without_null():
    p = _pose(1.0)
    p.joints[3, 1] = np.nan
    msg = validate(P.encode_pose(p.to_message()))
    assert msg["lost"] is True and "joints" not in msg
    msg = validate(P.encode_pose({**_pose(1.0).to_message(), "score": float("inf")}))
    assert "score" not in msg and msg["lost"] is False
    msg = validate(P.encode_pose({**_pose(1.0).to_message(), "extra": [1, None]}))
    assert "extra" not in msg and msg["lost"] is False  # null never goes on the wire


def test_encode_rules():
    with pytest.raises(ProtocolError):
        P.encode({"no": "class"})
    with pytest.raises(ProtocolError):
        P.encode({"class": "ERROR", "message": "x" * 2000})
    with pytest.raises(ProtocolError):
        P.encode({"class": "ERROR", "message": float("nan")})
    assert P.encode({"class": "ERROR", "message": "m", "absent": None}) == b'{"class":"ERROR","message":"m"}'


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\x00",
        b'{"class":"WATCH","enable":true}\x00',
        b"\xff\xfe",
        b"not json",
        b"[1,2]",
        b"{}",
        b'{"class":5}',
        b'{"class":"WATCH","enable":NaN}',
        b"[" * 1300 + b"]" * 10,
        b'{"class":"x"' + b" " * 1400 + b"}",
        b'{"class":"WATCH","enable":' + b"9" * 1300 + b"}",
    ],
)
def test_decode_refuses_malformed(data):
    with pytest.raises(ProtocolError):
        P.parse_request(data)


@pytest.mark.parametrize(
    "obj,problem",
    [
        ({"class": "WATCH"}, "enable"),
        ({"class": "WATCH", "enable": 1}, "enable"),
        ({"class": "WATCH", "enable": True, "cookie": 5}, "cookie"),
        ({"class": "PING"}, "unknown class"),
        ({"class": "WATCH", "enable": True, "pad": []}, "pad"),
    ],
)
def test_request_validation(obj, problem):
    with pytest.raises(ProtocolError, match=problem):
        P.parse_request(json.dumps(obj).encode())


def test_cookie_is_bound_to_address_and_window():
    s = P.CookieSigner(window_s=30, key=b"k" * 32)
    a, b = ("10.0.0.1", 5000), ("10.0.0.1", 5001)
    c = s.issue(a, now=1000.0)
    assert s.check(a, c, now=1000.0)
    assert s.check(a, c, now=1000.0 + 30)  # next window: still accepted
    assert not s.check(a, c, now=1000.0 + 61)  # two windows later: expired
    assert not s.check(b, c, now=1000.0)
    assert not s.check(a, c[:-1] + ("A" if c[-1] != "A" else "B"), now=1000.0)
    assert not P.CookieSigner(30, key=b"j" * 32).check(a, c, now=1000.0)  # another process's key
    assert not s.check(a, "short", now=1000.0)


def test_status_encoder_trims_to_limit():
    cams = {
        f"camera{i:02d}": {
            "state": "online",
            "fps": 30.0,
            "frames": 10**9,
            "errors": 0,
            "reconnects": 1,
            "rejected": 2,
            "dropped": 3,
            "last_error": "x" * 100,
        }
        for i in range(30)
    }
    status = {
        "proto_major": 1,
        "state": "running",
        "uptime_s": 1.0,
        "fps": 30.0,
        "subscribers": 1,
        "cameras": cams,
    }
    data = P.encode_status(status)
    msg = validate(data)
    assert msg["class"] == "STATUS"
    assert "cameras" in msg or msg["camera_states"] == {"online": 30}
    small = P.encode_status({k: v for k, v in status.items() if k != "cameras"}, limit=200)
    assert len(small) <= 200
    with pytest.raises(ProtocolError):
        P.encode_status(status, limit=20)


def test_a_lost_pose_never_carries_positions():
    msg = validate(P.encode_pose(_pose(1.0, lost=True).to_message()))
    assert msg["lost"] is True and not {"markers", "joints", "dof"} & set(msg) and msg["score"] == 0.8123
    with pytest.raises(jsonschema.ValidationError):  # the schema refuses one that does
        VALIDATOR.validate(_pose(1.0, lost=True).to_message(lost_positions=True))
    sent = P.decode(P.encode_pose(_pose(1.0, lost=True).to_message()))
    VALIDATOR.validate({**sent, "reason": "confirming"})


def test_status_of_many_sensor_nodes_fits_a_datagram():
    """A fusion node's STATUS with four or more sensor nodes (and every tail) was over 1400 bytes
    even with the cameras reduced to counts, and a verified STATUS then got no reply at all."""
    lat = {"fuse": 45.02, "track": 64.64, "publish": 63.81, "p50": 62.93, "p99": 110.57}
    nodes = {f"node-k{i}": {"state": "online", "offset_ms": 0.07, "rtt_ms": 0.53, "joins": 1, "cameras": [f"k{i}"]}
             for i in range(8)}  # fmt: skip
    nodes["node-k7"] = {"state": "offline", "reason": "node node-k7 is not connected (no liveliness token)",
                        "joins": 2, "cameras": ["k7"]}  # fmt: skip
    status = {
        "proto_major": 1, "release": "0.1.0", "state": "degraded", "uptime_s": 13.3, "fps": 29.76,
        "latency_ms": lat, "stage_ms": {"fuse": 25.1, "track": 20.2, "finish": 3.1, "publish": 0.35},
        "latency_p99_ms": {"fuse": 77.3, "track": 101.2, "publish": 110.57},
        "stage_p99_ms": {"fuse": 40.1, "track": 31.2, "finish": 20.3, "publish": 2.43},
        "group_span_ms": {"mean": 26.67, "p99": 30.1},
        "drops": {"capture": 131, "fuse": 175, "track": 0, "publish": 0, "stale": 0},
        "stage_errors": {"fuse": 0, "track": 0, "publish": 0}, "published": 4242,
        "work": {"particles": 2000, "layers": 2, "points": 2500, "level": 0, "levels": 13, "budget_ms": 33.3,
                 "reason": "ceiling", "reduced": 0, "unconfirmed": 3, "busy_lost": 42, "low_score": 17},
        "seq": 214, "lost": False,
        "cameras": {f"k{i}": {"state": "online", "node": f"node-k{i}", "fps": 30.0, "frames": 600} for i in range(8)},
        "transport": {"nodes": nodes, "clock": "ntp", "limit_ms": 16.67, "garbage": 0},
        "likelihood": {"backend": "opencl", "device": "pthread-haswell-AMD EPYC (Portable Computing Language)"},
        "subscribers": 1, "sent": 4242, "send_errors": 0, "leases_refused": 0, "leases_reclaimed": 0, "denied": 0,
    }  # fmt: skip
    four = {**status, "transport": {**status["transport"], "nodes": dict(list(nodes.items())[:4])}}
    msg = validate(P.encode_status(four))
    assert msg["latency_ms"] == lat and msg["camera_states"] == {"online": 8}
    assert set(msg["transport"]["nodes"]) == {f"node-k{i}" for i in range(4)}
    assert all(n["state"] == "online" and n["offset_ms"] == 0.07 for n in msg["transport"]["nodes"].values())
    data = P.encode_status(status)
    msg = validate(data)
    assert len(data) <= P.MAX_DATAGRAM
    assert msg["latency_ms"] == lat and msg["state"] == "degraded" and msg["fps"] == 29.76
    tr = msg["transport"]
    assert tr.get("node_states") == {"online": 7, "offline": 1} or tr["nodes"]["node-k7"]["state"] == "offline"
    assert tr["clock"] == "ntp" and tr["garbage"] == 0
    assert status["transport"]["nodes"]["node-k0"]["rtt_ms"] == 0.53  # the caller's object is left as it was
