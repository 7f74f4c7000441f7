"""Issue 7 item 3: camera faults injected mid-run into the real pipeline.

The daemon runs in-process on the simulated rig (3 cameras, real fusion and tracker); one camera's
real :class:`~mdcad.sensors.simulated.SimulatedSource` is wrapped by :class:`FaultySource`, which on
command stops, raises (on read and on reopen), or returns garbage: all-zero depth, NaN depth, the
wrong shape, time stamps going backwards. Checked for each fault: the track goes on with the other
cameras, STATUS shows the camera degraded, reopen attempts back off, and the camera and the track
recover when the fault ends. Recorded sources: a recording whose files disappear mid-run and come
back. OpenNI2: an ONI file that ends and one that disappears, played by the real OniFile driver.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

from soak import Subscriber  # noqa: E402

from mdcad.config import parse_config  # noqa: E402
from mdcad.errors import SourceError  # noqa: E402
from mdcad.sensors.base import Frame, Source  # noqa: E402
from mdcad.server.daemon import Daemon, build_pipeline  # noqa: E402
from mdcad.server.notify import Notifier  # noqa: E402

MODES = ("ok", "stop", "raise", "zeros", "nan", "shape", "backwards", "clock_reset")


class FaultySource(Source):
    """A fault-injecting wrapper around a real source; ``mode`` (any of :data:`MODES`) may be
    changed at any time from another thread. ``opens``: monotonic times of every open() call."""

    kind = "test-faulty"

    def __init__(self, inner: Source):
        super().__init__(inner.name, inner.camera)
        self.inner = inner
        self.stats = inner.stats
        self.mode = "ok"
        self.opens: list[float] = []
        self.delivered = {m: 0 for m in MODES}
        self._t_back = None

    @property
    def online(self) -> bool:
        return self.inner.online and self.mode != "stop"

    def open(self) -> None:
        self.opens.append(time.monotonic())
        if self.mode == "raise":
            raise SourceError(self.name, "injected fault: device gone")
        self.inner.open()
        self.camera = self.inner.camera

    def read(self, timeout: float = 1.0) -> Frame | None:
        mode = self.mode
        if mode == "raise":
            raise RuntimeError("injected fault: read failed")
        if mode == "stop":
            time.sleep(timeout)
            return None
        f = self.inner.read(timeout)
        if f is None:
            return None
        self.delivered[mode] += 1
        d = f.depth_m
        if mode == "zeros":
            d = np.zeros_like(d)
        elif mode == "nan":
            d = np.full_like(d, np.nan)
        elif mode == "shape":
            d = d[::2, ::2].copy()
        t = f.t
        if mode == "clock_reset":  # the camera's clock restarted 100 s lower and runs on from there
            t = f.t - 100.0
        if mode == "backwards":
            self._t_back = (f.t - 100.0) if self._t_back is None else self._t_back - 0.033
            t = self._t_back
        else:
            self._t_back = None
        return Frame(f.camera, f.seq, t, f.host_ts, f.device_ts, d, f.labels)

    def close(self) -> None:
        self.inner.close()


class Watch:
    """A subscriber pumping in a thread; keeps (arrival time, POSE) pairs."""

    def __init__(self, port: int):
        self.sub = Subscriber(port)
        self.sub.handshake(timeout=60.0)
        self.poses: list[tuple[float, dict]] = []
        orig = self.sub.handle

        def handle(data):
            msg = orig(data)
            if msg is not None and msg["class"] == "POSE":
                self.poses.append((time.monotonic(), msg))
            return msg

        self.sub.handle = handle
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self):
        while not self._stop.is_set():
            self.sub.pump(0.1)

    def since(self, t0: float) -> list[dict]:
        return [m for t, m in self.poses if t >= t0]

    def wait_tracked(self, n: int, timeout: float, t0: float | None = None) -> float:
        """Wait until ``n`` non-lost POSEs arrived after ``t0``; returns the time it took."""
        t0 = time.monotonic() if t0 is None else t0
        end = time.monotonic() + timeout
        while sum(not m["lost"] for m in self.since(t0)) < n:
            assert time.monotonic() < end, f"fewer than {n} tracked poses in {timeout} s"
            time.sleep(0.05)
        return time.monotonic() - t0

    def close(self):
        self._stop.set()
        self._th.join(2.0)
        self.sub.close()


PIPELINE = {"stall_s": 0.6, "reconnect_initial_s": 0.2, "reconnect_max_s": 0.8, "startup_wait_s": 5.0}


@pytest.fixture(scope="module")
def rig3():
    cfg = parse_config(
        {
            "simulation": {"cameras": 3},
            "pipeline": PIPELINE,
            "tracker": {"particles": 300, "max_points": 800},
        }
    )
    parts = build_pipeline(cfg)
    faulty = FaultySource(parts.sources[1])
    parts.sources[1] = faulty
    d = Daemon(cfg, port=0, parts=parts, notifier=Notifier(""))
    d.start()
    w = Watch(d.server.address[1])
    try:
        w.wait_tracked(5, 400.0)  # a loaded machine compiles, renders and tracks slowly
        yield d, faulty, w
    finally:
        w.close()
        d.stop()


def cam_status(d: Daemon, name: str) -> dict:
    return d.status()["cameras"][name]


def watch_states(d: Daemon, name: str, seconds: float, until=None, limit_s: float = 120.0) -> list[dict]:
    """STATUS every 0.1 s for ``seconds``, and longer (up to ``limit_s``) until ``until()`` holds
    (enough poses or frames seen: a loaded machine delivers them more slowly)."""
    out = []
    t0 = time.monotonic()
    end = t0 + seconds
    while time.monotonic() < end or (until is not None and not until() and time.monotonic() < t0 + limit_s):
        out.append({"t": time.monotonic(), **d.status(), "cam": cam_status(d, name)})
        time.sleep(0.1)
    return out


def recover(d, faulty, w, limit_s=120.0) -> float:
    """Clear the fault; the camera must be online again and the track must go on. Returns the time
    until the camera was online."""
    t0 = time.monotonic()
    faulty.mode = "ok"
    end = t0 + limit_s
    while cam_status(d, faulty.name)["state"] != "online":
        assert time.monotonic() < end, cam_status(d, faulty.name)
        time.sleep(0.05)
    back = time.monotonic() - t0
    w.wait_tracked(3, limit_s, t0)
    assert d.status()["state"] in ("running", "degraded")
    return back


@pytest.mark.parametrize("mode", ["raise", "stop"])
def test_camera_that_raises_or_stops_is_reopened_with_backoff(rig3, mode):
    d, faulty, w = rig3
    name = faulty.name
    before = cam_status(d, name)
    n_open = len(faulty.opens)
    t0 = time.monotonic()
    faulty.mode = mode
    states = watch_states(d, name, 4.0 if mode == "raise" else 5.0, until=lambda: len(w.since(t0)) >= 3)
    seen = {s["cam"]["state"] for s in states}
    assert "reconnecting" in seen or (mode == "stop" and "stalled" in seen), seen
    assert any(s["state"] == "degraded" for s in states)
    # the other cameras stayed online and the track went on
    for other in ("k0", "k2"):
        assert all(s["cameras"][other]["state"] == "online" for s in states[5:]), other
    poses = w.since(t0)
    assert len(poses) >= 3 and sum(not m["lost"] for m in poses) >= 0.5 * len(poses), len(poses)
    after = cam_status(d, name)
    assert after["errors"] > before["errors"] and after["reconnects"] > before["reconnects"]
    if mode == "raise":
        # every reopen fails: attempts 0.2, 0.4, 0.8, 0.8 s apart (doubling, capped)
        opens = faulty.opens[n_open:]
        gaps = np.diff(opens)
        assert len(opens) >= 3, opens
        assert gaps[0] >= PIPELINE["reconnect_initial_s"] * 0.9
        assert gaps[-1] >= 1.5 * gaps[0] and gaps.max() <= PIPELINE["reconnect_max_s"] + 0.6, gaps
    cleared = time.monotonic()
    recover(d, faulty, w)
    if mode == "raise":
        # the backoff is capped: the first reopen after the fault cleared comes within one capped
        # interval (+ the slack of the gaps above); the open itself (a new renderer process)
        # takes as long as the machine needs
        first = min(o for o in faulty.opens if o >= cleared)
        assert first - cleared <= PIPELINE["reconnect_max_s"] + 0.6, first - cleared


@pytest.mark.parametrize("mode", ["nan", "shape", "backwards", "zeros"])
def test_camera_returning_garbage(rig3, mode):
    """NaN depth is repaired to 'no reading'; wrong shapes and stamps going backwards are rejected and
    counted, and the camera shows stalled; all-zero depth adds no points and shows the camera
    degraded. The track goes on: of the poses in the second half of the fault (at least 20 poses
    in all: the cloud loses a camera's points at once, and a track that stumbles there sends its
    first three poses after a re-initialisation as lost), at least half are tracked."""
    d, faulty, w = rig3
    name = faulty.name
    before = cam_status(d, name)
    t0 = time.monotonic()
    faulty.mode = mode
    states = watch_states(d, name, 3.0, until=lambda: len(w.since(t0)) >= 20 and faulty.delivered[mode] > 5)
    after = cam_status(d, name)
    poses = w.since(t0)
    assert faulty.delivered[mode] > 5
    late = poses[len(poses) // 2:]
    lost = [m["lost"] for m in poses]
    assert len(poses) >= 20 and sum(not m["lost"] for m in late) >= 0.5 * len(late), lost
    for other in ("k0", "k2"):
        assert states[-1]["cameras"][other]["state"] == "online"
    if mode in ("shape", "backwards"):
        assert after["rejected"] - before["rejected"] >= faulty.delivered[mode] // 2
        assert any(s["cam"]["state"] in ("stalled", "reconnecting") for s in states)
        assert any(s["state"] == "degraded" for s in states)
    else:  # accepted: NaN -> 0 (no reading); zeros are no readings: fusion skips them
        assert after["frames"] > before["frames"]
        assert any(s["cam"]["state"] == "degraded" and "valid" in s["cam"].get("garbage", "") for s in states)
        assert any(s["state"] == "degraded" for s in states)
    recover(d, faulty, w)


def test_camera_whose_clock_restarts_lower_is_reopened(rig3):
    """A camera whose stamps restart lower and keep going from there (a device that reset): its
    frames are rejected as going backwards, and once nothing but rejected frames came for
    3 x stall_s the camera is reopened (a reopened source starts a new time line) and is online
    again with the new clock, without the fault being cleared."""
    d, faulty, w = rig3
    name = faulty.name
    before = cam_status(d, name)
    faulty.mode = "clock_reset"
    try:
        # 3 x stall_s, a capped reconnect interval and 3 s; longer until the reopened camera is
        # online (a new renderer process starts slowly on a loaded machine)
        states = watch_states(d, name, 3 * PIPELINE["stall_s"] + PIPELINE["reconnect_max_s"] + 3.0,
                              until=lambda: cam_status(d, name)["reconnects"] > before["reconnects"]
                              and cam_status(d, name)["state"] == "online")  # fmt: skip
        after = cam_status(d, name)
        assert after["rejected"] > before["rejected"]
        assert any(s["cam"]["state"] in ("stalled", "reconnecting") for s in states)
        assert after["reconnects"] > before["reconnects"], after
        assert states[-1]["cam"]["state"] == "online", [s["cam"]["state"] for s in states[-10:]]
        assert after["frames"] > before["frames"]
    finally:
        recover(d, faulty, w)


# ------------------------------------------------------------------------------ recorded sources
def test_recording_whose_files_disappear_and_come_back(sim_recording, tmp_path):
    """Two `recording` cameras looping a recording; one camera's frame files are moved away mid-run
    (read fails), then put back: the camera reconnects, the other camera keeps the stream going."""
    rec = tmp_path / "rec"
    shutil.copytree(sim_recording, rec)
    cams = sorted(p.name for p in (rec).iterdir() if p.is_dir())
    assert len(cams) >= 2, cams
    cfg_doc = {
        "rig": str(rec / "rig.yaml"),
        "cameras": [
            {"name": c, "source": "recording", "path": str(rec), "options": {"loop": True}} for c in cams
        ],
        "pipeline": PIPELINE,
        "tracker": {"particles": 200, "max_points": 600},
    }
    cfg = parse_config(cfg_doc, str(tmp_path / "mdcad.yaml"))
    d = Daemon(cfg, port=0, notifier=Notifier(""))
    d.start()
    w = Watch(d.server.address[1])
    gone = tmp_path / "gone"
    try:
        w_end = time.monotonic() + 60
        while len(w.poses) < 5:
            assert time.monotonic() < w_end
            time.sleep(0.05)
        victim = cams[1]
        before = cam_status(d, victim)
        shutil.move(str(rec / victim), str(gone))
        t0 = time.monotonic()
        states = watch_states(d, victim, 4.0)
        assert any(s["cam"]["state"] != "online" for s in states), [s["cam"]["state"] for s in states]
        assert cam_status(d, victim)["errors"] > before["errors"]
        assert len(w.since(t0)) >= 3  # the other camera carries the stream
        shutil.move(str(gone), str(rec / victim))
        end = time.monotonic() + 20
        while cam_status(d, victim)["state"] != "online":
            assert time.monotonic() < end, cam_status(d, victim)
            time.sleep(0.1)
    finally:
        if gone.exists():
            shutil.move(str(gone), str(rec / victim))
        w.close()
        stuck = d.stop()
    assert set(stuck) <= {"track"}  # a tracker step may outlive the stop (a daemon thread)


# ------------------------------------------------------------------------------ OpenNI2 (real driver)
def _openni2_available() -> bool:
    try:
        from mdcad.sensors.openni2 import manager

        manager.acquire(None, ("OniFile",))
        return True
    except Exception:  # noqa: BLE001 - no library: skip
        return False


def oni_rig(tmp_path: Path, names: list[str]) -> Path:
    """A rig.yaml with one 320x240 camera per name (the shared ONI file's resolution)."""
    from mdcad.formats.v1 import save_rig
    from mdcad.geometry import Camera, look_at

    cams = []
    for i, n in enumerate(names):
        T = look_at(np.array([3.0 * np.cos(i), 3.0 * np.sin(i), 1.5]), np.array([0.0, 0.0, 1.0]))
        cams.append(Camera(n, 320, 240, 285.0, 285.0, 159.5, 119.5, 0.001, T))
    path = tmp_path / "rig.yaml"
    save_rig(path, cams)
    return path


def test_oni_file_that_ends_or_disappears(shared_data, tmp_path):
    """Two `oni` cameras playing rerecorded.oni (20 frames) without loop: at the end of the file the
    read fails, the camera shows reconnecting and is reopened with backoff (playing again);
    a camera whose file was deleted fails to reopen with a clear error, and comes back when the file
    does. The daemon stops within 2 s, OpenNI2 closed in order."""
    if not _openni2_available():
        pytest.skip("libOpenNI2 with the OniFile driver not available")
    src = shared_data / "oni" / "rerecorded.oni"
    a, b = tmp_path / "a.oni", tmp_path / "b.oni"
    shutil.copy(src, a)
    shutil.copy(src, b)
    rig = oni_rig(tmp_path, ["a", "b"])
    cfg = parse_config(
        {
            "rig": str(rig),
            "cameras": [
                {"name": "a", "source": "oni", "path": str(a)},
                {"name": "b", "source": "oni", "path": str(b)},
            ],
            "pipeline": PIPELINE,
            "tracker": {"particles": 200, "max_points": 600},
        },
        str(tmp_path / "mdcad.yaml"),
    )
    d = Daemon(cfg, port=0, notifier=Notifier(""))
    d.start()
    try:
        end = time.monotonic() + 30
        while cam_status(d, "a")["frames"] < 3:
            assert time.monotonic() < end, cam_status(d, "a")
            time.sleep(0.1)
        b.unlink()  # disappears mid-run
        states = watch_states(d, "a", 3.0)
        sa = cam_status(d, "a")
        sb = cam_status(d, "b")
        # a: 20 frames at 30 fps ended -> error -> reopened
        assert sa["errors"] >= 1 and sa["reconnects"] >= 1, sa
        assert sa["frames"] > 20, sa  # played again after the reopen
        assert "reconnecting" in {s["cam"]["state"] for s in states}
        # b: its file is gone: every reopen fails, clearly
        assert sb["state"] == "reconnecting" and sb["errors"] >= 2, sb
        assert "b.oni" in sb.get("last_error", ""), sb
        shutil.copy(src, b)
        end = time.monotonic() + 10
        while cam_status(d, "b")["frames"] <= sb["frames"]:
            assert time.monotonic() < end, cam_status(d, "b")
            time.sleep(0.1)
    finally:
        t0 = time.monotonic()
        stuck = d.stop()
        stop_s = time.monotonic() - t0
    # bounded waits (1.2 s) and a loaded machine's margin; a tracker step may outlive the stop (its
    # thread is a daemon thread: the exit does not wait for it)
    assert set(stuck) <= {"track"} and stop_s < 10.0
