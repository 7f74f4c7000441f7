"""ONI files through OpenNI2's own player (OniFile driver): the ``oni`` source, mdcad's writer read
back pixel-exact, bad files refused in bounded time, and the offline reader's two decoders agreeing.

Every OpenNI2 run is a subprocess with a timeout (see ``run_openni`` in test_openni2.py).
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from test_openni2 import needs_openni, run_openni

from mdcad.formats.oni import OniWriter, read_oni
from mdcad.formats.v1 import RecordingWriter
from mdcad.geometry import Camera

pytestmark = [pytest.mark.openni, needs_openni]


def digest(a: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(a, dtype="<u2").tobytes()).hexdigest()


PLAY = """
from mdcad.sensors.oni import LockstepPlayer
import hashlib
def play(path):
    out = []
    for ts, idx, a in LockstepPlayer(path):
        out.append([ts, idx, hashlib.sha1(np.ascontiguousarray(a, dtype="<u2").tobytes()).hexdigest(),
                    list(a.shape)])
    return out
"""


def test_rerecorded_lockstep_and_realtime(shared_data, tmp_path):
    path = shared_data / "oni" / "rerecorded.oni"
    out = run_openni(
        PLAY
        + f"""
from mdcad.sensors.base import create
from mdcad.errors import SourceError
res = {{"lockstep_player": play({str(path)!r})}}
s = create("oni", "k0", path={str(path)!r}, mode="lockstep", lib_dir=DRIVERS)
s.open()
frames = []
while True:
    f = s.read(1.0)
    if f is None:
        break
    frames.append(f)
res["lockstep"] = [[f.seq, f.t, f.device_ts, f.host_ts, float(f.depth_m.max())] for f in frames]
res["eof"] = s.eof
res["online_after_eof"] = s.online
s.open()  # plays again after the end
res["reopen_first_seq"] = s.read(1.0).seq
s.close()
rt = create("oni", "k0", path={str(path)!r}, mode="realtime", lib_dir=DRIVERS)
rt.open()
got, err = [], None
t0 = time.monotonic()
try:
    while time.monotonic() - t0 < 10:
        f = rt.read(0.5)
        if f is not None:
            got.append([f.seq, f.t, f.host_ts, f.device_ts])
except SourceError as exc:
    err = str(exc)
res["realtime"] = got
res["realtime_err"] = err
res["realtime_online"] = rt.online
res["realtime_dropped"] = rt.stats.dropped
rt.close()
emit(res)
""",
        tmp_path,
    )
    f = read_oni(path)
    node = f.depth_node()
    ours = [(ts, digest(d)) for ts, d in f.iter_depth(node)]
    played = out["lockstep_player"]
    assert len(played) == 20
    # OpenNI2's player and mdcad's decoder deliver the same pixels and stamps
    assert [(p[0], p[2]) for p in played] == ours
    assert [p[1] for p in played] == list(range(1, 21)) and played[0][3] == [240, 320]
    ls = out["lockstep"]
    assert len(ls) == 20 and out["eof"] is True and out["online_after_eof"] is False
    assert [r[0] for r in ls] == list(range(1, 21))
    assert [r[2] for r in ls] == pytest.approx([k * 0.033333 for k in range(20)], abs=1e-9)
    assert all(r[1] == r[2] for r in ls)  # lock-step: t is the file's time
    assert out["reopen_first_seq"] == 1
    rt = out["realtime"]
    # a paced player may skip a frame under load: every skipped frame is counted as dropped
    assert len(rt) >= 12 and len(rt) + out["realtime_dropped"] == 20 - (rt[0][0] - 1)
    assert "end of file" in out["realtime_err"] and "rerecorded.oni after 20 frames" in out["realtime_err"]
    assert out["realtime_online"] is False
    host = [r[2] for r in rt]
    assert all(r[1] == r[2] for r in rt)  # real time: t is the host arrival time
    span = host[-1] - host[0]
    dev_span = rt[-1][3] - rt[0][3]
    assert dev_span * 0.7 < span < dev_span * 1.5 + 0.1  # paced like the recording (0.63 s)


def test_dummy_oni_and_bad_files_fail_fast(shared_data, tmp_path):
    good = tmp_path / "good.oni"
    with OniWriter(good, 8, 6) as w:
        for k in range(3):
            w.add_frame(np.full((6, 8), 1000 + k, np.uint16), 33333 * k)
    raw = good.read_bytes()
    (tmp_path / "magic.oni").write_bytes(b"XXXX" + raw[4:])
    (tmp_path / "cut.oni").write_bytes(raw[: len(raw) - 100])
    files = {"dummy": str(shared_data / "oni" / "dummy.oni"), "magic": str(tmp_path / "magic.oni"),
             "cut": str(tmp_path / "cut.oni"), "missing": str(tmp_path / "nope.oni")}  # fmt: skip
    out = run_openni(
        f"""
from mdcad.sensors.base import create
from mdcad.sensors.oni import LockstepPlayer
from mdcad.errors import SourceError, RecordingError
res = {{}}
for key, path in {files!r}.items():
    for mode in ("realtime", "lockstep"):
        s = create("oni", "k0", path=path, mode=mode, lib_dir=DRIVERS)
        t0 = time.monotonic()
        try:
            s.open()
            res[key + mode] = ["opened", s.read(1.0) is not None]
        except SourceError as exc:
            res[key + mode] = [str(exc), time.monotonic() - t0]
        s.close()
try:
    list(LockstepPlayer({files["dummy"]!r}))
    res["player"] = "played"
except RecordingError as exc:
    res["player"] = str(exc)
# playback that gets stuck before the end (the stream stops delivering) faults instead of waiting
s = create("oni", "k0", path={str(good)!r}, mode="lockstep", timeout_eof=0.3, lib_dir=DRIVERS)
s.open()
res["stuck_first"] = s.read(1.0).seq
s._pb.stream.stop()
t0 = time.monotonic()
try:
    while time.monotonic() - t0 < 5:
        s.read(0.2)
except SourceError as exc:
    res["stuck"] = [str(exc), time.monotonic() - t0, s.online]
s.close()
emit(res)
""",
        tmp_path,
    )
    for mode in ("realtime", "lockstep"):
        msg, secs = out["dummy" + mode]
        assert "dummy.oni: no frames: missing xnCropping" in msg and secs < 2.0
        assert "magic.oni: not an ONI file (bad magic" in out["magic" + mode][0]
        assert "cut.oni: truncated" in out["cut" + mode][0]
        assert "nope.oni: cannot open ONI file" in out["missing" + mode][0]
    assert "no frames: missing xnCropping" in out["player"]
    assert out["stuck_first"] == 1
    msg, secs, online = out["stuck"]
    assert "good.oni: OpenNI2 delivered 1 of 3 frames, then none for" in msg and secs < 2 and online is False


def edge_frames() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    f = {}
    f["odd_random"] = rng.integers(0, 9000, (7, 9)).astype(np.uint16)  # 63 pixels: pending nibble
    a = rng.integers(800, 900, (7, 9)).astype(np.uint16)
    a.ravel()[-41:] = 850  # ends in a run of 20 zero pairs
    f["ends_in_zero_run"] = a
    b = rng.integers(800, 900, (7, 9)).astype(np.uint16)
    b.ravel()[-34:-1] = 850
    b.ravel()[-1] = 852  # 16 zero pairs then a lone nibble: upstream's encoder breaks here
    f["zero_run_then_nibble"] = b
    c = np.zeros((7, 9), np.uint16)
    c.ravel()[::2] = 9000
    c.ravel()[1::4] = 32000
    f["large_jumps"] = c
    f["all_zero"] = np.zeros((7, 9), np.uint16)
    d = np.full((7, 9), 4095, np.uint16)
    d.ravel()[-1] = 4089  # a final difference of exactly 6
    f["final_small_diff"] = d
    return f


def test_written_files_play_back_pixel_exact(tmp_path):
    frames = edge_frames()
    names = list(frames)
    paths = {}
    for codec in ("16zT", "16zP", "NONE"):
        p = tmp_path / f"edge_{codec}.oni"
        with OniWriter(p, 9, 7, 30, codec=codec) as w:
            for k, n in enumerate(names):
                w.add_frame(frames[n], 1000 + 33333 * k)
        paths[codec] = str(p)
    # the same file with upstream's frame-end order in the critical frame (swap its last two bytes)
    up = tmp_path / "upstream_order.oni"
    raw = bytearray((tmp_path / "edge_16zP.oni").read_bytes())
    rec = read_oni(tmp_path / "edge_16zP.oni").depth_node().frames[names.index("zero_run_then_nibble")]
    end = rec.payload_offset + rec.payload_size
    assert raw[end - 2] & 0xF0 == 0xE0 and raw[end - 1] & 0x0F == 0x0D
    raw[end - 2], raw[end - 1] = raw[end - 1], raw[end - 2]
    up.write_bytes(bytes(raw))
    paths["upstream"] = str(up)
    out = run_openni(PLAY + f"emit({{k: play(v) for k, v in {paths!r}.items()}})", tmp_path)
    want = [digest(frames[n]) for n in names]
    for codec in ("16zT", "16zP", "NONE"):
        got = out[codec]
        assert [g[0] for g in got] == [1000 + 33333 * k for k in range(len(names))]
        assert [g[2] for g in got] == want, codec
        assert got[0][3] == [7, 9]
    bad = [g[2] for g in out["upstream"]]
    i = names.index("zero_run_then_nibble")
    assert bad[i] != want[i] and bad[:i] + bad[i + 1 :] == want[:i] + want[i + 1 :]


def test_offline_reader_decoders_agree(tmp_path):
    from mdcad.formats.convert import convert
    from mdcad.sensors.recorded import open_offline

    rng = np.random.default_rng(2)
    cams = [Camera(n, 32, 24, 28.8, 28.8, 15.5, 11.5) for n in ("k0", "k1")]
    w = RecordingWriter(tmp_path / "v1", cams)
    for i in range(5):
        for j, c in enumerate(cams):
            w.add_frame(
                c.name, round(0.0331 * i + 0.011 * j, 6), rng.integers(500, 4000, (24, 32)).astype(np.uint16)
            )
    w.close()
    convert(tmp_path / "v1", tmp_path / "oni", "oni")
    out = run_openni(
        f"""
from mdcad.sensors.recorded import open_offline
rec = open_offline({str(tmp_path / "oni")!r}, cameras=["k1", "k0"], decoder="openni2")
import hashlib
def row(f):
    return [f.camera, f.seq, f.t, hashlib.sha1(f.depth_m.tobytes()).hexdigest()]
emit({{"decoder": rec.decoder, "frames": [row(f) for f in rec.frames()]}})
""",
        tmp_path,
    )
    own = open_offline(tmp_path / "oni", cameras=["k1", "k0"], decoder="onifile")
    mine = [[f.camera, f.seq, f.t, hashlib.sha1(f.depth_m.tobytes()).hexdigest()] for f in own.frames()]
    assert out["decoder"] == "openni2" and own.decoder == "onifile"
    assert out["frames"] == mine and len(mine) == 10
    ts = [m[2] for m in mine]
    assert ts == sorted(ts)


def test_realtime_loop_reopens_at_the_end(tmp_path):
    p = tmp_path / "loop.oni"
    with OniWriter(p, 8, 6) as w:
        for k in range(4):
            w.add_frame(np.full((6, 8), 1000 + k, np.uint16), 33333 * k)
    out = run_openni(
        f"""
from mdcad.sensors.base import create
s = create("oni", "k0", path={str(p)!r}, loop=True, speed=2.0, lib_dir=DRIVERS)
s.open()
got = []
t0 = time.monotonic()
while len(got) < 10 and time.monotonic() - t0 < 8:
    f = s.read(0.5)
    if f is not None:
        got.append([f.t, f.device_ts, float(f.depth_m[0, 0])])
emit({{"got": got, "loops": s.stats.extra.get("loops", 0), "rejected": s.stats.rejected}})
s.close()
""",
        tmp_path,
    )
    got = out["got"]
    assert len(got) == 10 and out["loops"] >= 2 and out["rejected"] == 0
    assert all(b[0] > a[0] for a, b in zip(got, got[1:], strict=False))  # host time keeps increasing
    assert [round(g[2], 3) for g in got[:5]] == [1.0, 1.001, 1.002, 1.003, 1.0]  # the file starts over


def test_one_file_played_twice_is_refused_and_a_copy_plays(tmp_path):
    # OpenNI2 keys a file's player by its name: two players of one name both get no frame at
    # all. The second camera on the same file is refused at once, naming the file; the name is
    # free again when the first closes, and a copy of the file plays beside it.
    p, q = tmp_path / "one.oni", tmp_path / "copy.oni"
    for path in (p, q):
        with OniWriter(path, 8, 6) as w:
            for k in range(4):
                w.add_frame(np.full((6, 8), 1000 + k, np.uint16), 33333 * k)
    out = run_openni(
        f"""
from mdcad.errors import SourceError
from mdcad.sensors.base import create
a = create("oni", "a", path={str(p)!r}, loop=True, lib_dir=DRIVERS)
b = create("oni", "b", path={str(p)!r}, loop=True, lib_dir=DRIVERS)
c = create("oni", "c", path={str(q)!r}, loop=True, lib_dir=DRIVERS)
a.open()
try:
    b.open()
    refused = ""
except SourceError as exc:
    refused = str(exc)
c.open()
def frames(s, n=3):
    got, t0 = 0, time.monotonic()
    while got < n and time.monotonic() - t0 < 4:
        got += s.read(0.5) is not None
    return got
both = [frames(a), frames(c)]
a.close()
b.open()  # the name is free again
after = frames(b)
b.close(); c.close()
emit({{"refused": refused, "both": both, "after": after}})
""",
        tmp_path,
    )
    assert "one.oni" in out["refused"] and "already played" in out["refused"], out
    assert out["both"] == [3, 3] and out["after"] == 3, out
