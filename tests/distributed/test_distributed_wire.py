"""The camera message layout of the distributed transport (mdcad.distributed.wire)."""

import struct
import zlib

import numpy as np
import pytest

from mdcad.distributed import wire as W


def _msg(kind=W.KIND_CLOUD, n=50, w=64, h=48):
    rng = np.random.default_rng(1)
    T = np.eye(4)
    T[:3, 3] = (1.0, -2.0, 1.2)
    m = W.CameraMessage("node-k0", "k0", 7, 12.5, 1.0e9, 1.0e9 + 0.01, 12.4, w, h,
                        (575.8, 575.8, 31.5, 23.5), T, kind=kind)  # fmt: skip
    if kind == W.KIND_CLOUD:
        m.points = rng.normal(size=(n, 3)).astype(np.float32)
    elif kind == W.KIND_DEPTH:
        m.depth_mm = rng.integers(0, 8000, (h, w)).astype(np.uint16)
    else:
        m.note = "no valid depth reading"
    return m


@pytest.mark.parametrize("kind,compress", [(W.KIND_CLOUD, False), (W.KIND_DEPTH, False), (W.KIND_DEPTH, True),
                                           (W.KIND_SKIPPED, False)])  # fmt: skip
def test_round_trip_is_exact(kind, compress):
    m = _msg(kind)
    data = W.encode(m, compress=compress)
    d = W.decode(data)
    assert (d.node, d.camera, d.seq, d.t, d.host_wall, d.sent_wall, d.device_ts) == (
        m.node, m.camera, m.seq, m.t, m.host_wall, m.sent_wall, m.device_ts)
    assert d.intrinsics == m.intrinsics and np.array_equal(d.T_world_camera, m.T_world_camera)
    assert d.kind == kind and d.size == len(data)
    if kind == W.KIND_CLOUD:
        assert d.points.dtype == np.float32 and np.array_equal(d.points, m.points)
        assert len(data) == 12 * len(m.points) + 180 + 2 + 7 + 2 + 2 + 4 + 4  # compact: 12 bytes a point
    elif kind == W.KIND_DEPTH:
        assert np.array_equal(d.depth_mm, m.depth_mm)
    else:
        assert d.note == "no valid depth reading"


def test_every_truncation_and_every_flipped_byte_is_refused():
    data = W.encode(_msg(n=5))
    for k in range(len(data)):
        with pytest.raises(W.WireError):
            W.decode(data[:k])
        bad = bytearray(data)
        bad[k] ^= 0x5A
        with pytest.raises(W.WireError):
            W.decode(bytes(bad))


def _resealed(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def test_a_wrong_layout_version_is_named():
    data = bytearray(W.encode(_msg()))
    data[4] = 2
    with pytest.raises(W.WireError, match=r"layout version 2, this build reads version 1"):
        W.decode(_resealed(bytes(data[:-4])))


def test_checked_fields_even_with_a_valid_checksum():
    body = bytearray(W.encode(_msg(n=3))[:-4])
    nan = bytearray(body)
    nan[16:24] = struct.pack("<d", float("nan"))  # t
    with pytest.raises(W.WireError, match="not finite"):
        W.decode(_resealed(bytes(nan)))
    kind = bytearray(body)
    kind[5] = 9
    with pytest.raises(W.WireError, match="unknown payload kind 9"):
        W.decode(_resealed(bytes(kind)))
    short = bytes(body[:-12])  # one point less than the count says
    with pytest.raises(W.WireError, match="does not match"):
        W.decode(_resealed(short))
    with pytest.raises(W.WireError, match="not a camera message"):
        W.decode(b"\x80\x04\x95pickle")


def test_a_depth_bomb_is_refused_without_inflating_it():
    m = _msg(W.KIND_DEPTH, w=64, h=48)
    data = bytearray(W.encode(m, compress=True)[:-4])
    # replace the payload with 64 MiB of zeros compressed: more than the image can hold
    bomb = zlib.compress(bytes(1 << 26), 9)
    head_len = len(data) - len(zlib.compress(m.depth_mm.tobytes(), 1)) - 4
    body = bytes(data[:head_len]) + struct.pack("<I", len(bomb)) + bomb
    with pytest.raises(W.WireError, match="is not 64x48 uint16"):
        W.decode(_resealed(body))


def test_seeded_random_payloads_only_ever_raise_wire_error():
    rng = np.random.default_rng(22)
    good = W.encode(_msg(n=4))
    refused = 0
    for i in range(3000):
        r = i % 3
        if r == 0:
            data = rng.bytes(int(rng.integers(0, 400)))
        elif r == 1:
            data = bytearray(good)
            for _ in range(int(rng.integers(1, 6))):
                data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
            data = bytes(data)
        else:  # valid checksum, random header fields: the field checks must hold on their own
            body = bytearray(good[:-4])
            for _ in range(int(rng.integers(1, 4))):
                body[int(rng.integers(5, len(body)))] = int(rng.integers(0, 256))
            data = _resealed(bytes(body))
        try:
            W.decode(data)
        except W.WireError:
            refused += 1
    assert refused >= 2000  # the random-header ones may stay valid (a changed coordinate)


def test_the_fuzzer_makes_only_malformed_messages_and_all_are_refused():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
    import fuzz_nodes

    r = fuzz_nodes.fuzz_decoder(2000, seed=7, seconds=300)
    assert r["payloads"] == 2000 and r["refused"] == 2000 and r["crashed"] == 0 and r["accepted"] == 0
    assert set(r["per_kind"]) == set(fuzz_nodes.KINDS)  # every kind drawn, each refused
