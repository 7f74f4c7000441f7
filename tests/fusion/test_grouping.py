"""Frame grouping: jitter, drops, superseded and late frames, a dead camera, overload, threads."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from mdcad.formats.v1 import Recording, RecordingWriter
from mdcad.fusion.grouping import FrameGrouper, GroupingConfig, group_frames, group_recording, group_stamps
from mdcad.geometry import Camera
from mdcad.sensors.base import Frame

EMPTY = np.zeros((1, 1), np.float32)


def frame(cam: str, seq: int, ts: float, t: float | None = None) -> Frame:
    return Frame(cam, seq, ts if t is None else t, ts, 1000.0 + seq, EMPTY)


def drive(grouper: FrameGrouper, frames: list[Frame], end_ms: int) -> list[tuple[int, object]]:
    """Run a simulated clock in 1 ms steps: push frames whose host_ts has come, then poll.
    Returns (emission time in ms, group) pairs."""
    pending = sorted(frames, key=lambda f: f.host_ts)
    out, i = [], 0
    for now_ms in range(end_ms + 1):
        now = now_ms / 1000.0
        while i < len(pending) and pending[i].host_ts <= now + 1e-9:
            grouper.push(pending[i], now=now)
            i += 1
        out.extend((now_ms, g) for g in grouper.poll(now=now))
    return out


def test_config_defaults_and_errors():
    g = FrameGrouper(["a", "b"])
    assert g.tolerance == pytest.approx(1 / 60) and g.deadline == pytest.approx(1.5 / 60)
    assert FrameGrouper(["a"], rate_hz=15).tolerance == pytest.approx(1 / 30)
    with pytest.raises(ValueError, match="grouping.rate_hz"):
        GroupingConfig(rate_hz=0)
    with pytest.raises(ValueError, match="grouping.deadline"):
        GroupingConfig(tolerance=0.02, deadline=0.01)
    with pytest.raises(ValueError, match="grouping.max_ready"):
        GroupingConfig(max_ready=0)
    with pytest.raises(ValueError, match="unique"):
        FrameGrouper(["a", "a"])


def test_jitter_pairs_every_frame():
    rng = np.random.default_rng(0)
    frames = []
    for k in range(60):
        frames.append(frame("a", k, k * 0.033 + rng.uniform(-0.004, 0.004)))
        frames.append(frame("b", k, k * 0.033 + 0.005 + rng.uniform(-0.008, 0.008)))
    groups = [g for _, g in drive(FrameGrouper(["a", "b"]), frames, 2100)]
    assert len(groups) == 60
    for k, g in enumerate(groups):
        assert g.seq == k and g.missing == ()
        assert (g.frames["a"].seq, g.frames["b"].seq) == (k, k)
        assert g.t == min(g.frames["a"].t, g.frames["b"].t)  # the reference is the first to arrive
    # Offline grouping of the same frames by capture time is identical.
    off = group_frames(frames, ["a", "b"])
    assert [(g.frames["a"].seq, g.frames["b"].seq) for g in off] == [(k, k) for k in range(60)]


def test_drops_leave_groups_incomplete_at_the_deadline():
    frames = [frame("a", k, k * 0.033) for k in range(30)]
    frames += [frame("b", k, k * 0.033 + 0.005) for k in range(30) if k not in (10, 20, 21)]
    g = FrameGrouper(["a", "b"], reuse=0)
    out = drive(g, frames, 1100)
    assert len(out) == 30
    for k, (when, grp) in enumerate(out):
        if k in (10, 20, 21):
            assert grp.missing == ("b",) and list(grp.frames) == ["a"]
            assert (
                k * 33 + 25 <= when <= k * 33 + 26
            )  # at the deadline, 1.5 x tolerance after the reference (1 ms clock)
        else:
            assert grp.missing == () and grp.frames["b"].seq == k
            assert when == k * 33 + 5  # as soon as b arrives
    st = g.stats(now=1.1)
    assert st["b"]["missed"] == 3 and st["a"]["missed"] == 0
    assert st["b"]["grouped"] == 27 and st["a"]["grouped"] == 30
    assert st["a"]["rate_hz"] == pytest.approx(1 / 0.033, rel=1e-6)
    assert st["b"]["mean_offset_s"] == pytest.approx(0.005, abs=1e-9)


def test_dead_camera_never_blocks():
    frames = [frame("a", k, k * 0.033) for k in range(60)]
    frames += [frame("b", k, k * 0.033 + 0.005) for k in range(20)]  # b dies after frame 19
    g = FrameGrouper(["a", "b"], dead_after=0.5, reuse=0)
    out = drive(g, frames, 2100)
    assert len(out) == 60
    b_last = 19 * 33 + 5
    for k, (when, grp) in enumerate(out):
        r = k * 33
        if k < 20:
            assert grp.missing == () and when == r + 5
            continue
        # b counts as alive until 0.5 s after its last frame: until then a group waits for its
        # deadline; once b is dead, a alone completes the group at once.
        expected = min(r + 25, max(r, b_last + 500))
        assert grp.missing == ("b",) and expected <= when <= expected + 1
    assert sum(when == k * 33 for k, (when, _) in enumerate(out)) >= 20  # no waiting at all at the end
    st = g.stats(now=2.1)
    assert st["b"]["alive"] is False and st["a"]["alive"] is True
    assert st["b"]["missed"] == 40 and st["b"]["frames"] == 20


def test_camera_never_seen_is_missing_after_deadline_then_dead():
    frames = [frame("a", k, k * 0.033) for k in range(30)]
    out = drive(FrameGrouper(["a", "b"], dead_after=0.2), frames, 1000)
    assert len(out) == 30 and all(g.missing == ("b",) for _, g in out)
    assert out[0][0] == 25 and out[-1][0] == 29 * 33  # waited at first, not once b counts as dead


def test_superseded_frame_is_dropped_and_newest_taken():
    # c is slow; meanwhile b delivers two frames inside a0's window: the newer is used, the older dropped.
    g = FrameGrouper(["a", "b", "c"])
    g.push(frame("a", 0, 0.100), now=0.100)
    g.push(frame("b", 0, 0.102), now=0.102)
    g.push(frame("b", 1, 0.110), now=0.110)
    assert g.poll(now=0.111) == []  # c is alive and the deadline (0.125) has not come
    g.push(frame("c", 0, 0.112), now=0.112)
    (grp,) = g.poll(now=0.112)
    assert grp.reference == "a" and grp.t == 0.100 and grp.missing == ()
    assert {c: f.seq for c, f in grp.frames.items()} == {"a": 0, "b": 1, "c": 0}
    st = g.stats(now=0.2)
    assert (st["b"]["dropped"], st["b"]["grouped"]) == (1, 1)
    assert (st["a"]["dropped"], st["c"]["dropped"]) == (0, 0)
    # A frame stamped outside the window starts the next group instead of superseding.
    g.push(frame("b", 2, 0.130), now=0.130)
    g.push(frame("a", 1, 0.133), now=0.133)
    g.push(frame("c", 1, 0.135), now=0.135)
    (grp2,) = g.poll(now=0.135)
    assert grp2.reference == "b" and {c: f.seq for c, f in grp2.frames.items()} == {"a": 1, "b": 2, "c": 1}


def test_late_frame_is_counted_and_not_used():
    g = FrameGrouper(["a", "b"])
    g.push(frame("a", 0, 0.000), now=0.000)
    (grp,) = g.poll(now=0.030)  # deadline 0.025 passed without b
    assert grp.missing == ("b",)
    g.push(frame("b", 0, 0.010), now=0.031)  # stamped in a0's window, pushed after it left
    g.push(frame("a", 1, 0.033), now=0.033)
    g.push(frame("b", 1, 0.038), now=0.038)
    (grp2,) = g.poll(now=0.040)
    assert grp2.frames["b"].seq == 1 and grp2.missing == ()
    st = g.stats(now=0.04)["b"]
    assert st["late"] == 1 and st["grouped"] == 1 and st["frames"] == 2


def test_backwards_and_unknown_frames_are_rejected():
    g = FrameGrouper(["a", "b"])
    g.push(frame("a", 0, 1.0), now=1.0)
    g.push(frame("a", 1, 0.9), now=1.001)  # stamp goes backwards
    g.push(frame("a", 2, float("nan")), now=1.002)
    g.push(Frame("a", 3, 1.0, None, 0.0, EMPTY), now=1.003)  # no stamp at all
    g.push(frame("zzz", 0, 1.0), now=1.002)
    assert g.stats(now=1.01)["a"]["rejected"] == 3
    assert g.summary()["unknown_camera"] == 1
    (grp,) = g.poll(now=1.1)
    assert grp.frames["a"].seq == 0


def test_overload_keeps_only_the_newest_groups():
    g = FrameGrouper(["a", "b"], max_ready=2)
    for k in range(10):
        g.push(frame("a", k, k * 0.033), now=k * 0.033)
        g.push(frame("b", k, k * 0.033 + 0.002), now=k * 0.033 + 0.002)
    groups = g.poll(now=0.4)
    assert [x.seq for x in groups] == [8, 9]
    assert g.summary()["groups_dropped"] == 8
    st = g.stats(now=0.4)
    assert st["a"]["discarded"] == 8 and st["a"]["grouped"] == 2 and st["a"]["dropped"] == 0


def test_flush_closes_pending_groups():
    g = FrameGrouper(["a", "b"])
    g.push(frame("a", 0, 5.0), now=5.0)
    assert g.poll(now=5.001) == []
    (grp,) = g.flush()
    assert grp.missing == ("b",) and grp.t == 5.0


def test_live_threads_account_for_every_frame():
    g = FrameGrouper(["a", "b", "c"], rate_hz=30, max_ready=1000)  # overload is tested above
    n = 20

    def producer(cam, offset):
        time.sleep(offset)
        for k in range(n):
            g.push(Frame(cam, k, 0.0, time.monotonic(), 0.0, EMPTY))
            time.sleep(1 / 30)

    threads = [
        threading.Thread(target=producer, args=(c, o)) for c, o in (("a", 0), ("b", 0.003), ("c", 0.006))
    ]
    for t in threads:
        t.start()
    got = []
    end = time.monotonic() + 3.0
    while (any(t.is_alive() for t in threads) or time.monotonic() < end) and len(got) < 200:
        grp = g.get(timeout=0.05)
        if grp is None and not any(t.is_alive() for t in threads):
            break
        if grp is not None:
            got.append(grp)
    for t in threads:
        t.join()
    got += g.flush()
    st = g.stats()
    for cam in "abc":
        s = st[cam]
        used = sum(cam in x.frames for x in got)
        assert s["grouped"] == used
        assert s["frames"] == n == s["grouped"] + s["dropped"] + s["discarded"] + s["late"] + s["rejected"]
    assert [x.seq for x in got] == sorted(x.seq for x in got)
    assert sum(len(x.frames) == 3 for x in got) >= 0.5 * n  # most complete (a loaded box jitters)


def test_get_waits_for_the_deadline_only():
    g = FrameGrouper(["a", "b"])
    t0 = time.monotonic()
    g.push(Frame("a", 0, t0, t0, 0.0, EMPTY))
    grp = g.get(timeout=1.0)
    waited = time.monotonic() - t0
    assert grp is not None and grp.missing == ("b",)
    assert 0.02 <= waited < 0.5  # the deadline (25 ms), not the timeout (1 s); slack for a loaded machine
    assert g.get(timeout=0.01) is None


def test_group_stamps_and_recording(tmp_path):
    ta = [0.000, 0.033, 0.067, 0.100, 0.133]
    tb = [0.010, 0.045, 0.110, 0.140]  # b missed the frame near 0.067
    groups = group_stamps({"a": ta, "b": tb}, GroupingConfig(reuse=0))
    assert [(g.indices, g.missing) for g in groups] == [
        ({"a": 0, "b": 0}, ()), ({"a": 1, "b": 1}, ()), ({"a": 2}, ("b",)), ({"a": 3, "b": 2}, ()),
        ({"a": 4, "b": 3}, ()),
    ]  # fmt: skip
    assert [g.t for g in groups] == [0.000, 0.033, 0.067, 0.100, 0.133]
    cams = [Camera(n, 4, 3, 5.0, 5.0, 1.5, 1.0) for n in ("a", "b")]
    w = RecordingWriter(tmp_path / "rec", cams)
    for name, ts in (("a", ta), ("b", tb)):
        for t in ts:
            w.add_frame(name, t, np.full((3, 4), 1000, np.uint16))
    w.close()
    rec_groups = group_recording(Recording(tmp_path / "rec"), GroupingConfig(reuse=0))
    assert [g.indices for g in rec_groups] == [g.indices for g in groups]


def test_half_period_offset_pairs_each_frame_once_instead_of_splitting():
    """Two cameras offset by about half a period, with jitter: without filling the groups
    alternate between both cameras and one; with it (the default) a camera missing from the
    window is filled with its next frame, due before the deadline, so there is one full
    group per camera period and every frame is used once, live and offline alike."""
    rng = np.random.default_rng(4)
    p = 1 / 30
    ta = np.arange(120) * p + rng.normal(0, 0.001, 120)
    tb = np.arange(120) * p + 0.5 * p + rng.normal(0, 0.001, 120)
    split = group_stamps({"a": ta, "b": tb}, GroupingConfig(reuse=0))
    assert sum(len(g.indices) == 1 for g in split) > 10
    frames = [frame("a", k, t) for k, t in enumerate(ta)] + [frame("b", k, t) for k, t in enumerate(tb)]
    g = FrameGrouper(["a", "b"])
    live = [grp for _, grp in drive(g, frames, 4100)]
    assert len(live) == 120 and all(len(grp.frames) == 2 for grp in live)
    assert [(grp.frames["a"].seq, grp.frames["b"].seq) for grp in live] == [(k, k) for k in range(120)]
    assert all(abs(grp.frames["b"].t - grp.frames["a"].t) <= g.deadline for grp in live)
    off = group_stamps({"a": ta, "b": tb})
    assert [tuple(grp.indices.values()) for grp in off] == [(k, k) for k in range(120)]


def test_a_dropped_frame_is_filled_with_the_previous_one():
    """A camera that drops a frame leaves no next frame before the deadline: its previous
    frame, within one period, fills the group again and is counted as reused."""
    p = 1 / 30
    frames = [frame("a", k, k * p) for k in range(30)]
    frames += [frame("b", k, k * p + 0.004) for k in range(30) if k not in (10, 20)]
    g = FrameGrouper(["a", "b"])
    groups = [grp for _, grp in drive(g, frames, 1100)]
    assert len(groups) == 30 and all(len(grp.frames) == 2 for grp in groups)
    assert groups[10].frames["b"].seq == 9 and groups[20].frames["b"].seq == 19
    assert g.stats(1.1)["b"]["reused"] == 2
    with pytest.raises(ValueError, match="grouping.reuse"):
        GroupingConfig(reuse=-1)
