"""Test doubles of the daemon's parts and helpers to start a daemon, shared by the tests of several
folders: a synthetic camera, a tracker that returns a fixed pose, a fusion that makes empty clouds,
``fake_parts`` and ``started`` (an in-process daemon on 127.0.0.1), and for a daemon run as a
subprocess its environment and ``wait_ready``."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import numpy as np

from mdcad.config import default_config
from mdcad.fusion.cloud import PointCloud
from mdcad.fusion.grouping import FrameGrouper
from mdcad.geometry import Camera
from mdcad.sensors.base import Frame, Source
from mdcad.server import protocol as P
from mdcad.server.daemon import Daemon, PipelineParts
from mdcad.tracker.pose import PoseEstimate

ROOT = Path(__file__).resolve().parents[1]


class SyntheticSource(Source):
    """TEST DOUBLE: a camera that yields blank 48x64 frames at ``rate`` Hz; ``fail_at`` frame
    numbers raise SourceError instead (to exercise reconnection)."""

    kind = "test-synthetic"

    def __init__(self, name, camera=None, rate=30.0, fail_at=(), **options):
        super().__init__(name, camera, **options)
        self.rate = rate
        self.fail_at = set(fail_at)
        self.n = 0
        self.opens = 0

    def open(self):
        self.opens += 1
        self._next = time.monotonic()
        self._online = True

    def read(self, timeout=1.0):
        from mdcad.errors import SourceError

        wait = self._next - time.monotonic()
        if wait > timeout:
            time.sleep(timeout)
            return None
        time.sleep(max(wait, 0))
        self._next += 1.0 / self.rate
        self.n += 1
        if self.n in self.fail_at:
            raise SourceError(self.name, "injected fault")
        now = time.monotonic()
        return Frame(self.name, self.n, now, now, float(self.n), np.zeros((48, 64), np.float32))

    def close(self):
        self._online = False


class DoubleTracker:
    """TEST DOUBLE: returns a fixed pose per cloud, after ``delay`` seconds."""

    def __init__(self, delay=0.0):
        self.delay = delay
        self.steps = 0

    def step(self, cloud):
        time.sleep(self.delay)
        self.steps += 1
        return PoseEstimate(cloud.seq, cloud.t, False, np.zeros(22), np.ones((14, 3)), 1.0, len(cloud))


def fake_fuse(group):
    """TEST DOUBLE of the fusion: an empty cloud carrying the group's times."""
    return PointCloud(
        np.zeros((0, 3), np.float32), np.zeros(0, np.uint8), group.t, group.seq, group.cameras, group.missing
    )


def fake_parts(n_cams=2, track_delay=0.0, fail_at=()) -> PipelineParts:
    cams = [Camera(f"c{i}", 64, 48, 50.0, 50.0, 32.0, 24.0) for i in range(n_cams)]
    sources = [SyntheticSource(c.name, c, fail_at=fail_at if i == 0 else ()) for i, c in enumerate(cams)]
    return PipelineParts(
        sources,
        {c.name: c for c in cams},
        FrameGrouper([c.name for c in cams]),
        fake_fuse,
        DoubleTracker(track_delay),
    )


def started(cfg=None, **kw) -> Daemon:
    d = Daemon(cfg or default_config(), host="127.0.0.1", port=0, **kw)
    d.start()
    return d


def subprocess_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def wait_ready(port: int, proc, timeout: float = 60.0, log=None) -> None:
    """Until the daemon answers a padded WATCH (it binds before the pipeline warms up).
    ``log()``: what to show if the daemon died meanwhile (default: the tail of its stderr)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(0.3)
    end = time.monotonic() + timeout
    if log is None:
        def log():
            return proc.stderr.read().decode(errors="replace")[-2000:]
    try:
        while time.monotonic() < end:
            assert proc.poll() is None, log()
            s.sendto(P.watch_request(), ("127.0.0.1", port))
            try:
                s.recvfrom(2048)
                return
            except (TimeoutError, ConnectionRefusedError):
                continue
        raise AssertionError("daemon did not answer")
    finally:
        s.close()
