"""PCD reader and LZF decompression; the real five_people.pcd frame segments into five people."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest

from mdcad.errors import RecordingError
from mdcad.fusion.pcd import lzf_decompress, organized_xyz, read_pcd
from mdcad.fusion.segmentation import (
    crop,
    describe_clusters,
    euclidean_clusters,
    fit_floor_plane,
    floor_frame,
)
from mdcad.geometry import transform_points


def lzf_compress(data: bytes) -> bytes:
    """A small greedy LZF encoder (test helper): back references of length 3..264 within 8192
    bytes, found by brute force over a hash of the next 3 bytes; literals otherwise."""
    out = bytearray()
    lit = bytearray()
    last: dict[bytes, int] = {}
    i, n = 0, len(data)

    def flush():
        for k in range(0, len(lit), 32):
            chunk = lit[k : k + 32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
        lit.clear()

    while i < n:
        key = data[i : i + 3]
        j = last.get(key) if len(key) == 3 else None
        if len(key) == 3:
            last[key] = i
        if j is not None and 0 < i - j <= 8192:
            length = 0
            while i + length < n and length < 264 and data[j + length] == data[i + length]:
                length += 1  # may run into the bytes being written: an overlapping copy
            if length >= 3:
                flush()
                off = i - j - 1
                ln = length - 2
                if ln < 7:
                    out.append((ln << 5) | (off >> 8))
                else:
                    out.append((7 << 5) | (off >> 8))
                    out.append(ln - 7)
                out.append(off & 0xFF)
                i += length
                continue
        lit.append(data[i])
        i += 1
    flush()
    return bytes(out)


# ----------------------------------------------------------------------------- LZF
def test_lzf_hand_made_tokens():
    assert lzf_decompress(b"\x02abc", 3) == b"abc"
    # literal "ab", then a back reference of length 4 at distance 2 (overlapping): "ababab"
    assert lzf_decompress(b"\x01ab\x40\x01", 6) == b"ababab"
    # literal "a", then a long reference (7 + 11 + 2 = 20) at distance 1: 21 x "a"
    assert lzf_decompress(b"\x00a\xe0\x0b\x00", 21) == b"a" * 21
    # a reference 300 bytes back: (300 - 1) = 0x12b -> ctrl low bits 1, next byte 0x2b
    src = bytes(range(256)) + bytes(range(44))
    stream = b"".join(bytes([31]) + src[k : k + 32] for k in range(0, 288, 32))
    stream += bytes([11]) + src[288:300] + bytes([(1 << 5) | 0x01, 0x2B])
    assert lzf_decompress(stream, 303) == src + src[:3]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lzf_round_trip(seed):
    rng = np.random.default_rng(seed)
    parts = [rng.integers(0, 256, 300, dtype=np.uint8).tobytes(), b"\x00" * 1000,
             np.repeat(rng.integers(0, 4, 400, dtype=np.uint8), 3).tobytes(), b"abcabcabd" * 50]  # fmt: skip
    data = b"".join(parts[i] for i in rng.permutation(len(parts)))
    comp = lzf_compress(data)
    assert len(comp) < len(data)  # it really used back references
    assert lzf_decompress(comp, len(data)) == data


def test_lzf_corrupt_streams():
    with pytest.raises(ValueError, match="before the start"):
        lzf_decompress(b"\x00a\x40\x05", 5)
    with pytest.raises(ValueError, match="past the end"):
        lzf_decompress(b"\x05ab", 6)
    with pytest.raises(ValueError, match="header says"):
        lzf_decompress(b"\x02abc", 4)
    with pytest.raises(ValueError, match="larger"):
        lzf_decompress(b"\x02abc", 2)
    with pytest.raises(ValueError, match="truncated"):
        lzf_decompress(b"\x00a\x40", 5)


# ----------------------------------------------------------------------------- PCD files
def _header(fields, sizes, types, width, height, data):
    return ("# .PCD v0.7\nVERSION 0.7\nFIELDS " + " ".join(fields) + "\nSIZE " + " ".join(map(str, sizes))
            + "\nTYPE " + " ".join(types) + "\nCOUNT " + " ".join("1" * len(fields)) + f"\nWIDTH {width}"
            f"\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {width * height}"
            f"\nDATA {data}\n").encode()  # fmt: skip


@pytest.fixture()
def cloud():
    rng = np.random.default_rng(4)
    xyz = rng.normal(0, 2, (6, 3)).astype(np.float32)
    xyz[2] = np.nan
    label = np.arange(6, dtype=np.uint16) * 1000
    return xyz, label


def test_read_pcd_ascii_binary_compressed_agree(tmp_path, cloud):
    xyz, label = cloud
    head = ("x", "y", "z", "label"), (4, 4, 4, 2), ("F", "F", "F", "U")
    files = {}
    pairs = zip(xyz, label, strict=True)
    rows = "\n".join(" ".join([*(repr(float(v)) for v in p), str(int(lab))]) for p, lab in pairs)
    files["ascii"] = _header(*head, 3, 2, "ascii") + rows.encode() + b"\n"
    rec = np.zeros(6, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("label", "<u2")])
    rec["x"], rec["y"], rec["z"], rec["label"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], label
    files["binary"] = _header(*head, 3, 2, "binary") + rec.tobytes()
    planar = b"".join(np.ascontiguousarray(a).tobytes() for a in (xyz[:, 0], xyz[:, 1], xyz[:, 2], label))
    comp = lzf_compress(planar)
    files["binary_compressed"] = _header(*head, 3, 2, "binary_compressed") + struct.pack(
        "<II", len(comp), len(planar)) + comp  # fmt: skip
    for mode, raw in files.items():
        path = tmp_path / f"{mode}.pcd"
        path.write_bytes(raw)
        pcd = read_pcd(path)
        assert (pcd.width, pcd.height, pcd.points) == (3, 2, 6), mode
        np.testing.assert_array_equal(pcd.xyz(), xyz, err_msg=mode)
        np.testing.assert_array_equal(pcd.fields["label"], label, err_msg=mode)
        assert organized_xyz(pcd).shape == (2, 3, 3)


def test_read_pcd_errors(tmp_path, cloud):
    head = ("x", "y", "z"), (4, 4, 4), ("F", "F", "F")
    cases = {
        "no_data.pcd": _header(*head, 3, 2, "binary").replace(b"DATA binary\n", b""),
        "short.pcd": _header(*head, 3, 2, "binary") + b"\x00" * 10,
        "lzf.pcd": _header(*head, 3, 2, "binary_compressed") + struct.pack("<II", 4, 72) + b"\x00a\x40\x05",
        "size.pcd": _header(*head, 3, 2, "binary_compressed") + struct.pack("<II", 4, 99) + b"\x02abc",
        "mode.pcd": _header(*head, 3, 2, "binary_zstd"),
        "type.pcd": _header(("x",), (3,), ("F",), 3, 2, "binary"),
    }
    problems = {"no_data.pcd": "no DATA", "short.pcd": "truncated", "lzf.pcd": "corrupt LZF",
                "size.pcd": "uncompressed size", "mode.pcd": "not supported",
                "type.pcd": "unsupported TYPE"}  # fmt: skip
    for name, raw in cases.items():
        (tmp_path / name).write_bytes(raw)
        with pytest.raises(RecordingError, match=problems[name]) as e:
            read_pcd(tmp_path / name)
        assert name in str(e.value)
    with pytest.raises(RecordingError, match="cannot read"):
        read_pcd(tmp_path / "absent.pcd")


# ----------------------------------------------------------------------------- the real frame
@pytest.fixture(scope="module")
def five_people(shared_data):
    path = shared_data / "kinect" / "five_people.pcd"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    t0 = time.perf_counter()
    pcd = read_pcd(path)
    return pcd, time.perf_counter() - t0


def test_five_people_decodes(five_people):
    pcd, seconds = five_people
    assert seconds < 5.0
    xyz = organized_xyz(pcd)
    assert xyz.shape == (480, 640, 3) and pcd.header["DATA"] == ["binary_compressed"]
    valid = np.isfinite(xyz[..., 2])
    assert 0.6 < valid.mean() < 0.9
    z = xyz[..., 2][valid]
    assert 1.7 < z.min() < 1.9 and 9.6 < z.max() < 9.9
    # An organised Kinect cloud: every point projects back onto its own pixel with f = 525.
    v, u = np.nonzero(valid)
    p = xyz[v, u]
    np.testing.assert_allclose(525 * p[:, 0] / p[:, 2] + 319.5, u, atol=1e-3)
    np.testing.assert_allclose(525 * p[:, 1] / p[:, 2] + 239.5, v, atol=1e-3)


def test_five_people_yields_five_person_clusters(five_people):
    pcd, _ = five_people
    xyz = organized_xyz(pcd)[::4, ::4].reshape(-1, 3)  # the default downsampling: factor 16
    pts = xyz[np.isfinite(xyz[:, 2])]
    normal, offset = fit_floor_plane(pts, rng=np.random.default_rng(0))
    assert normal[1] < -0.95  # the floor's up is roughly the camera's -y
    assert 0.9 < offset < 1.5  # the camera is about a metre above the floor
    world = transform_points(floor_frame(normal, offset), pts)  # z up, floor at z = 0
    floor = np.abs(world[:, 2]) < 0.05
    assert floor.sum() > 300
    world = world[crop(world, 0.05)]
    labels, count = euclidean_clusters(world, 0.03, 1)
    clusters = describe_clusters(world, labels, count, min_points=100, min_height=1.4, max_height=2.1,
                                 max_width=1.0, max_bottom=0.7)  # fmt: skip
    people = [c for c in clusters if c.person]
    assert len(people) == 5
    # Five separate people side by side in front of the camera, 1.8-3 m away, 1.5-2 m tall.
    xs = sorted(float(c.centroid[1]) for c in people)
    assert np.all(np.diff(xs) > 0.2)
    for c in people:
        assert 1.5 < c.hi[2] < 2.0 and 1.5 < c.centroid[0] < 3.2
    # A coarser cluster cell merges the two pairs of people who walk closest together.
    labels, count = euclidean_clusters(world, 0.05, 1)
    merged = describe_clusters(world, labels, count, min_points=100, min_height=1.4, max_height=2.1,
                               max_width=1.2, max_bottom=0.7)  # fmt: skip
    assert sum(c.person for c in merged) == 3
