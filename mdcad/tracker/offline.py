"""Offline tracking of a recording: frames -> groups -> fused clouds -> poses.

The same stages as the daemon, run as fast as the machine allows and deterministic:
frames are grouped on their capture time ``t`` (the recording's common clock) with the
live grouping rule, each group is fused into one cloud, and the tracker steps once per
cloud. :func:`iter_poses` streams, so a long recording never sits in memory.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from mdcad.fusion.cloud import PointCloud
from mdcad.fusion.fusion import Fusion, FusionConfig
from mdcad.fusion.grouping import FrameGroup, GroupingConfig, offline_groups
from mdcad.sensors.base import Frame
from mdcad.tracker.pose import PoseEstimate
from mdcad.tracker.tracker import Tracker

__all__ = ["iter_groups", "iter_poses", "prefetch", "StageTimes"]


def prefetch(items: Iterable, depth: int = 6) -> Iterator:
    """Iterate ``items`` on a background thread, ``depth`` items ahead.

    Decoding a recording's PNG or ONI frames releases the GIL, so it overlaps with
    tracking. An exception of the producer is re-raised here; closing the returned
    generator stops the producer."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def produce():
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        q.put((item, None), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put((done, None))
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            q.put((done, exc))

    th = threading.Thread(target=produce, name="mdcad-prefetch", daemon=True)
    th.start()
    try:
        while True:
            item, exc = q.get()
            if item is done:
                if exc is not None:
                    raise exc
                return
            yield item
    finally:
        stop.set()
        while th.is_alive():
            try:
                q.get_nowait()
            except queue.Empty:
                th.join(0.05)


def iter_groups(frames: Iterable[Frame], cameras: list[str],
                config: GroupingConfig | None = None) -> Iterator[FrameGroup]:  # fmt: skip
    """Stream the groups of time-ordered frames, using ``t`` as the clock
    (:func:`mdcad.fusion.grouping.offline_groups`: a group closes as soon as the stream
    passes its deadline, as live with no transport delay)."""
    return offline_groups(frames, cameras, config)


@dataclass
class StageTimes:
    """Accumulated seconds per stage and the number of frames.

    ``read``: waiting for the next input (decoding and grouping, and with ``overlapped``
    also fusion, when they are slower than tracking); ``fusion``: seconds spent fusing, on
    the fusion thread when ``overlapped`` (then not part of the loop's wall time);
    ``track``: tracker steps."""

    frames: int = 0
    read: float = 0.0
    fusion: float = 0.0
    track: float = 0.0
    overlapped: bool = False
    extra: dict = field(default_factory=dict)

    def per_frame_ms(self) -> dict[str, float]:
        n = max(self.frames, 1)
        return {k: round(1000.0 * getattr(self, k) / n, 3) for k in ("read", "fusion", "track")}


def iter_poses(recording, tracker: Tracker, fusion_config: FusionConfig | None = None,
               grouping: GroupingConfig | None = None, times: StageTimes | None = None,
               max_frames: int | None = None, overlap: bool = True,
               ) -> Iterator[tuple[PointCloud, PoseEstimate]]:  # fmt: skip
    """Track an opened offline recording (``mdcad.sensors.recorded.open_offline``).

    Yields ``(cloud, pose)`` per fused group. ``times`` (optional) accumulates per-stage
    seconds (see :class:`StageTimes`). With ``overlap`` (the default) frames are grouped
    and fused on a thread of their own, a few clouds ahead, while the tracker steps: as
    in the daemon, fusion then costs no tracking time on a machine with a core to spare.
    The clouds, and so the poses, are the same either way.
    """
    times = times if times is not None else StageTimes()
    times.overlapped = bool(overlap)
    fusion = Fusion(recording.cameras, fusion_config or FusionConfig())
    names = [c.name for c in recording.cameras]
    groups = iter_groups(prefetch(recording.frames()), names, grouping)

    def fused() -> Iterator[PointCloud]:
        for group in groups:
            t1 = time.perf_counter()
            cloud = fusion.fuse(group.frames, t=group.t, seq=group.seq, missing=group.missing)
            times.fusion += time.perf_counter() - t1
            yield cloud

    clouds = prefetch(fused(), depth=3) if overlap else fused()
    try:
        while max_frames is None or times.frames < max_frames:
            t0, fused_before = time.perf_counter(), times.fusion
            cloud = next(clouds, None)
            if cloud is None:
                return
            t2 = time.perf_counter()
            # without overlap the fusion ran in this wait: it is counted as fusion, not reading
            times.read += (t2 - t0) - (0.0 if overlap else times.fusion - fused_before)
            pose = tracker.step(cloud)
            times.track += time.perf_counter() - t2
            times.frames += 1
            yield cloud, pose
    finally:
        clouds.close()
        groups.close()
