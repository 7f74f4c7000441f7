"""The live ``simulated`` source: real-time pacing, one clock and motion per rig, ground truth."""

from __future__ import annotations

import time

import numpy as np
import pytest

from mdcad.errors import SourceError
from mdcad.sensors.base import REGISTRY, Frame, create
from mdcad.sensors.simulated import SimulatedSource, rig_source, rig_sources
from mdcad.sim import SimulatedRig

#: How much more than a period two frames of a camera may lie apart (its capture-time jitter is
#: clipped to +-2.5 ms, docs in mdcad/sim/rig.py), plus 1 ms.
JITTER = 0.006


def test_kind_is_registered():
    create("simulated", "k0", None)  # construction touches nothing
    assert REGISTRY["simulated"] is SimulatedSource


def test_sources_of_one_rig_pace_at_30hz_on_one_clock():
    rig = SimulatedRig(cameras=2, seed=0)
    sources = rig_sources(rig)
    for s in sources:
        s.open()
    got_first = {s.name: s._next for s in sources}
    got = {"k0": [], "k1": []}
    began = {}  # frame -> time.monotonic() when the read that delivered it began
    # 0.8 s, longer until each camera delivered 5 frames (a loaded machine renders slowly)
    end, deadline = time.monotonic() + 0.8, time.monotonic() + 60
    while time.monotonic() < end or (min(map(len, got.values())) < 5 and time.monotonic() < deadline):
        for s in sources:
            t0 = time.monotonic()
            f = s.read(timeout=0.005)
            if f is not None:
                got[f.camera].append(f)
                began[f.camera, f.seq] = t0
    for s in sources:
        s.close()
    for name, frames in got.items():
        t = np.array([f.t for f in frames])
        host = np.array([f.host_ts for f in frames])
        assert len(frames) >= 5, (name, len(frames))
        seq = np.array([f.seq for f in frames])
        assert np.all(np.diff(t) > 0) and np.all(np.diff(seq) >= 1)
        # capture times advance at the camera rate; frames a loaded machine could not render in
        # time are skipped and counted, never delivered late in a burst
        rate = (seq[-1] - seq[0]) / (t[-1] - t[0])
        assert 29 < rate < 31
        assert sources[int(name[1])].stats.dropped == (seq[-1] - seq[0] + 1) - len(seq) + (
            seq[0] - got_first[name]
        )
        # paced in real time on the rig's clock: never delivered before its capture time, and
        # each the newest frame due when its read began (a stale frame would be older)
        lag = host - rig.clock_origin - t
        assert np.all(lag > -1e-3)
        start = np.array([began[name, f.seq] for f in frames]) - rig.clock_origin
        assert np.all(t > start - 1 / 30 - JITTER)
        f = frames[-1]
        assert f.depth_m.dtype == np.float32 and f.depth_m.shape == (480, 640)
        assert f.labels is not None and f.labels.sum() > 1000
        assert f.device_ts != f.t  # the camera's own clock
    # the two cameras are not synchronised
    assert abs(got["k0"][0].t - got["k1"][0].t) % (1 / 30) > 1e-3
    gt = rig.groundtruth_at(got["k0"][-1].t)
    assert gt.shape == (4, 3) and np.isfinite(gt).all()


def test_registry_sources_with_equal_options_share_one_rig():
    a = create("simulated", "k0", None, seed=11, motion="stand")
    b = create("simulated", "k1", None, seed=11, motion="stand")
    c = create("simulated", "k0", None, seed=12, motion="stand")
    for s in (a, b, c):
        s.open()
    assert a.rig is b.rig and a.rig is not c.rig
    assert a.camera.name == "k0" and b.camera.name == "k1"
    # one common clock: each frame is the one due on the rig's clock when it is read (a frame
    # is due every 1/30 s; rendering it takes longer on a loaded machine)
    now = a.rig.now()
    f = a.read(timeout=0.2)
    assert f is not None and now - 1 / 30 - JITTER < f.t <= a.rig.now()
    now = b.rig.now()
    g = b.read(timeout=0.2)
    assert g is not None and now - 1 / 30 - JITTER < g.t <= b.rig.now()
    # frames match the rig's own rendering of that instant
    d, lab = a.rig.render("k0", f.t)
    assert (lab > 0).sum() == pytest.approx((f.labels > 0).sum(), rel=0.1)


def test_late_reader_skips_to_the_newest_frame_and_counts_drops():
    rig = SimulatedRig(cameras=1, seed=1, motion="stand")
    s = rig_source(rig, "k0")
    s.open()
    s.read(timeout=0.2)
    time.sleep(0.2)
    before = rig.now()
    f = s.read(timeout=0.2)
    assert s.stats.dropped >= 4
    assert f.t > before - 1 / 30 - 0.003  # the newest frame that was due


def test_motion_loops_forever():
    rig = SimulatedRig(cameras=1, seed=0, motion="stand")
    p = rig.motion.period
    t = 10_000.0 * p + 0.25  # weeks of play are just more loops
    assert np.allclose(rig.groundtruth_at(t), rig.groundtruth_at(0.25), atol=1e-6)
    assert rig.frame_time("k0", 10**8) > 10**8 / 30.1


def test_bad_options_give_source_errors():
    s = create("simulated", "k9", None)
    with pytest.raises(SourceError, match="no camera 'k9'"):
        s.open()
    s = create("simulated", "k0", None, motion="moonwalk")
    with pytest.raises(SourceError, match="unknown motion"):
        s.open()
    s = create("simulated", "k0", None)
    with pytest.raises(SourceError, match="not open"):
        s.read()


def test_the_renderer_runs_at_a_camera_s_priority_or_at_idle_priority_as_asked():
    """priority "camera" (the default): the renderer process runs RENDERER_CAMERA_NICE above its
    parent where the system allows (root here; else at the parent's priority), and a late frame
    is waited for, never drawn in this process; "idle": SCHED_IDLE with the in-process stand-in;
    an unknown priority is a SourceError naming it."""
    import os

    from mdcad.sensors import simulated

    rig = SimulatedRig(cameras=2, seed=7, motion="stand")
    own = os.getpriority(os.PRIO_PROCESS, 0)
    for priority in ("camera", "idle"):
        opts = {} if priority == "camera" else {"priority": "idle"}
        src = SimulatedSource("k0", rig.camera("k0"), rig=rig, process=True, **opts)
        src.open()
        try:
            assert src.read(timeout=2.0) is not None
            pid = src._renderer._proc.pid
            if priority == "camera":
                want = own + simulated.RENDERER_CAMERA_NICE if os.geteuid() == 0 else own
                assert os.getpriority(os.PRIO_PROCESS, pid) == max(want, -20)
                assert os.sched_getscheduler(pid) == os.SCHED_OTHER and not src._fallback
            else:
                assert os.sched_getscheduler(pid) in (os.SCHED_IDLE, os.SCHED_OTHER) and src._fallback
                if os.sched_getscheduler(pid) == os.SCHED_OTHER:  # SCHED_IDLE refused: niced instead
                    assert os.getpriority(os.PRIO_PROCESS, pid) >= own + simulated.RENDERER_NICE
        finally:
            src.close()
    src = SimulatedSource("k0", rig.camera("k0"), rig=rig, process=True, priority="urgent")
    with pytest.raises(SourceError, match="priority 'urgent'"):
        src.open()


def test_rendering_in_a_child_process_gives_the_same_frames_and_faults_cleanly():
    """process=True: the renderer process builds the same rig and renders identical frames;
    a renderer that dies is a SourceError (a camera fault), and reopening starts a new one."""
    rig = SimulatedRig(cameras=2, seed=3)
    src = SimulatedSource("k1", rig.camera("k1"), rig=rig, process=True, fallback=False)
    src.open()
    try:
        ref = SimulatedRig(cameras=2, seed=3)
        for k in range(3):
            t = float(rig.frame_time("k1", k))
            got, want = src._renderer.render(t), ref.render("k1", t)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        f = src.read(timeout=1.0)
        assert f is not None and f.depth_m.shape == (480, 640) and f.labels.sum() > 1000
        src._renderer._proc.kill()  # the renderer dies
        src._renderer._proc.wait(5)
        with pytest.raises(SourceError, match="renderer process ended"):
            for _ in range(3):
                src.read(timeout=1.0)
        assert src._renderer is None and src.stats.errors >= 1
        src.open()  # the capture worker's reconnect
        assert src.read(timeout=1.0) is not None
    finally:
        src.close()
    assert src._renderer is None


def test_the_renderer_process_works_one_frame_ahead_and_a_late_reader_gets_the_newest_frame():
    """The frame after the one handed over is requested at once (rendered while it is not yet
    due), handed over no earlier than its capture time, and equal to the frame rendered on
    demand; a reader that falls behind gets the newest due frame, rendered then (the one drawn
    ahead is discarded: the reference renders it too, to draw the same noise)."""
    rig = SimulatedRig(cameras=2, seed=4)
    ref = SimulatedRig(cameras=2, seed=4)
    ref.prepare("k0")  # its one-off work now, so that comparing frames keeps up with the reader
    src = SimulatedSource("k0", rig.camera("k0"), rig=rig, process=True, fallback=False)
    src.open()
    try:
        assert src._renderer._pending == float(rig.frame_time("k0", src._next))  # requested on open

        def read_and_compare(late: float = 0.0) -> Frame:
            ahead = src._renderer._pending
            time.sleep(late)
            f = src.read(timeout=1.0)
            assert f.host_ts - rig.clock_origin >= f.t  # not before its capture time
            assert src._renderer._pending == float(rig.frame_time("k0", f.seq + 1))  # the next, ahead
            if f.t != ahead:  # skipped: the frame drawn ahead was discarded
                ref.render("k0", ahead)
            want = ref.render("k0", f.t)
            assert np.array_equal(f.depth_m, want[0]) and np.array_equal(f.labels, want[1])
            return f

        seqs = [read_and_compare().seq for _ in range(3)]
        assert seqs == sorted(set(seqs))
        dropped = src.stats.dropped
        f = read_and_compare(late=0.12)  # three to four periods late
        assert f.seq >= seqs[-1] + 3 and src.stats.dropped >= dropped + 2
    finally:
        src.close()


def test_closing_a_renderer_that_is_slow_to_exit_does_not_fail(monkeypatch):
    """A renderer process that does not end within the waits of close() (a loaded machine reaps a
    killed process late) is killed; close() returns, frees the shared memory, raises nothing (a
    read that closes a faulted renderer reports its SourceError, not a TimeoutExpired)."""
    import subprocess
    from multiprocessing import shared_memory

    from mdcad.sensors import simulated

    class SlowProc:
        stdin, stdout, stderr = None, None, None
        killed = False

        def wait(self, timeout=None):
            raise subprocess.TimeoutExpired("renderer", timeout)

        def kill(self):
            self.killed = True

    class Pipe:
        def close(self):
            pass

    r = object.__new__(simulated._Renderer)
    proc = SlowProc()
    proc.stdin = Pipe()
    r._proc, r._shm = proc, shared_memory.SharedMemory(create=True, size=64)
    name = r._shm.name
    r.close()
    assert proc.killed and r._proc is None
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=name)


def test_a_late_renderer_is_stood_in_for_and_a_dead_one_is_a_fault():
    """With fallback (the default at idle priority), a frame the renderer has not drawn a frame period after it is
    due (here: the renderer is stopped by SIGSTOP, as a starved one on a loaded machine) is drawn
    in this process: frames keep their pacing and stamps, however long the renderer is silent;
    a renderer that ends is a camera fault as before."""
    import contextlib
    import os
    import signal

    from mdcad.sensors import simulated

    rig = SimulatedRig(cameras=2, seed=5, motion="stand")
    src = SimulatedSource("k0", rig.camera("k0"), rig=rig, process=True, priority="idle")
    src.open()
    try:
        assert src.read(timeout=1.0) is not None
        proc = src._renderer._proc
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            here = src.rendered_here
            frames = [src.read(timeout=1.0) for _ in range(4)]
            src._renderer._since -= 10 * simulated.RENDERER_FRAME_S  # silent that long: no fault
            frames.append(src.read(timeout=1.0))
            assert all(f is not None and f.labels.sum() > 1000 for f in frames)
            assert src.rendered_here >= here + 4  # the stopped renderer drew none of them
            seq = [f.seq for f in frames]
            assert seq == sorted(set(seq)) and all(f.host_ts - rig.clock_origin >= f.t for f in frames)
            proc.kill()  # the renderer dies
            proc.wait(30)
            with pytest.raises(SourceError, match="renderer process ended"):
                for _ in range(3):
                    src.read(timeout=1.0)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGCONT)
    finally:
        src.close()
    # a renderer that answers within late_s: its frame (equal to the in-process rig's), not the
    # fallback's
    rig = SimulatedRig(cameras=2, seed=6, motion="stand")
    ref = SimulatedRig(cameras=2, seed=6, motion="stand")
    src = SimulatedSource("k1", rig.camera("k1"), rig=rig, process=True, priority="idle")
    src.open()
    try:
        ahead = src._renderer._pending  # requested on open
        assert src._renderer._answered(60.0)
        t = ahead + 1.0
        got = src._renderer.render(t, fallback=lambda: pytest.fail("fell back"), late_s=60.0)
        ref.render("k1", ahead)  # drawn ahead, discarded: the reference draws its noise too
        want = ref.render("k1", t)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    finally:
        src.close()
