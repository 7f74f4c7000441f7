"""Offline tracking of a recording: frames -> groups -> fused clouds -> poses.

The same stages as the daemon, run as fast as the machine allows and deterministic:
frames are grouped on their capture time ``t`` (the recording's common clock) with the
live grouping rule, each group is fused into one cloud, and the tracker steps once per
cloud. :func:`iter_poses` streams, so a long recording never sits in memory.
"""

from __future__ import annotations

import json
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

__all__ = [
    "iter_groups",
    "iter_poses",
    "prefetch",
    "StageTimes",
    "offline_configs",
    "track_to_file",
    "TrackRun",
]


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


class FollowHints:
    """The tracker's follow hints (``Tracker.on_follow``: it took another person-shaped cluster
    than the one the fusion sent first) handed to the fusion at a fixed delay of ``lag`` groups:
    the fusion runs ahead of the tracker on its own thread, and a hint given while tracking
    group i reaches the fusion of group i + ``lag`` whatever the threads' timing, so an
    offline run repeats exactly. The fusion of group j waits until group j - ``lag`` is
    tracked (``lag`` is more than the clouds fused ahead, so it rarely waits)."""

    def __init__(self, lag: int = 5):
        self.lag = int(lag)
        self.step = 0  # the group being tracked
        self._hints: dict[int, object] = {}
        self._done = -1
        self._closed = False
        self._cond = threading.Condition()

    def post(self, centroid) -> None:
        with self._cond:
            self._hints[self.step] = centroid

    def done(self, index: int) -> None:
        with self._cond:
            self._done = index
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def take(self, index: int):
        """The latest hint given while tracking group ``index - lag`` or before, not taken yet."""
        want = index - self.lag
        if want < 0:
            return None
        with self._cond:
            while self._done < want and not self._closed:
                self._cond.wait(0.1)
            ready = [k for k in self._hints if k <= want]
            hint = self._hints[max(ready)] if ready else None
            for k in ready:
                del self._hints[k]
            return hint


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
               max_frames: int | None = None, overlap: bool = True, stride: int = 1,
               ) -> Iterator[tuple[PointCloud, PoseEstimate]]:  # fmt: skip
    """Track an opened offline recording (``mdcad.sensors.recorded.open_offline``).

    Yields ``(cloud, pose)`` per fused group. ``times`` (optional) accumulates per-stage
    seconds (see :class:`StageTimes`). With ``overlap`` (the default) frames are grouped
    and fused on a thread of their own, a few clouds ahead, while the tracker steps: as
    in the daemon, fusion then costs no tracking time on a machine with a core to spare.
    The clouds, and so the poses, are the same either way. ``stride`` k: only every k-th group is
    fused and tracked (the frames a tracker slower than the cameras gets, as in ``mdcad run``
    under load).
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    times = times if times is not None else StageTimes()
    times.overlapped = bool(overlap)
    fusion = Fusion(recording.cameras, fusion_config or FusionConfig())
    names = [c.name for c in recording.cameras]
    groups = iter_groups(prefetch(recording.frames()), names, grouping)
    hints = FollowHints()
    tracker.on_follow = hints.post

    def fused() -> Iterator[PointCloud]:
        fused_n = 0  # the clouds fused, the index the tracker's steps count in (FollowHints)
        for i, group in enumerate(groups):
            if i % stride:
                continue
            hint = hints.take(fused_n)
            fused_n += 1
            if hint is not None:
                fusion.follow(hint)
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
            hints.step = times.frames
            pose = tracker.step(cloud)
            hints.done(times.frames)
            times.track += time.perf_counter() - t2
            times.frames += 1
            yield cloud, pose
    finally:
        hints.close()
        clouds.close()
        groups.close()


def offline_configs(cfg=None, particles: int | None = None, seed: int | None = None,
                    device: str | None = None):  # fmt: skip
    """The ``(TrackerConfig, FusionConfig, GroupingConfig)`` of an offline run: the sections of
    ``cfg`` (a loaded :class:`~mdcad.config.Config`, or None), the defaults where it has none, and
    the tracker's ``particles``, ``seed`` and ``device`` replaced where given (not None)."""
    from dataclasses import replace

    from mdcad.tracker.config import TrackerConfig

    tcfg = (cfg.tracker if cfg and cfg.tracker else None) or TrackerConfig()
    given = (("particles", particles), ("seed", seed), ("device", device))
    overrides = {k: v for k, v in given if v is not None}
    if overrides:
        tcfg = replace(tcfg, **overrides)
    fcfg = (cfg.fusion if cfg and cfg.fusion else None) or FusionConfig()
    gcfg = (cfg.grouping if cfg and cfg.grouping else None) or GroupingConfig()
    return tcfg, fcfg, gcfg


@dataclass
class TrackRun:
    """What :func:`track_to_file` did: ``written`` poses written (``lost`` of them lost,
    ``low_score`` of those tracked but too unsure: ``tracker.publish_score``) in
    ``elapsed_s`` seconds, ``write_s`` of them writing; ``interrupted``: stopped by Ctrl-C (the
    frames done are kept, or nothing is written when there were none); ``times``: per stage."""

    written: int = 0
    lost: int = 0
    low_score: int = 0
    elapsed_s: float = 0.0
    write_s: float = 0.0
    interrupted: bool = False
    times: StageTimes = field(default_factory=StageTimes)


def track_to_file(recording, tracker: Tracker, out, exports, fusion_config: FusionConfig | None = None,
                  grouping: GroupingConfig | None = None, max_frames: int | None = None,
                  progress=None) -> TrackRun:  # fmt: skip
    """Track ``recording`` and write one POSE object (protocol v1) per fused frame to ``out`` (an
    :class:`~mdcad.outputs.OutputFile`), each frame also to ``exports`` (``TrackExports``) when
    active. ``progress(i, elapsed_s, lost)`` is called every 5 frames.

    ``out`` is committed when tracking ends or is interrupted (KeyboardInterrupt: the poses of
    the frames done are kept); it and ``exports`` are discarded on any other exception (raised
    again) and on an interrupt before the first pose. ``exports`` are left open for the caller."""
    run = TrackRun()
    t_start = time.perf_counter()
    frames = iter_poses(recording, tracker, fusion_config, grouping, run.times, max_frames)
    try:
        fh = out.open("w")
        for i, (cloud, pose) in enumerate(frames, 1):
            tw = time.perf_counter()
            fh.write(json.dumps(pose.to_message(), separators=(",", ":")) + "\n")
            run.written += 1  # poses written (an interrupt may come between a frame and its line)
            run.write_s += time.perf_counter() - tw
            run.lost += bool(pose.lost)
            run.low_score += pose.unsure
            if exports.active:
                exports.add(cloud, pose, tracker.dims, tracker.shape)
            if progress is not None and i % 5 == 0:
                progress(i, time.perf_counter() - t_start, run.lost)
    except KeyboardInterrupt:
        run.interrupted = True  # the frames done are kept: their poses and exports are written
    except BaseException:
        out.discard()
        exports.discard()
        raise
    finally:
        frames.close()
    run.elapsed_s = time.perf_counter() - t_start
    if run.interrupted and run.written == 0:
        out.discard()
        exports.discard()
        return run
    out.commit()
    return run
