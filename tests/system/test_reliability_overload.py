"""Issue 7 item 5: tracking slower than the cameras. The real simulated rig, fusion and tracker run
in-process; the tracker is wrapped by :class:`SlowTracker`, which sleeps before every real step, so
it manages about 3 frames per second against 30 Hz cameras."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

from soak import Subscriber, gap_slack, policy_drops, window_gaps  # noqa: E402

from mdcad.config import parse_config  # noqa: E402
from mdcad.server.daemon import Daemon, build_pipeline  # noqa: E402
from mdcad.server.notify import Notifier  # noqa: E402

DELAY_S = 0.3


class SlowTracker:
    """The real tracker behind a sleep before each pose; records, for every cloud it is given, its
    seq, the newest group seq the grouper had made by then, and the cloud's age (s since its first
    frame arrived)."""

    def __init__(self, inner, grouper, delay: float):
        self.inner, self.grouper, self.delay = inner, grouper, delay
        self.taken: list[tuple[int, int, float, float]] = []

    def estimate(self, cloud):  # the daemon's call for a pose (then finish(), forwarded)
        t0 = time.monotonic()
        newest = self.grouper.summary()["groups"] - 1
        age = t0 - cloud.host_ts
        time.sleep(self.delay)
        pose = self.inner.estimate(cloud)
        self.taken.append((int(cloud.seq), newest, age, time.monotonic() - t0))
        return pose

    def step(self, cloud):
        pose = self.estimate(cloud)
        self.inner.finish()
        return pose

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_slow_tracker_drops_oldest_keeps_latency_bounded_and_counts():
    cfg = parse_config({"tracker": {"particles": 200, "max_points": 600}})
    parts = build_pipeline(cfg)
    slow = SlowTracker(parts.tracker, parts.grouper, DELAY_S)
    parts.tracker = slow
    d = Daemon(cfg, port=0, parts=parts, notifier=Notifier(""))
    d.start()
    sub = Subscriber(d.server.address[1])
    stop = threading.Event()
    try:
        sub.handshake(timeout=60.0)
        end = time.monotonic() + 90
        while sub.poses < 3:
            assert time.monotonic() < end
            sub.pump(0.2)
        th = threading.Thread(target=lambda: [sub.pump(0.1) for _ in iter(stop.is_set, True)], daemon=True)
        st0 = sub.status()
        th.start()
        time.sleep(8.0)
        end = time.monotonic() + 180  # a loaded machine tracks fewer frames in the 8 s
        while len(slow.taken) < 14 and time.monotonic() < end:
            time.sleep(0.2)
        stop.set()
        th.join(2.0)
        st1 = sub.status()
        pipe = d.pipeline
        summary = parts.grouper.summary()
    finally:
        stop.set()
        sub.close()
        d.stop()
    assert st0 is not None and st1 is not None
    taken = np.array(slow.taken[3:])
    # the tracker was the bottleneck: far fewer tracked than grouped
    assert len(taken) >= 10
    assert summary["groups"] > 3 * len(slow.taken)
    # newest first: the fusion holds the newest group while the tracker is busy and fuses it when the
    # tracker has room (track_queue 1), so a cloud waits at most one tracker step: it is at most one
    # step's worth of camera groups (30 Hz) behind the newest, never an old backlog; its seq only grows
    assert np.all(np.diff(taken[:, 0]) > 0)
    behind = taken[1:, 1] - taken[1:, 0]
    step = taken[:-1, 3]  # the previous step: how long this cloud waited in the queue
    assert np.all(behind <= 30.0 * (step + 0.5)), np.c_[behind, step]
    # latency bounded: a cloud's age when tracked is one tracker step plus a fusion, and does not
    # grow over the run
    age = taken[1:, 2]
    assert np.all(age <= step + 0.6), np.c_[age, step]
    q = max(len(age) // 4, 2)
    assert age[-q:].mean() < age[:q].mean() + 0.3
    lat = st1["latency_ms"]
    assert lat["p99"] < 1000 * (taken[:, 3].max() + 2.5), lat  # one (slow) step and a fusion, not a backlog
    # the groups that were never tracked are counted in STATUS: dropped (fuse, track, stale) or, while
    # the tracker was busy on a track not yet confirmed, sent at once as lost poses (published)
    drops = policy_drops(st0, st1)
    d1 = st1["drops"]
    untracked_counted = d1["fuse"] + d1["track"] + d1["stale"] + (pipe.published - len(slow.taken))
    assert untracked_counted > 3 * (len(slow.taken) // 2), (d1, pipe.published, len(slow.taken))
    # accounting: every group made was published, dropped, failed, or is still in flight
    made = summary["groups"]
    d1 = st1["drops"]
    accounted = (pipe.published + d1["fuse"] + d1["track"] + d1["publish"] + d1["stale"]
                 + sum(st1["stage_errors"].values()))  # fmt: skip
    assert 0 <= made - accounted <= 5 + 0.05 * made, (made, accounted, d1)
    # the subscriber's seq gaps (over the seq window of the two STATUS objects) are counted drops;
    # the counters may be ahead by the groups skipped after the window's last POSE (one tracker step)
    gaps = window_gaps(sub.seqs, st0.get("seq"), st1.get("seq"))
    assert gaps is not None and gaps > 0
    assert gaps <= drops["total"] + gap_slack(sub.seqs, st0.get("seq"), st1.get("seq")), (gaps, drops)
    assert drops["total"] - gaps <= 30.0 * (taken[:, 3].max() + 0.5), (gaps, drops)
    print(
        f"\noverload: {made} groups, {len(slow.taken)} tracked, drops {d1}, "
        f"median cloud age {1e3 * np.median(age):.0f} ms, p99 latency {lat['p99']:.0f} ms, "
        f"seq gaps {gaps} vs counted {drops['total']}"
    )
