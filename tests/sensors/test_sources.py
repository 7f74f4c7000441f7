"""Source contract: the ``recording`` source, frame validation, the offline reader, and the
``mdcad record`` conversions (v1 <-> ONI through mdcad's own decoder; no OpenNI2 needed)."""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml

from mdcad.errors import ConfigError, RecordingError, SourceError
from mdcad.formats import recording_format
from mdcad.formats.v1 import Recording, RecordingWriter
from mdcad.geometry import Camera, look_at
from mdcad.sensors import base, recorded
from mdcad.sensors.base import FrameChecker, SourceStats
from mdcad.sensors.recorded import open_offline


def small_cams(n=2, w=16, h=12):
    return [
        Camera(
            f"k{i}", w, h, 14.4, 14.4, w / 2 - 0.5, h / 2 - 0.5, T_world_camera=look_at([3, i, 2], [0, 0, 1])
        )
        for i in range(n)
    ]


def make_v1(path, frames=4, cams=None, labels=True, seed=0):
    """A v1 recording with microsecond-resolution times; returns (path, cams, depths[(cam, i)], times)."""
    rng = np.random.default_rng(seed)
    cams = cams or small_cams()
    w = RecordingWriter(path, cams)
    depths, times = {}, {}
    for i in range(frames):
        for j, c in enumerate(cams):
            d = rng.integers(400, 6000, (c.height, c.width)).astype(np.uint16)
            d[0, :3] = 0
            t = round(0.033333 * i + 0.004217 * j + 12.5, 6)
            lab = (d > 3000).astype(np.uint8) if labels else None
            w.add_frame(c.name, t, d, lab)
            depths[c.name, i], times[c.name, i] = d, t
    w.set_groundtruth(np.array([12.5, 12.6]), np.arange(24, dtype=float).reshape(2, 4, 3))
    w.close()
    (path / "subject.yaml").write_text("subject:\n  height: 1.75\n")
    return path, cams, depths, times


# ----------------------------------------------------------------------------- registry
def test_registry_lists_the_kinds_and_construction_never_fails():
    from mdcad.sensors import load_all

    load_all()
    assert {"recording", "openni2", "oni"} <= set(base.REGISTRY)
    for kind in ("recording", "openni2", "oni"):
        s = base.create(kind, "kx", None, path="/nonexistent", uri="nope")
        assert not s.online
        with pytest.raises(SourceError, match="kx"):
            s.open()
        s.close()
    with pytest.raises(KeyError, match="unknown source kind"):
        base.create("kinect9", "k0")


# ----------------------------------------------------------------------------- validation
def test_frame_checker_rejects_and_counts():
    st = SourceStats()
    ck = FrameChecker("k0", st, (2, 3), max_consecutive=4)
    good = np.ones((2, 3), np.float32)
    assert ck.check(good, 1.0, 10) is not None
    assert ck.check(np.ones((3, 2)), 1.1, 11) is None and "wrong shape" in st.last_error
    assert ck.check(np.full((2, 3), np.nan), 1.2, 12) is None and "all NaN" in st.last_error
    assert ck.check(good, 0.5, 13) is None and "backwards" in st.last_error
    assert st.rejected == 3
    part = good.copy()
    part[0, 0] = np.nan
    out = ck.check(part, 1.3, 17)  # frames 14..16 never arrived
    assert out is not None and out[0, 0] == 0 and out.dtype == np.float32
    assert st.dropped == 3 and st.frames == 2
    assert ck.check(np.zeros((2, 3)), 1.4, 18) is None and "all zero" in st.last_error
    with pytest.raises(SourceError, match="4 invalid frames in a row"):
        for k in range(4):
            ck.check(np.zeros((2, 3)), 2.0 + k, 18 + k)
    ck.reset()
    assert ck.check(good, 0.1, 1) is not None  # after a reopen the device starts over


# ----------------------------------------------------------------------------- recording source
def test_recording_source_plays_paced_and_ends(tmp_path):
    path, cams, depths, times = make_v1(tmp_path / "rec")
    s = base.create("recording", "k1", cams[1], path=str(path), speed=2.0)
    s.open()
    got = []
    t0 = time.monotonic()
    while len(got) < 4:
        f = s.read(0.5)
        if f is not None:
            got.append(f)
    elapsed = time.monotonic() - t0
    assert [f.seq for f in got] == [0, 1, 2, 3]
    assert [f.t for f in got] == [times["k1", i] for i in range(4)] and all(f.device_ts == f.t for f in got)
    np.testing.assert_array_equal(got[2].depth_m, depths["k1", 2].astype(np.float32) * np.float32(0.001))
    assert got[2].labels is not None and got[2].labels.dtype == np.uint8
    assert 0.8 * 3 * 0.033333 / 2 < elapsed < 1.0  # paced at twice real time
    with pytest.raises(SourceError, match="end of recording after 4 frames"):
        s.read(0.1)
    assert not s.online and s.stats.frames == 4
    s.open()  # callable again after the end
    assert s.read(0.5).seq == 0
    s.close()


def test_recording_cameras_keep_their_recorded_phases(tmp_path):
    """The cameras of one recording share its replay clock: camera k1, recorded 16 ms after
    k0, is delivered 16 ms after it, and a camera reopened later joins at the frame then
    due instead of starting over."""
    rng_t = [round(0.033333 * i + 0.016 * j + 3.0, 6) for i in range(30) for j in range(2)]
    cams = small_cams()
    w = RecordingWriter(tmp_path / "rec", cams)
    for i in range(30):
        for j, c in enumerate(cams):
            w.add_frame(c.name, rng_t[2 * i + j], np.full((c.height, c.width), 1500, np.uint16))
    w.close()
    a = base.create("recording", "k0", cams[0], path=str(tmp_path / "rec"), loop=True)
    b = base.create("recording", "k1", cams[1], path=str(tmp_path / "rec"), loop=True)
    # The shared clock starts while a opens: its start lies in [a0, a1]. Each check below holds
    # however late this machine delivers a frame: a frame is never delivered before it is due
    # on that clock, and a source that opens joins at the frame then due on it.
    a0 = time.monotonic()
    a.open()
    a1 = time.monotonic()

    def read(s):
        for _ in range(20):  # None: the frame was not due within the timeout (a slow machine)
            f = s.read(0.5)
            if f is not None:
                assert f.host_ts >= a0 + (f.t - 3.0) - 1e-3, f"{s.name} frame {f.seq} delivered early"
                return f
        raise AssertionError(f"{s.name}: no frame in 10 s")

    def joins_at_the_frame_due(f, o0, o1):
        """f (the first frame after an open in [o0, o1]) is k1's frame due then on a's clock,
        or the one before when that was due less than half a period (16.7 ms) before."""
        assert f.t >= 3.0 + (o0 - a1) - 0.033333 / 2 - 1e-6, "a frame already past when it opened"
        assert f.t - 0.033333 < 3.0 + (o1 - a0) + 1e-6, "skipped the frame due when it opened"

    time.sleep(0.005)
    b0 = time.monotonic()
    b.open()  # opened 5 ms later: still paced on k0's clock
    b1 = time.monotonic()
    fa, fb = read(a), read(b)
    joins_at_the_frame_due(fb, b0, b1)
    for _ in range(3):
        fa, fb = read(a), read(b)
        # recorded 16 ms after k0: due (and never delivered before) 16 ms after it
        assert fb.t - fa.t == pytest.approx(0.016 + 0.033333 * (fb.seq - fa.seq), abs=1e-6)
    time.sleep(0.3)
    b.close()
    r0 = time.monotonic()
    b.open()
    r1 = time.monotonic()
    fb = read(b)
    assert fb.seq >= 8 or fb.t > 3.0 + 1.0  # joined the running clock, not started over
    joins_at_the_frame_due(fb, r0, r1)
    a.close()
    b.close()


def test_recording_cameras_opened_together_start_at_their_first_frames(tmp_path):
    """The camera with the recording's first frame opened just after another started the replay
    clock (that frame then due a few ms before) delivers that first frame, not its second: it
    skipped it before, and which camera skipped depended on which capture thread opened first."""
    cams = small_cams()
    depth = {c.name: np.full((c.height, c.width), 1500, np.uint16) for c in cams}
    checked = 0
    for attempt in range(10):  # a loaded machine may take longer than the grace between the opens
        w = RecordingWriter(tmp_path / f"rec{attempt}", cams)
        for i in range(10):  # k1 is recorded 9 ms before k0, as in a simulated rig
            w.add_frame("k0", round(2.0309 + 0.033333 * i, 6), depth["k0"])
            w.add_frame("k1", round(2.0216 + 0.033333 * i, 6), depth["k1"])
        w.close()
        a = base.create("recording", "k0", cams[0], path=str(tmp_path / f"rec{attempt}"))
        b = base.create("recording", "k1", cams[1], path=str(tmp_path / f"rec{attempt}"))
        a.open()  # starts the clock at k1's first frame (the recording's first)
        start = recorded._CLOCKS[(str((tmp_path / f"rec{attempt}").resolve()), 1.0)]
        b.open()  # a few ms later: k1's first frame is that much overdue
        b1 = time.monotonic()
        try:
            fb, fa = b.read(1.0), a.read(1.0)
        finally:
            a.close()
            b.close()
        assert (fa.seq, fa.t) == (0, 2.0309)
        if b1 - start < 0.015:  # joined within half a period (16.7 ms) of the clock's start
            assert (fb.seq, fb.t) == (0, 2.0216)
            checked += 1
            if checked == 3:
                break
    if not checked:
        pytest.skip("the machine never opened two sources within 15 ms of each other")


def test_recording_source_loop_keeps_time_increasing(tmp_path):
    path, cams, _d, times = make_v1(tmp_path / "rec", frames=3)
    s = base.create("recording", "k0", path=str(path), realtime=False, loop=True)
    s.open()
    ts = [s.read(0.1).t for _ in range(7)]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False))
    assert ts[3] == pytest.approx(times["k0", 0] + 3 * 0.033333)
    s.close()


def test_recording_source_survives_a_corrupt_frame(tmp_path):
    path, cams, _d, _t = make_v1(tmp_path / "rec", frames=3)
    (path / "k0" / "depth" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    s = base.create("recording", "k0", path=str(path), realtime=False)
    s.open()
    assert s.read(0.1).seq == 0
    with pytest.raises(SourceError, match="frame 1: .*000001.png: corrupt or truncated PNG"):
        s.read(0.1)
    assert s.read(0.1).seq == 2 and s.stats.errors == 1
    s.close()


def test_recording_source_errors(tmp_path):
    path, cams, _d, _t = make_v1(tmp_path / "rec", frames=2)
    with pytest.raises(SourceError, match="no camera 'k7'"):
        base.create("recording", "k7", path=str(path)).open()
    with pytest.raises(SourceError, match="option 'path'"):
        base.create("recording", "k0").open()
    with pytest.raises(SourceError, match="speed"):
        base.create("recording", "k0", path=str(path), speed=-1).open()
    with pytest.raises(SourceError, match="is 16x12, the rig says 32x24"):
        base.create("recording", "k0", small_cams(1, 32, 24)[0], path=str(path)).open()
    with pytest.raises(SourceError, match="'loop' must be true or false"):
        base.create("recording", "k0", path=str(path), loop="yes").open()
    with pytest.raises(SourceError, match="rig.yaml is missing"):
        base.create("recording", "k0", path=str(tmp_path)).open()


# ----------------------------------------------------------------------------- offline reader + conversion
def test_open_offline_v1_orders_by_time_and_filters(tmp_path):
    path, cams, depths, times = make_v1(tmp_path / "rec")
    rec = open_offline(path)
    assert rec.format == "v1" and rec.decoder == "png" and len(rec) == 8
    frames = list(rec.frames())
    assert [f.t for f in frames] == sorted(times.values())
    assert [(f.camera, f.seq) for f in frames[:3]] == [("k0", 0), ("k1", 0), ("k0", 1)]
    only = open_offline(path, cameras=["k1"])
    assert [c.name for c in only.cameras] == ["k1"] and len(only) == 4
    assert {f.camera for f in only.frames()} == {"k1"}
    assert rec.subject.height == pytest.approx(1.75) and rec.groundtruth.markers.shape == (2, 4, 3)
    with pytest.raises(RecordingError, match="unknown camera.*'k9'.*cameras: k0, k1"):
        open_offline(path, cameras=["k0", "k9"])


def test_v1_to_oni_and_back_is_identical(tmp_path):
    from mdcad.cli import main

    path, cams, depths, times = make_v1(tmp_path / "rec")
    assert main(["record", str(tmp_path / "oni"), "--format", "oni", "--from", str(path)]) == 0
    oni = tmp_path / "oni"
    assert sorted(p.name for p in oni.iterdir()) == [
        "groundtruth.csv",
        "k0.oni",
        "k1.oni",
        "rig.yaml",
        "subject.yaml",
    ]
    assert recording_format(oni) == "oni"
    off = open_offline(oni, decoder="onifile")
    assert off.format == "oni" and off.decoder == "onifile" and len(off) == 8
    assert off.subject.height == pytest.approx(1.75) and off.groundtruth.t.tolist() == [12.5, 12.6]
    for f in off.frames():
        assert f.t == times[f.camera, f.seq]
        np.testing.assert_array_equal(
            f.depth_m, depths[f.camera, f.seq].astype(np.float32) * np.float32(0.001)
        )
    assert main(["record", str(tmp_path / "back"), "--format", "v1", "--from", str(oni)]) == 0
    a, b = Recording(path), Recording(tmp_path / "back")
    assert [c.as_dict() for c in a.cameras] == [c.as_dict() for c in b.cameras]
    for c in cams:
        assert [e.t for e in a.frames[c.name]] == [e.t for e in b.frames[c.name]]
        for i in range(4):
            np.testing.assert_array_equal(a.read_depth(c.name, i), b.read_depth(c.name, i))
        assert b.read_labels(c.name, 0) is None  # ONI has no label stream
    assert (tmp_path / "back" / "groundtruth.csv").read_text() == (path / "groundtruth.csv").read_text()
    # refuses to overwrite, and names unknown cameras
    assert main(["record", str(tmp_path / "back"), "--format", "v1", "--from", str(oni)]) == 1
    with pytest.raises(RecordingError, match="unknown camera"):
        from mdcad.formats.convert import convert

        convert(oni, tmp_path / "x", "v1", cameras=["zz"])


def test_simulated_recording_round_trip(tmp_path):
    sim = pytest.importorskip("mdcad.sim.rig")
    from mdcad.formats.convert import convert

    src = sim.simulate(tmp_path / "sim", cameras=1, seconds=0.2)
    convert(src, tmp_path / "oni", "oni")
    convert(tmp_path / "oni", tmp_path / "back", "v1")
    a, b = Recording(src), Recording(tmp_path / "back")
    for c in a.cameras:
        ta = [e.t for e in a.frames[c.name]]
        tb = [e.t for e in b.frames[c.name]]
        # identical for times with microsecond resolution; the mapping rounds others to 1 us
        assert (
            tb == [round(t, 6) for t in ta] and max(abs(x - y) for x, y in zip(ta, tb, strict=True)) <= 5e-7
        )
        for i in range(len(ta)):
            np.testing.assert_array_equal(a.read_depth(c.name, i), b.read_depth(c.name, i))


def test_bad_recording_directories(tmp_path):
    path, cams, _d, _t = make_v1(tmp_path / "rec", frames=1)
    (path / "k1.oni").write_bytes(b"NI10")
    (path / "k1" / "depth.txt").unlink()
    with pytest.raises(RecordingError, match="mixes format v1 and ONI"):
        open_offline(path)
    (path / "k1.oni").unlink()
    with pytest.raises(RecordingError, match=r"camera\(s\) k1 have neither"):
        open_offline(path)
    oni = tmp_path / "oni"
    oni.mkdir()
    (oni / "rig.yaml").write_text((path / "rig.yaml").read_text())
    (oni / "k0.oni").write_bytes(b"NI10\x01")
    (oni / "k1.oni").write_bytes(b"BAD!")
    with pytest.raises(RecordingError, match="k0.oni: truncated: file header"):
        open_offline(oni)


def test_record_from_config(tmp_path):
    pytest.importorskip("mdcad.config")
    from mdcad.formats.convert import record_sources

    path, cams, depths, times = make_v1(tmp_path / "rec", frames=6)
    cfg = tmp_path / "mdcad.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "rig": str(path / "rig.yaml"),
                "cameras": [
                    {"name": "k1", "source": "recording", "path": str(path), "options": {"speed": 4.0}}
                ],
            }
        )
    )
    counts = record_sources(cfg, tmp_path / "out", "oni", seconds=1.0)
    assert counts == {"k1": 6}
    off = open_offline(tmp_path / "out", decoder="onifile")
    assert [c.name for c in off.cameras] == ["k1"]
    got = list(off.frames())
    assert [f.t for f in got] == [times["k1", i] for i in range(6)]  # recorded sources keep their times
    np.testing.assert_array_equal(np.rint(got[5].depth_m / np.float32(0.001)), depths["k1", 5])
    with pytest.raises(ConfigError, match="unknown camera"):
        record_sources(cfg, tmp_path / "out2", "v1", 1.0, cameras=["k0"])
