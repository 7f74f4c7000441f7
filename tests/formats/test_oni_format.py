"""ONI container and 16zP/16zT codecs in pure Python (no OpenNI2 needed).

The vectorised encoder is checked byte for byte against a plain sequential encoder written here
from the format description, with the frame end either in the correct order or in upstream's
(nibble before the zero run), which is shown to lose pixels.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mdcad.errors import RecordingError
from mdcad.formats import oni
from mdcad.formats.oni import (
    OniWriter,
    decode_16zp,
    decode_16zt,
    encode_16zp,
    encode_16zt,
    read_oni,
    seconds_to_us,
    us_to_seconds,
)


def sequential_16zp(values, upstream_order: bool = False) -> bytes:
    """Reference encoder, one value at a time."""
    out = bytearray(struct.pack("<H", int(values[0])))
    last = int(values[0])
    stage, char, zeros = 0, 0, 0
    for cur in map(int, values[1:]):
        d = last - cur
        if abs(d) <= 6:
            if stage == 0:
                char, stage = (d + 6) << 4, 1
            else:
                char += d + 6
                stage = 0
                if char == 0x66:
                    zeros += 1
                    if zeros == 15:
                        out.append(0xEF)
                        zeros = 0
                else:
                    if zeros:
                        out.append(0xE0 + zeros)
                        zeros = 0
                    out.append(char)
        else:
            if zeros:
                out.append(0xE0 + zeros)
                zeros = 0
            if stage == 0:
                out.append(0xFF)
            else:
                out.append(char + 0x0F)
                stage = 0
            if abs(d) <= 63:
                out.append(d + 192)
            else:
                out += bytes([cur >> 8, cur & 0xFF])
        last = cur
    tail = []
    if zeros:
        tail.append(0xE0 + zeros)
    if stage:
        tail.append(char + 0x0D)
    out += bytes(tail[::-1] if upstream_order else tail)
    return bytes(out)


EDGE_CASES = {
    "ends_in_zero_run": [1000] + [1000] * 40,
    "zero_run_then_pending_nibble": [1000] * 33 + [1002],
    "zero_run_then_pending_nibble_long": [500] + [500] * 60 + [497],
    "odd_count_pending": [10, 11, 12, 13, 14],
    "large_jumps": [0, 9000, 0, 32767, 1, 100, 40, 7000, 7000, 7001],
    "jump_after_pending": [100, 101, 5000, 5001, 5001],
    "medium_diffs": [1000, 1063, 1000, 937, 944, 950],
    "all_zero": [0] * 64,
    "single": [1234],
    "two": [1234, 1240],
    "fifteen_zero_pairs_exact": [7] * 31,
    "sixteen_zero_pairs": [7] * 33 + [9, 9],
}


@pytest.mark.parametrize("name", sorted(EDGE_CASES))
def test_16zp_edge_cases_round_trip_and_match_reference(name):
    x = np.array(EDGE_CASES[name], dtype=np.uint16)
    enc = encode_16zp(x)
    assert enc == sequential_16zp(x)
    np.testing.assert_array_equal(decode_16zp(enc, x.size), x)


def test_upstream_frame_end_order_loses_pixels_and_ours_does_not():
    x = np.array([1000] * 33 + [1002], dtype=np.uint16)  # 16 zero pairs, then a lone nibble
    wrong = sequential_16zp(x, upstream_order=True)
    right = sequential_16zp(x)
    assert wrong != right and sorted(wrong) == sorted(right)
    bad = decode_16zp(wrong)
    assert bad.size == x.size and not np.array_equal(bad, x)
    np.testing.assert_array_equal(decode_16zp(right, x.size), x)


walks = st.lists(
    st.one_of(
        st.integers(-6, 6),  # nibbles
        st.just(0),  # zero runs
        st.integers(-63, 63),  # one-byte differences
        st.integers(-3000, 3000),  # absolute values
    ),
    min_size=1,
    max_size=300,
)


@settings(max_examples=200, deadline=None)
@given(start=st.integers(0, 32767), steps=walks, zero_tail=st.integers(0, 40))
def test_16zp_matches_sequential_reference(start, steps, zero_tail):
    x = np.clip(start + np.cumsum([0] + steps), 0, 32767)
    x = np.r_[x, np.full(zero_tail, x[-1])].astype(np.uint16)
    enc = encode_16zp(x)
    assert enc == sequential_16zp(x)
    np.testing.assert_array_equal(decode_16zp(enc, x.size), x)


@settings(max_examples=100, deadline=None)
@given(values=st.lists(st.integers(0, 65535), min_size=1, max_size=400), tail=st.integers(0, 35))
def test_16zt_round_trip(values, tail):
    x = np.array(values + [values[-1]] * tail, dtype=np.uint16)
    np.testing.assert_array_equal(decode_16zt(encode_16zt(x), x.size), x)


def test_16zp_refuses_values_it_cannot_write():
    with pytest.raises(ValueError, match="32768"):
        encode_16zp(np.array([0, 40000], dtype=np.uint16))


def test_decoder_reports_corrupt_streams():
    with pytest.raises(ValueError, match="ends inside"):
        decode_16zp(b"\x00\x00\xff")
    with pytest.raises(ValueError, match="expected 5"):
        decode_16zp(encode_16zp(np.arange(4, dtype=np.uint16)), 5)
    with pytest.raises(ValueError, match="outside the table"):
        decode_16zt(struct.pack("<HHH", 1, 7, 3))


@settings(max_examples=300, deadline=None)
@given(us=st.integers(0, 10**13))
def test_time_mapping_is_exact_for_microsecond_times(us):
    t = us_to_seconds(us)
    assert seconds_to_us(t) == us
    assert us_to_seconds(seconds_to_us(float(repr(t)))) == t


def test_time_mapping_refuses_negative_times():
    with pytest.raises(ValueError, match=">= 0"):
        seconds_to_us(-0.001)


# ----------------------------------------------------------------------------- real file
def test_rerecorded_container(shared_data):
    f = read_oni(shared_data / "oni" / "rerecorded.oni")
    node = f.check_playable()
    assert (node.codec, node.width, node.height, node.fps) == ("16zT", 320, 240, 30)
    assert len(node.frames) == node.n_frames == 20
    assert [r.ts_us for r in node.frames] == [33333 * k for k in range(20)]
    assert [r.frame_no for r in node.frames] == list(range(1, 21))
    assert node.properties["xnDeviceMaxDepth"] == 10000 and node.properties["oniPixelFormat"] == 100
    ts, depth = f.read_depth(node, 0)
    assert depth.shape == (240, 320) and depth.dtype == np.uint16
    # sum of frame 0 as OpenNI2's player delivers it (test_oni_playback checks it pixel by pixel)
    assert int(depth.astype(np.int64).sum()) == 116850880


def test_our_16zt_encoder_is_upstreams_except_the_frame_end(shared_data):
    f = read_oni(shared_data / "oni" / "rerecorded.oni")
    node = f.depth_node()
    for i in (0, 7, 19):
        payload = f.read_payload(node.frames[i])
        _ts, depth = f.read_depth(node, i)
        ours = encode_16zt(depth.ravel())
        assert len(ours) == len(payload)
        # upstream ends "<nibble>D E<n>", we end "E<n> <nibble>D"
        assert ours[:-2] == payload[:-2] and ours[-2:] == payload[-2:][::-1]
        assert payload[-1] & 0xF0 == 0xE0 and ours[-1] & 0x0F == 0x0D


def test_dummy_oni_is_refused_with_the_missing_property(shared_data):
    f = read_oni(shared_data / "oni" / "dummy.oni")
    assert len(f.depth_node().frames) == 30
    with pytest.raises(RecordingError, match=r"dummy\.oni: no frames: missing xnCropping"):
        f.check_playable()


# ----------------------------------------------------------------------------- writer + bad files
def write_small(path, frames=3, w=9, h=7, **kw):
    rng = np.random.default_rng(3)
    depths = [rng.integers(0, 5000, (h, w)).astype(np.uint16) for _ in range(frames)]
    with OniWriter(path, w, h, 30, **kw) as wr:
        for k, d in enumerate(depths):
            wr.add_frame(d, 500 + 33333 * k)
    return depths


@pytest.mark.parametrize("codec", ["16zT", "16zP", "NONE"])
def test_writer_round_trip_through_parser(tmp_path, codec):
    p = tmp_path / "a.oni"
    depths = write_small(p, codec=codec, zpd=120, zpps=0.1042)
    f = read_oni(p)
    node = f.check_playable()
    assert node.codec == codec and node.n_frames == 3 and (node.min_ts, node.max_ts) == (500, 500 + 66666)
    assert node.seek_table_pos > 0 and node.removed and f.trailing_bytes == 0
    assert node.properties["xnCropping"] == struct.pack("<iHHHH", 0, 0, 0, 0, 0)
    assert node.focal_length_px() == pytest.approx(120 / (2 * 0.1042) * 9 / 640)
    for i, d in enumerate(depths):
        ts, got = f.read_depth(node, i)
        assert ts == 500 + 33333 * i
        np.testing.assert_array_equal(got, d)
    # the seek table: entry 0 zeros, then (ts, 0, position of the NEW_DATA record) per frame
    raw = p.read_bytes()
    hdr = struct.unpack_from("<IIIIIQ", raw, node.seek_table_pos)
    assert hdr[1] == oni.REC_SEEK_TABLE and hdr[4] == 20 * 4
    entries = [struct.unpack_from("<QIQ", raw, node.seek_table_pos + 28 + 20 * k) for k in range(4)]
    assert entries[0] == (0, 0, 0)
    assert [(e[0], e[2]) for e in entries[1:]] == [(r.ts_us, r.offset) for r in node.frames]


def test_writer_refuses_bad_frames(tmp_path):
    with OniWriter(tmp_path / "b.oni", 4, 3) as w:
        with pytest.raises(ValueError, match="shape"):
            w.add_frame(np.zeros((4, 4), np.uint16), 0)
        with pytest.raises(ValueError, match="uint16"):
            w.add_frame(np.zeros((3, 4), np.float32), 0)
        w.add_frame(np.ones((3, 4), np.uint16), 100)
        with pytest.raises(ValueError, match="not decrease"):
            w.add_frame(np.ones((3, 4), np.uint16), 99)


def test_bad_files_get_clear_errors(tmp_path):
    good = tmp_path / "good.oni"
    write_small(good)
    raw = good.read_bytes()
    cases = {
        "empty.oni": (b"", "bad magic"),
        "magic.oni": (b"RIFF" + raw[4:], "not an ONI file"),
        "header.oni": (raw[:10], "truncated: file header"),
        "cut.oni": (raw[: len(raw) // 2], "truncated"),
        "noend.oni": (raw[:-28], "no END record"),
        "recmagic.oni": (raw[:24] + b"XXXX" + raw[28:], "bad record magic"),
    }
    for name, (data, msg) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(RecordingError, match=msg) as ei:
            read_oni(p)
        assert name in str(ei.value)
    with pytest.raises(RecordingError, match="cannot open"):
        read_oni(tmp_path / "missing.oni")


def test_missing_properties_are_named(tmp_path):
    good = tmp_path / "good.oni"
    write_small(good)
    f = read_oni(good)
    node = f.depth_node()
    del node.properties["xnCropping"], node.properties["xnMapOutputMode"]
    with pytest.raises(RecordingError, match="no frames: missing xnMapOutputMode, xnCropping"):
        f.check_playable()


def test_corrupt_frame_payload_names_the_frame(tmp_path):
    p = tmp_path / "c.oni"
    write_small(p, codec="16zP")
    f = read_oni(p)
    rec = f.depth_node().frames[1]
    raw = bytearray(p.read_bytes())
    start, end = rec.payload_offset + 2, rec.payload_offset + rec.payload_size
    raw[start:end] = b"\xef" * (end - start)  # zero runs of 30 values each: far too many pixels
    p.write_bytes(bytes(raw))
    f = read_oni(p)
    with pytest.raises(RecordingError, match="frame 2 .*expected 63"):
        f.read_depth(f.depth_node(), 1)
