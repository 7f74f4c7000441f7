"""Protocol v1: JSON objects over UDP, one object per datagram (see ``docs/protocol.md``).

Fixed rules (external clients rely on them):

* every datagram is one UTF-8 JSON object of at most :data:`MAX_DATAGRAM` bytes, no trailing NUL;
* every object has a ``class``; absent fields are omitted, never ``null``;
* a client subscribes with a WATCH padded to at least :data:`MIN_WATCH_SIZE` bytes, gets VERSION and
  CHALLENGE (never more bytes than it sent), and repeats the WATCH with the cookie to receive POSE
  objects for a lease of ``lease_s`` seconds.

This module is pure (no sockets): encoding, decoding and validation of requests, the stateless
cookie, and the size-bounded POSE and STATUS encoders. The server and the reference client
(:mod:`mdcad.server.client`) both build on it.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import math
import os
import time
from dataclasses import dataclass
from typing import Any

from mdcad import __version__
from mdcad.errors import ProtocolError

__all__ = [
    "PROTO_MAJOR",
    "PROTO_MINOR",
    "MAX_DATAGRAM",
    "MIN_WATCH_SIZE",
    "DEFAULT_PORT",
    "REQUEST_CLASSES",
    "Request",
    "encode",
    "decode",
    "parse_request",
    "watch_request",
    "version_message",
    "challenge_message",
    "error_message",
    "encode_pose",
    "encode_status",
    "CookieSigner",
]

PROTO_MAJOR = 1
PROTO_MINOR = 2  # 1.1: the head joint and bone rotations in POSE; 1.2: BONES (world) on request
#: Largest datagram either side sends or accepts (bytes): fits one Ethernet frame with headroom.
MAX_DATAGRAM = 1400
#: A WATCH without a valid cookie must be at least this long (bytes) to earn VERSION + CHALLENGE.
MIN_WATCH_SIZE = 256
#: The daemon's default UDP port.
DEFAULT_PORT = 7110
#: Classes a client may send.
REQUEST_CLASSES = ("WATCH", "STATUS")
#: Longest accepted cookie / pad / string field in a request (characters).
_MAX_STR = MAX_DATAGRAM

_SEPARATORS = (",", ":")


def _strip_none(obj: Any) -> Any:
    """Drop ``None`` values from mappings (absent fields are omitted, never null)."""
    if isinstance(obj, dict):
        return {k: _strip_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_strip_none(v) for v in obj]
    return obj


def encode(msg: dict, limit: int = MAX_DATAGRAM) -> bytes:
    """One message -> compact UTF-8 JSON bytes.

    ``None`` values are dropped; non-finite floats are refused (JSON has none). Raises
    :class:`ProtocolError` when the object has no ``class`` or the encoding exceeds ``limit``.
    """
    if not isinstance(msg, dict) or not isinstance(msg.get("class"), str):
        raise ProtocolError("a message must be an object with a string 'class'")
    try:
        data = json.dumps(_strip_none(msg), separators=_SEPARATORS, allow_nan=False).encode()
    except ValueError as exc:
        raise ProtocolError(f"{msg['class']}: cannot encode: {exc}") from exc
    if len(data) > limit:
        raise ProtocolError(f"{msg['class']}: {len(data)} bytes exceed the {limit}-byte limit")
    return data


def _reject_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


def decode(data: bytes) -> dict:
    """One datagram -> the JSON object it carries.

    Raises :class:`ProtocolError` for oversized datagrams, a trailing NUL, invalid UTF-8 or
    JSON, non-standard constants (NaN, Infinity), excessive nesting, numbers too long to
    convert, and anything that is not an object with a string ``class``.
    """
    if len(data) > MAX_DATAGRAM:
        raise ProtocolError(f"datagram of {len(data)} bytes exceeds {MAX_DATAGRAM}")
    if not data:
        raise ProtocolError("empty datagram")
    if data.endswith(b"\x00"):
        raise ProtocolError("trailing NUL")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProtocolError("not UTF-8") from exc
    try:
        obj = json.loads(text, parse_constant=_reject_constant)
    except RecursionError as exc:
        raise ProtocolError("JSON nested too deeply") from exc
    except ValueError as exc:  # JSONDecodeError, int conversion limits, NaN/Infinity
        raise ProtocolError(f"invalid JSON: {str(exc)[:80]}") from exc
    if not isinstance(obj, dict):
        raise ProtocolError("not a JSON object")
    cls = obj.get("class")
    if not isinstance(cls, str):
        raise ProtocolError("missing or non-string 'class'")
    return obj


@dataclass(frozen=True)
class Request:
    """A validated client request. ``size``: the datagram's length in bytes."""

    cls: str
    size: int
    enable: bool = True
    cookie: str | None = None
    bones: str = "local"  # WATCH (1.2): "world" also sends a BONES datagram after each POSE


#: What a WATCH may ask for in ``bones`` (protocol 1.2).
BONE_FRAMES = ("local", "world")


def parse_request(data: bytes) -> Request:
    """Decode and validate one client datagram (WATCH or STATUS); raises :class:`ProtocolError`.

    WATCH: ``enable`` (bool, required), ``cookie`` (str, optional), ``pad`` (str, optional),
    ``bones`` (``"local"`` or ``"world"``, optional, protocol 1.2).
    STATUS: ``cookie`` (str, optional). Unknown fields are ignored (forward compatibility), but
    known fields of the wrong type are errors.
    """
    obj = decode(data)
    cls = obj["class"]
    if cls not in REQUEST_CLASSES:
        raise ProtocolError(f"unknown class {cls[:32]!r}")
    cookie = obj.get("cookie")
    if cookie is not None and (not isinstance(cookie, str) or len(cookie) > _MAX_STR):
        raise ProtocolError(f"{cls}: 'cookie' must be a string")
    if "pad" in obj and not isinstance(obj["pad"], str):
        raise ProtocolError(f"{cls}: 'pad' must be a string")
    if cls == "WATCH":
        enable = obj.get("enable")
        if not isinstance(enable, bool):
            raise ProtocolError("WATCH: 'enable' must be true or false")
        bones = obj.get("bones", "local")
        if bones not in BONE_FRAMES:
            raise ProtocolError("WATCH: 'bones' must be \"local\" or \"world\"")
        return Request("WATCH", len(data), enable, cookie, bones)
    return Request("STATUS", len(data), True, cookie)


def watch_request(cookie: str | None = None, enable: bool = True, pad_to: int = MIN_WATCH_SIZE,
                  bones: str | None = None) -> bytes:  # fmt: skip
    """A client WATCH datagram. Without a cookie it is padded with ``pad`` to ``pad_to`` bytes.
    ``bones``: ``"world"`` asks for a BONES datagram after each POSE (protocol 1.2)."""
    msg: dict[str, Any] = {"class": "WATCH", "enable": enable}
    if bones is not None:
        msg["bones"] = bones
    if cookie is not None:
        msg["cookie"] = cookie
        return encode(msg)
    if not enable:
        return encode(msg)
    base = len(encode({**msg, "pad": ""}))
    msg["pad"] = "x" * max(0, pad_to - base)
    return encode(msg)


def version_message(lease_s: float) -> dict:
    """The VERSION object: protocol major/minor, the daemon's release and the lease length."""
    return {
        "class": "VERSION",
        "proto_major": PROTO_MAJOR,
        "proto_minor": PROTO_MINOR,
        "release": __version__,
        "lease_s": _num(lease_s),
    }


def challenge_message(cookie: str) -> dict:
    return {"class": "CHALLENGE", "cookie": cookie}


def error_message(message: str) -> dict:
    return {"class": "ERROR", "message": message[:200]}


def _num(v: float) -> float | int:
    f = float(v)
    return int(f) if f.is_integer() else round(f, 3)


def _round_tree(obj: Any, nd: int) -> Any:
    """Round every finite float to ``nd`` decimals."""
    if isinstance(obj, float):
        return round(obj, nd) if math.isfinite(obj) else obj
    if isinstance(obj, dict):
        return {k: _round_tree(v, nd) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_round_tree(v, nd) for v in obj]
    return obj


def _finite(obj: Any) -> tuple[Any, bool]:
    """Replace non-finite floats (and ``None`` inside lists) by 0.0; also says whether there were any."""
    if obj is None:
        return 0.0, True
    if isinstance(obj, float):
        return (obj, False) if math.isfinite(obj) else (0.0, True)
    if isinstance(obj, dict):
        out, bad = {}, False
        for k, v in obj.items():
            out[k], b = _finite(v)
            bad |= b
        return out, bad
    if isinstance(obj, (list, tuple)):
        items = [_finite(v) for v in obj]
        return [v for v, _ in items], any(b for _, b in items)
    return obj, False


#: POSE fields every datagram keeps; everything else may be dropped to fit the size limit.
#: (the last 4: if known)
POSE_REQUIRED = ("class", "seq", "t", "frame", "lost", "markers", "joints", "dof", "unseen")


def encode_pose(msg: dict) -> bytes:
    """A POSE object -> datagram of at most :data:`MAX_DATAGRAM` bytes.

    Tries the message as built by ``PoseEstimate.to_message()``; if it is too large, drops the
    optional fields (anything but :data:`POSE_REQUIRED` and ``bones``), then tries all of it
    with positions rounded to 3 then 2 decimals (mm, cm) and, last, the required fields alone.
    A field holding non-finite numbers is omitted; when that is
    ``markers``, ``joints`` or ``dof`` the pose is sent as ``lost``; a ``lost`` POSE never carries them,
    and so is a pose whose numbers are too large to fit even at 2 decimals (nonsense coordinates).
    """
    msg = _strip_none(dict(msg))
    if msg.get("lost") is True:
        for k in ("markers", "joints", "dof", "bones", "unseen"):
            msg.pop(k, None)  # a lost pose carries no positions (the POSE contract)
    for k in list(msg):
        _, bad = _finite(msg[k])
        if bad:  # absent, never null: a pose part with non-finite numbers is not sent
            del msg[k]
    if not all(k in msg for k in ("markers", "joints", "dof")):
        msg["lost"] = True  # no usable pose in this frame
        msg.pop("bones", None)
        msg.pop("unseen", None)
    msg = _round_tree(msg, 6)
    msg["class"] = "POSE"
    msg.setdefault("frame", "world")
    try:
        return encode(msg)
    except ProtocolError:
        pass
    try:  # full precision without the optional fields, the bones (1.1) kept
        return encode({k: v for k, v in msg.items() if k in POSE_REQUIRED or k == "bones"})
    except ProtocolError:
        pass
    for nd in (3, 2):
        trimmed = _round_tree(msg, nd)
        trimmed["t"] = msg["t"]
        try:
            return encode(trimmed)
        except ProtocolError:
            continue
    core = {k: v for k, v in _round_tree(msg, 2).items() if k in POSE_REQUIRED}
    core["t"] = msg["t"]
    try:
        return encode(core)
    except ProtocolError:  # coordinates of absurd magnitude: no usable pose
        return encode({k: core[k] for k in ("class", "seq", "t", "frame")} | {"lost": True})


def encode_status(status: dict, limit: int = MAX_DATAGRAM) -> bytes:
    """A STATUS object -> datagram of at most ``limit`` bytes.

    When the full object is too large, per-camera details are reduced to ``state`` and
    ``fps``, then dropped to a count of cameras per state; then the sensor nodes' details
    (``transport.nodes``) are reduced to ``state`` and ``offset_ms``, then to a count of nodes
    per state (``transport.node_states``); last the tails (``latency_p99_ms``, ``stage_p99_ms``,
    ``group_span_ms``, ``stage_ms``) are left out, one after the other.
    """
    msg = _strip_none({"class": "STATUS", **{k: v for k, v in status.items() if k != "class"}})
    try:
        return encode(msg, limit)
    except ProtocolError:
        pass
    cams = msg.get("cameras") or {}
    msg["cameras"] = {n: {k: c[k] for k in ("state", "fps") if k in c} for n, c in cams.items()}
    try:
        return encode(msg, limit)
    except ProtocolError:
        pass
    counts: dict[str, int] = {}
    for c in cams.values():
        counts[c.get("state", "unknown")] = counts.get(c.get("state", "unknown"), 0) + 1
    msg.pop("cameras", None)
    msg["camera_states"] = counts
    tr = msg.get("transport")
    nodes = tr.get("nodes") if isinstance(tr, dict) else None
    steps = []
    if isinstance(nodes, dict) and nodes:  # four or more sensor nodes
        steps.append(lambda: tr.update(nodes={n: {k: v[k] for k in ("state", "offset_ms") if k in v}
                                              for n, v in nodes.items()}))  # fmt: skip

        def node_counts():
            states: dict[str, int] = {}
            for v in nodes.values():
                states[v.get("state", "unknown")] = states.get(v.get("state", "unknown"), 0) + 1
            tr.pop("nodes", None)
            tr["node_states"] = states

        steps.append(node_counts)
    steps += [lambda k=k: msg.pop(k, None) for k in ("latency_p99_ms", "stage_p99_ms", "group_span_ms", "stage_ms")]
    for step in steps:
        try:
            return encode(msg, limit)
        except ProtocolError:
            step()
    return encode(msg, limit)


class CookieSigner:
    """Stateless cookies: ``HMAC-SHA256(key, address | window)`` truncated to 128 bits, base64url.

    ``window`` = ``floor(time / window_s)``; a cookie is accepted in its own window and the
    next one, so it is valid for between ``window_s`` and ``2 * window_s`` seconds. Checking
    needs no per-client state, so a flood of WATCHes costs no memory. The key is random per
    process (a restarted daemon hands out new cookies; clients redo the handshake).
    """

    def __init__(self, window_s: float = 30.0, key: bytes | None = None, clock=time.time):
        if window_s <= 0:
            raise ValueError("cookie window must be positive")
        self.window_s = float(window_s)
        self._key = key if key is not None else os.urandom(32)
        self._clock = clock

    def _sign(self, addr: tuple, window: int) -> str:
        host, port = str(addr[0]), int(addr[1])
        mac = hmac.new(self._key, f"{host}|{port}|{window}".encode(), hashlib.sha256).digest()
        return base64.urlsafe_b64encode(mac[:16]).rstrip(b"=").decode()

    def _window(self, now: float | None) -> int:
        return int((self._clock() if now is None else now) // self.window_s)

    def issue(self, addr: tuple, now: float | None = None) -> str:
        """The cookie for ``addr`` = (host, port) in the current window."""
        return self._sign(addr, self._window(now))

    def check(self, addr: tuple, cookie: str, now: float | None = None) -> bool:
        """True when ``cookie`` was issued to ``addr`` in this window or the previous one."""
        if not isinstance(cookie, str) or len(cookie) != 22:
            return False
        w = self._window(now)
        return any(hmac.compare_digest(cookie, self._sign(addr, x)) for x in (w, w - 1))
