"""The daemon's pipeline: capture -> group/fuse -> track -> publish, in threads with bounded queues.

::

    Source.read ──> CaptureWorker (one thread per camera, reconnects with backoff)
                      │ FrameGrouper.push  (bounded per camera, drops superseded/oldest frames, counts)
                      v
                    fuse thread:   FrameGrouper.get -> fuse(group) -> PointCloud
                      │ DropOldestQueue(track_queue)
                      v
                    track thread:  tracker.estimate(cloud) -> PoseEstimate, then tracker.finish()
                      │ DropOldestQueue(publish_queue)
                      v
                    publish thread: publish(pose)  (non-blocking sendto, see server.PoseServer)

Anytime tracking: a tracker with ``set_work`` gets, before each cloud, the work
(:class:`~mdcad.tracker.budget.Work`: particles, layers, points) that
:class:`~mdcad.tracker.budget.BudgetController` fits to the per-frame budget (``pipeline.budget_ms``,
one camera period by default) from the measured time of the frames before, so that it keeps camera
rate on a loaded machine; the configured tracker parameters are the ceiling. While the tracker's
step runs longer than a frame on a lost track (re-initialising), the groups that arrive meanwhile
are published at once as ``lost`` poses (no positions), so the stream keeps its rate.

The POSE contract: ``t`` (the capture time of the group's reference frame) strictly increases with
``seq``: a group whose ``t`` is not after the last tracked one is skipped (counted, ``drops.stale``).
A ``lost`` pose carries no positions. A track is published only once it is confident: after start
or a lost pose, its first ``confirm_frames`` poses (each not lost by the tracker's own check) go out
as ``lost``; the pose after them is the first with positions.

No stage ever blocks an earlier one: a put into a full queue drops the queue's **oldest** item
and counts it, so when tracking is slower than the cameras the tracker always gets the newest
cloud and latency stays bounded. Latency is measured from the capture host time (the earliest
``Frame.host_ts`` of the group, ``time.monotonic()``) to the end of each stage, the last being the
datagram sent.

Error policy: a camera fault (``SourceError``, or anything a source raises) is logged, the camera
is marked ``reconnecting`` and reopened with exponential backoff; the other cameras carry on.
A frame with the wrong shape, or a stamp that goes backwards, is rejected and counted; NaN or
negative depth readings become 0 (no reading). An exception in the fuse or track stage is logged
(rate-limited) and counted, and the frame is skipped; a stage that fails on every frame makes the
pipeline unhealthy, which stops the systemd watchdog pings so that systemd restarts the daemon.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mdcad.config import PipelineConfig
from mdcad.errors import MdcadError
from mdcad.fusion.cloud import PointCloud
from mdcad.sensors.base import Frame, Source
from mdcad.tracker.budget import BudgetController, Work
from mdcad.tracker.pose import PoseEstimate

__all__ = ["DropOldestQueue", "LatencyWindow", "CaptureWorker", "Pipeline", "STAGES"]

log = logging.getLogger("mdcad.pipeline")

#: Garbage frames in a row (skipped by fusion) after which STATUS shows a camera degraded.
GARBAGE_FRAMES = 3

#: Stage names, in order (keys of STATUS ``latency_ms`` and ``drops``).
STAGES = ("capture", "fuse", "track", "publish")


class DropOldestQueue:
    """A bounded FIFO whose :meth:`put` never blocks: when full, the oldest item is dropped and counted."""

    def __init__(self, maxsize: int, name: str = ""):
        if maxsize < 1:
            raise ValueError("maxsize must be >= 1")
        self.maxsize = maxsize
        self.name = name
        self.dropped = 0
        self.put_count = 0
        self._items: deque = deque()
        self._cond = threading.Condition(threading.Lock())
        self._closed = False
        self._waiting = 0  # consumers blocked in get()

    def put(self, item: Any) -> bool:
        """Append ``item``; returns False when an older item had to be dropped for it."""
        with self._cond:
            self.put_count += 1
            kept = True
            while len(self._items) >= self.maxsize:
                self._items.popleft()
                self.dropped += 1
                kept = False
            self._items.append(item)
            self._cond.notify()
            return kept

    def get(self, timeout: float | None = None) -> Any | None:
        """The oldest item, waiting up to ``timeout`` s; ``None`` on timeout or when closed."""
        with self._cond:
            if not self._items and not self._closed:
                self._waiting += 1
                self._cond.notify_all()  # wakes wait_for_consumer
                try:
                    self._cond.wait(timeout)
                finally:
                    self._waiting -= 1
            item = self._items.popleft() if self._items else None
            self._cond.notify_all()  # wakes wait_for_space
            return item

    def wait_for_consumer(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until a consumer is blocked in :meth:`get` on the empty
        queue; True when one is (an item put now is taken at once)."""
        with self._cond:
            if not (self._waiting and not self._items) and not self._closed:
                self._cond.wait(timeout)
            return bool(self._waiting and not self._items)

    def wait_for_space(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until the queue is not full; True when it is not."""
        with self._cond:
            if len(self._items) >= self.maxsize and not self._closed:
                self._cond.wait(timeout)
            return len(self._items) < self.maxsize

    def close(self) -> None:
        """Wake every waiting :meth:`get` (they return ``None`` once the queue is empty)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class LatencyWindow:
    """The last ``n`` latency samples (seconds); mean and percentiles in milliseconds."""

    def __init__(self, n: int = 600):
        self._v: deque[float] = deque(maxlen=n)
        self._lock = threading.Lock()

    def add(self, seconds: float) -> None:
        with self._lock:
            self._v.append(float(seconds))

    def values(self) -> np.ndarray:
        with self._lock:
            return np.asarray(self._v, dtype=np.float64)

    def mean_ms(self) -> float | None:
        v = self.values()
        return round(float(v.mean()) * 1e3, 2) if len(v) else None

    def percentile_ms(self, q: float) -> float | None:
        v = self.values()
        return round(float(np.percentile(v, q)) * 1e3, 2) if len(v) else None


class _Rate:
    """Events per second over the last ``n`` events (0 once none came for ``idle_s``)."""

    def __init__(self, n: int = 30):
        self._t: deque[float] = deque(maxlen=n)

    def tick(self, now: float) -> None:
        self._t.append(now)

    def hz(self, now: float, idle_s: float = 2.0) -> float:
        t = list(self._t)
        if len(t) < 2 or now - t[-1] > idle_s:
            return 0.0
        return round((len(t) - 1) / max(t[-1] - t[0], 1e-9), 2)


@dataclass
class CameraState:
    """What STATUS says about one camera."""

    state: str = "connecting"  # connecting | online | stalled | reconnecting | stopped
    frames: int = 0
    errors: int = 0
    reconnects: int = 0
    rejected: int = 0
    last_error: str = ""
    last_frame: float | None = None  # monotonic time of the last accepted frame
    last_t: float | None = None
    rate: _Rate = field(default_factory=_Rate)


class CaptureWorker(threading.Thread):
    """Reads one :class:`Source` in its own thread and hands each valid frame to ``sink``.

    ``sink`` must not block (the grouper's push). Never raises; see the module docstring for
    the fault policy. ``camera``: the rig camera, used to check the frame shape.
    """

    def __init__(
        self,
        source: Source,
        sink: Callable[[Frame], None],
        config: PipelineConfig,
        stop: threading.Event,
        camera=None,
    ):
        super().__init__(name=f"capture-{source.name}", daemon=True)
        self.source = source
        self.sink = sink
        self.config = config
        self.stop_event = stop
        self.camera = camera if camera is not None else source.camera
        self.cam = CameraState()
        self.beat = time.monotonic()
        self._lock = threading.Lock()
        self._opened = False

    # ------------------------------------------------------------------
    def _fault(self, what: str, exc: BaseException) -> None:
        with self._lock:
            self.cam.errors += 1
            repeated = self.cam.last_error == f"{what}: {exc}"[:160]
            self.cam.last_error = f"{what}: {exc}"[:160]
            self.cam.state = "reconnecting"
        if repeated and getattr(self.source, "quiet_repeats", False):  # a sensor node still away: logged once
            log.debug("camera %s: %s failed again: %s", self.source.name, what, exc)
        elif isinstance(exc, MdcadError):
            log.warning("camera %s: %s failed: %s", self.source.name, what, exc)
        else:
            log.error("camera %s: %s raised %s", self.source.name, what, exc.__class__.__name__, exc_info=exc)
        self._close()

    def _close(self) -> None:
        if self._opened:
            self._opened = False
            try:
                self.source.close()
            except Exception as exc:  # a failing close must not kill the worker
                log.warning("camera %s: close failed: %s", self.source.name, exc)

    def _backoff(self, delay: float) -> bool:
        """Sleep ``delay`` s before a reconnect, still beating (a camera that is away is not a hung
        thread); True when stopped meanwhile."""
        end = time.monotonic() + delay
        while True:
            self.beat = time.monotonic()
            left = end - self.beat
            if left <= 0:
                return False
            if self.stop_event.wait(min(left, 0.5)):
                return True

    def _check(self, frame: Frame) -> Frame | None:
        """Validate a frame; returns the (repaired) frame or None (rejected and counted)."""
        d = frame.depth_m
        cam = self.camera
        if getattr(frame, "points", None) is not None or getattr(frame, "skip", ""):
            cam = None  # a sensor node's cloud (or skip notice): no depth image to check
            d = np.zeros((0, 0), np.float32)
        if (
            not isinstance(d, np.ndarray)
            or d.ndim != 2
            or (cam is not None and d.shape != (cam.height, cam.width))
        ):
            reason = f"wrong depth shape {getattr(d, 'shape', None)}"
        elif not (np.isfinite(frame.t) and np.isfinite(frame.host_ts)):
            reason = "non-finite time stamp"
        elif self.cam.last_t is not None and frame.t <= self.cam.last_t:
            reason = f"time stamp went backwards ({frame.t:.6f} after {self.cam.last_t:.6f})"
        else:
            if cam is None and not d.size:
                return frame
            if d.dtype != np.float32:
                d = d.astype(np.float32)
            bad = ~np.isfinite(d) | (d < 0)
            if bad.any():
                d = np.where(bad, np.float32(0), d)
            if d is not frame.depth_m:
                frame = Frame(
                    frame.camera, frame.seq, frame.t, frame.host_ts, frame.device_ts, d, frame.labels
                )
            return frame
        with self._lock:
            self.cam.rejected += 1
        if self.cam.rejected in (1, 10, 100) or self.cam.rejected % 1000 == 0:
            log.warning(
                "camera %s: frame rejected (%s); %d so far", self.source.name, reason, self.cam.rejected
            )
        return None

    def _recover(self, what: str, exc: BaseException, delay: float) -> float | None:
        """A fault while ``what``: log and count it, wait ``delay`` (exponential backoff);
        returns the next delay, or None when the worker is told to stop meanwhile."""
        self._fault(what, exc)
        if self._backoff(delay):
            return None
        with self._lock:
            self.cam.reconnects += 1
        # a source that reconnects by itself (a sensor node) caps the delay: reopening it only looks again
        cap = getattr(self.source, "reconnect_max_s", None) or self.config.reconnect_max_s
        return min(delay * 2, cap, self.config.reconnect_max_s)

    def run(self) -> None:
        cfg = self.config
        delay = cfg.reconnect_initial_s
        stop = self.stop_event
        try:
            while not stop.is_set():
                self.beat = time.monotonic()
                if not self._opened:
                    try:
                        self.source.open()
                        self._opened = True
                        with self._lock:
                            self.cam.state = "connecting"
                            self.cam.last_t = None  # a reopened recording starts again at its t = 0
                        opened_at = time.monotonic()
                    except Exception as exc:
                        delay = self._recover("open", exc, delay)
                        if delay is None:
                            break
                        continue
                try:
                    frame = self.source.read(timeout=cfg.read_timeout_s)
                except Exception as exc:
                    delay = self._recover("read", exc, delay)
                    if delay is None:
                        break
                    continue
                now = time.monotonic()
                if frame is None:
                    last = self.cam.last_frame if self.cam.last_frame is not None else opened_at
                    if now - last > cfg.stall_s:
                        with self._lock:
                            if self.cam.state == "online":
                                log.warning("camera %s: no frames for %.1f s", self.source.name, now - last)
                            self.cam.state = "stalled"
                        if not self.source.online or now - last > 3 * cfg.stall_s:
                            silent = MdcadError(f"no frames for {now - last:.1f} s")
                            delay = self._recover("read", silent, delay)
                            if delay is None:
                                break
                    continue
                frame = self._check(frame)
                if frame is None:
                    # only invalid frames (e.g. a clock that restarted lower): a fault once it lasts
                    # 3 x stall_s, like no frames at all; the reopened source starts a new time line
                    last = self.cam.last_frame if self.cam.last_frame is not None else opened_at
                    if now - max(last, opened_at) > 3 * cfg.stall_s:
                        problem = MdcadError(f"only invalid frames for {now - last:.1f} s")
                        delay = self._recover("read", problem, delay)
                        if delay is None:
                            break
                    continue
                with self._lock:
                    if self.cam.state != "online":
                        log.info("camera %s: online", self.source.name)
                    self.cam.state = "online"
                    self.cam.frames += 1
                    self.cam.last_frame = now
                    self.cam.last_t = frame.t
                    self.cam.rate.tick(now)
                delay = cfg.reconnect_initial_s
                self.sink(frame)
        finally:
            self._close()
            with self._lock:
                self.cam.state = "stopped"

    def status(self, now: float) -> dict:
        with self._lock:
            c = self.cam
            st = c.state
            if st == "online" and c.last_frame is not None and now - c.last_frame > self.config.stall_s:
                st = "stalled"
            out = {
                "state": st,
                "fps": c.rate.hz(now, self.config.stall_s),
                "frames": c.frames,
                "errors": c.errors,
                "reconnects": c.reconnects,
                "rejected": c.rejected,
                "dropped": int(getattr(self.source.stats, "dropped", 0)),
            }
            if c.last_error:
                out["last_error"] = c.last_error
            return out


class _Stage(threading.Thread):
    """A stage loop: ``step()`` until stopped; counts and rate-limits the log of its failures."""

    def __init__(self, name: str, step: Callable[[], None], stop: threading.Event):
        super().__init__(name=name, daemon=True)
        self.step = step
        self.stop_event = stop
        self.beat = time.monotonic()
        self.errors = 0
        self.consecutive_errors = 0

    def run(self) -> None:
        while not self.stop_event.is_set():
            self.beat = time.monotonic()
            try:
                self.step()
                self.consecutive_errors = 0
            except Exception as exc:
                self.errors += 1
                self.consecutive_errors += 1
                if self.errors <= 3 or self.errors % 100 == 0:
                    log.error(
                        "%s stage failed (%d so far): %s",
                        self.name,
                        self.errors,
                        exc,
                        exc_info=not isinstance(exc, MdcadError),
                    )
                self.stop_event.wait(0.01)


class Pipeline:
    """The running pipeline.

    ``sources``: the camera sources (one capture thread each); ``cameras``: the rig's
    :class:`~mdcad.geometry.Camera` objects by name (shape checks; may be empty).
    ``grouper``: a :class:`~mdcad.fusion.grouping.FrameGrouper` over the source names.
    ``fuse(group) -> PointCloud``; ``tracker.estimate(cloud) -> PoseEstimate`` and
    ``tracker.finish()`` after the pose is queued for publishing (or ``tracker.step(cloud)``
    for a tracker without ``finish``);
    ``publish(pose) -> None`` (must not block). ``on_lost()``: called in the track thread when
    the track becomes lost. ``max_track_hz`` from the config throttles the tracker (0 = unlimited).
    """

    def __init__(
        self,
        sources: Sequence[Source],
        grouper,
        fuse: Callable[[Any], PointCloud],
        tracker,
        publish: Callable[[Any], None],
        config: PipelineConfig | None = None,
        cameras: dict | None = None,
        on_lost: Callable[[], None] | None = None,
    ):
        self.config = config or PipelineConfig()
        self.sources = list(sources)
        self.grouper = grouper
        self.fuse = fuse
        self.tracker = tracker
        self.publish = publish
        self.on_lost = on_lost
        self.stop_event = threading.Event()
        cams = cameras or {}
        self.workers = [
            CaptureWorker(s, grouper.push, self.config, self.stop_event, cams.get(s.name))
            for s in self.sources
        ]
        self.track_q = DropOldestQueue(self.config.track_queue, "track")
        self.publish_q = DropOldestQueue(self.config.publish_queue, "publish")
        self.latency = {s: LatencyWindow() for s in ("fuse", "track", "publish")}
        self.duration = {s: LatencyWindow() for s in ("fuse", "track", "finish", "publish")}
        self.group_span = LatencyWindow()  # first -> last frame of a group (host arrival)
        self.published = 0
        self.fuse_skipped = 0  # groups replaced by a newer one while the tracker was busy
        self.last_seq: int | None = None
        self.last_lost: bool | None = None
        self.last_success = {"fuse": None, "track": None, "publish": None}
        self.view = None  # a mdcad.view.scene.Scene when the live view is on (references only)
        self._rate = _Rate(60)
        self._next_track = 0.0
        self._was_lost = False
        self._warm = False
        self.started_at: float | None = None
        self.stale = 0  # groups skipped because their t was not after the last tracked one
        self.unconfirmed = 0  # tracked poses sent as lost while the track was being confirmed
        self.low_score = 0  # tracked poses sent as lost as too unsure (tracker.publish_score, fusion.confirm_moves)
        self.busy_lost = 0  # lost poses sent for groups that arrived during a long lost step
        self._last_t: float | None = None  # t of the last cloud handed to the tracker
        self._sent_t: float | None = None  # t of the last pose published
        self._confirmed = 0  # consecutive tracked (not lost) poses
        self._busy_lost = False  # the tracker is finishing a step on a lost track
        self.budget = self._make_budget()
        self.stages = [
            _Stage("fuse", self._fuse_step, self.stop_event),
            _Stage("track", self._track_step, self.stop_event),
            _Stage("publish", self._publish_step, self.stop_event),
        ]

    def _make_budget(self) -> BudgetController | None:
        """The work controller, for a tracker that takes its work (``set_work``)."""
        tcfg = getattr(self.tracker, "config", None)
        if not hasattr(self.tracker, "set_work") or tcfg is None:
            return None
        cfg = self.config
        ceiling = Work(int(tcfg.particles), int(tcfg.layers), int(tcfg.max_points))
        budget = cfg.budget_ms / 1e3 if cfg.budget_ms > 0 else 1.0 / float(tcfg.rate_hz)
        return BudgetController(ceiling, budget, cfg.min_particles, enabled=cfg.anytime)

    def _lost_pose(self, seq: int, t: float, reason: str) -> PoseEstimate:
        return PoseEstimate(int(seq), float(t), True, np.full(22, np.nan), np.full((14, 3), np.nan),
                            extra={"reason": reason})  # fmt: skip

    def _skip_groups(self, groups) -> None:
        """Groups replaced by a newer one before fusion: counted; while the tracker finishes a
        long step on a lost track (re-initialising), each is published as a lost pose."""
        for g in groups:  # each counted once: skipped, or published as a lost pose
            if self._busy_lost and (self._last_t is None or g.t > self._last_t):
                self._last_t = g.t
                self.busy_lost += 1
                self.publish_q.put((self._lost_pose(g.seq, g.t, "re-initialising"), self._group_host(g)))
            else:
                self.fuse_skipped += 1

    @staticmethod
    def _group_host(group) -> float:
        return min((f.host_ts for f in group.frames.values()), default=time.monotonic())

    # ------------------------------------------------------------------ stages
    def _fuse_step(self) -> None:
        group = self.grouper.get(timeout=0.1)
        if group is None:
            return
        if not self._warm:
            # At start, cameras come up one by one: a tracker initialised on the first camera's
            # one-sided view can lock onto a wrong pose, so wait (up to startup_wait_s) for all.
            waited = time.monotonic() - (self.started_at or 0.0)
            incomplete = len(group.frames) < len(self.workers)  # formed before the last camera came up
            if waited < self.config.startup_wait_s and (
                incomplete or any(w.cam.state != "online" for w in self.workers)
            ):
                self.fuse_skipped += 1
                return
            self._warm = True
        # Fuse only when the tracker has room for the cloud (just_in_time: only when it waits for
        # one): while it is busy, newer groups replace the one held here (the older is dropped and
        # counted), so no fusion work is wasted on clouds that would be dropped in front of the
        # tracker, and the tracker gets the newest frame; just in time, that frame has not aged in
        # the queue for a whole tracker step (latency), at the price of fusing in series with tracking.
        ready = self.track_q.wait_for_consumer if self.config.just_in_time else self.track_q.wait_for_space
        while not ready(0.005):
            if self.stop_event.is_set():
                return
            newer = self.grouper.poll() if hasattr(self.grouper, "poll") else []
            if newer:
                self._skip_groups([group, *newer[:-1]])  # the held group and all but the newest new one
                group = newer[-1]
        if self._last_t is not None and not group.t > self._last_t:
            self.stale += 1  # captured before a frame already tracked (t would go backwards)
            return
        self._last_t = group.t
        t0 = time.monotonic()
        cloud = self.fuse(group)
        if self.view is not None:
            self.view.offer_group(group)
        arrivals = [f.host_ts for f in group.frames.values()]
        host = min(arrivals, default=t0)
        cloud.host_ts = host
        cloud.extra["fuse_s"] = time.monotonic() - t0  # the budget counts fusion (in series) too
        if arrivals:
            self.group_span.add(max(arrivals) - host)
        now = time.monotonic()
        self.duration["fuse"].add(now - t0)
        self.latency["fuse"].add(now - host)
        self.last_success["fuse"] = now
        self.track_q.put(cloud)

    def _track_step(self) -> None:
        cloud = self.track_q.get(timeout=0.1)
        if cloud is None:
            return
        hz = self.config.max_track_hz
        if hz > 0:
            wait = self._next_track - time.monotonic()
            if wait > 0 and self.stop_event.wait(wait):
                return
            self._next_track = max(self._next_track + 1.0 / hz, time.monotonic())
        budget = self.budget
        level = None
        if budget is not None:
            level = budget.level
            self.tracker.set_work(budget.work)
        inits = getattr(self.tracker, "initialisations", 0)
        t0 = time.monotonic()
        # the pose goes out first; the rest of the step (tracker.finish: re-detection, the
        # walking-backwards check, re-initialisation) prepares the next frames and must not delay it
        finish = getattr(self.tracker, "finish", None)
        # a step on a track not yet confirmed (the first frames, an initialisation) goes out lost
        # whatever it finds: the groups arriving meanwhile go out lost at once (the stream's rate)
        self._busy_lost = self._confirmed < self.config.confirm_frames
        try:
            pose = self.tracker.estimate(cloud) if finish is not None else self.tracker.step(cloud)
        finally:
            self._busy_lost = False
        # a pose tracked but too unsure to publish (tracker.publish_score) is no lost track
        unsure = isinstance(pose, PoseEstimate) and pose.unsure
        self.low_score += bool(unsure)
        track_lost = pose.lost and not unsure
        if track_lost and not self._was_lost and self.on_lost is not None:
            self.on_lost()  # e.g. the fusion forgets where the person was, to pick them up afresh
        self._was_lost = bool(track_lost)
        now = time.monotonic()
        self.duration["track"].add(now - t0)
        self.latency["track"].add(now - cloud.host_ts)
        self.last_success["track"] = now
        self.publish_q.put((self._confirm(pose), cloud.host_ts))
        if self.view is not None:
            self.view.offer_pose(cloud, pose)
        end = now
        if finish is not None:
            # a lost track's finish re-initialises; after a pose too unsure to publish the track
            # goes on, and its finish is a tracked step's
            self._busy_lost = bool(track_lost)
            try:
                finish()
            finally:
                self._busy_lost = False
            end = time.monotonic()
            self.duration["finish"].add(end - now)
        # a step that searched from the frame alone (the first frame, a track re-initialised, a
        # heading race's search) did tens of tracked frames' work: the budget measures it as its
        # time divided by that work (AnytimeTracker.step_frames), or not at all where a tracker
        # does not say; taken for one frame's time it would cut the work for nothing
        frames = getattr(self.tracker, "step_frames", None)
        if frames is None and getattr(self.tracker, "initialisations", 0) != inits:
            level = None
        if budget is not None and level is not None:
            seconds = float(cloud.extra.get("fuse_s", 0.0)) + end - t0
            budget.observe(seconds / max(1.0, float(frames or 1.0)), level, len(cloud))

    def _confirm(self, pose):
        """The pose as published: a lost pose without positions, and a tracked one only once
        ``confirm_frames`` tracked poses in a row came before it (see the module docstring)."""
        if not isinstance(pose, PoseEstimate):
            return pose
        if pose.lost:
            self._confirmed = 0
        else:
            self._confirmed += 1
            if self._confirmed > self.config.confirm_frames:
                return pose
            self.unconfirmed += 1
            return dataclasses.replace(pose, lost=True, dof=np.full(22, np.nan),
                                       joints=np.full((14, 3), np.nan),
                                       extra={**pose.extra, "reason": "confirming"})  # fmt: skip
        return dataclasses.replace(pose, dof=np.full(22, np.nan), joints=np.full((14, 3), np.nan),
                                   extra={"reason": "track lost", **pose.extra})  # fmt: skip

    def _publish_step(self) -> None:
        item = self.publish_q.get(timeout=0.1)
        if item is None:
            return
        pose, host = item
        t0 = time.monotonic()
        if self.last_seq is not None and (
            int(pose.seq) <= self.last_seq or (self._sent_t is not None and not float(pose.t) > self._sent_t)
        ):
            self.stale += 1  # never out of order: t strictly increases with seq
            return
        extra = getattr(pose, "extra", None)
        if isinstance(extra, dict):  # the pose's age when it is sent: capture host time -> now
            extra["age_ms"] = round(1e3 * max(0.0, t0 - host), 2)
        self.publish(pose)
        now = time.monotonic()
        self.duration["publish"].add(now - t0)
        self.latency["publish"].add(now - host)
        self.last_success["publish"] = now
        self.published += 1
        self.last_seq = int(pose.seq)
        self._sent_t = float(pose.t)
        self.last_lost = bool(pose.lost)
        self._rate.tick(now)

    # ------------------------------------------------------------------ control
    def start(self) -> None:
        self.started_at = time.monotonic()
        for w in self.workers:
            w.start()
        for s in self.stages:
            s.start()

    def stop(self, timeout: float = 1.2) -> list[str]:
        """Stop every thread, waiting at most ``timeout`` s in all; returns the threads still running."""
        self.stop_event.set()
        self.track_q.close()
        self.publish_q.close()
        end = time.monotonic() + timeout
        for t in [*self.stages, *self.workers]:
            t.join(max(0.0, end - time.monotonic()))
        return [t.name for t in [*self.stages, *self.workers] if t.is_alive()]

    # ------------------------------------------------------------------ health
    def healthy(self, now: float | None = None) -> bool:
        """Every thread alive and looping, and no stage failing on every item."""
        now = time.monotonic() if now is None else now
        limit = self.config.watchdog_stall_s
        for t in [*self.stages, *self.workers]:
            if not t.is_alive() or now - t.beat > limit:
                return False
        return all(s.consecutive_errors < 50 for s in self.stages)

    def status(self, now: float | None = None) -> dict:
        """The pipeline part of STATUS (see ``docs/protocol.md``)."""
        now = time.monotonic() if now is None else now
        cams = self._camera_status(now)
        gstats = self.grouper.stats(now) if hasattr(self.grouper, "stats") else {}
        gsum = self.grouper.summary() if hasattr(self.grouper, "summary") else {}
        capture_drops = sum(int(s.get("dropped", 0)) + int(s.get("late", 0)) for s in gstats.values())
        lat: dict[str, float] = {}
        for s in ("fuse", "track", "publish"):
            m = self.latency[s].mean_ms()
            if m is not None:
                lat[s] = m
        p50, p99 = self.latency["publish"].percentile_ms(50), self.latency["publish"].percentile_ms(99)
        if p50 is not None:
            lat["p50"], lat["p99"] = p50, p99
        stage_ms = {s: self.duration[s].mean_ms() for s in self.duration}
        stage_ms = {s: v for s, v in stage_ms.items() if v is not None}
        # the tails, to see where a late pose lost its time
        lat99 = {s: self.latency[s].percentile_ms(99) for s in ("fuse", "track", "publish")}
        stage99 = {s: self.duration[s].percentile_ms(99) for s in self.duration}
        span = {"mean": self.group_span.mean_ms(), "p99": self.group_span.percentile_ms(99)}
        out: dict[str, Any] = {
            "fps": self._rate.hz(now),
            "cameras": cams,
            "latency_ms": lat,
            "stage_ms": stage_ms,
            "latency_p99_ms": {s: v for s, v in lat99.items() if v is not None},
            "stage_p99_ms": {s: v for s, v in stage99.items() if v is not None},
            "group_span_ms": {k: v for k, v in span.items() if v is not None},
            "drops": {
                "capture": capture_drops,
                "fuse": int(gsum.get("groups_dropped", 0)) + self.fuse_skipped,
                "track": self.track_q.dropped,
                "publish": self.publish_q.dropped,
                "stale": self.stale,
            },
            "stage_errors": {s.name: s.errors for s in self.stages},
            "published": self.published,
        }
        work = self._work_status()
        if work is not None:
            out["work"] = work
        if self.last_seq is not None:
            out["seq"] = self.last_seq
            out["lost"] = self.last_lost
        return out

    def _work_status(self) -> dict | None:
        """STATUS ``work``: what the tracker did in its last frame (``Tracker.work_done``:
        particles, layers, points), the level the budget chose and why it is reduced."""
        b = self.budget
        if b is None:
            return None
        out = b.status()
        done = getattr(self.tracker, "work_done", None)
        if isinstance(done, dict):
            out.update({k: int(done[k]) for k in ("particles", "layers", "points") if k in done})
        out["reduced"] = b.reduced
        out["unconfirmed"] = self.unconfirmed
        out["low_score"] = self.low_score
        out["busy_lost"] = self.busy_lost
        return out

    def _camera_status(self, now: float) -> dict[str, dict]:
        """Per-camera STATUS entries. A camera whose frames arrive but are garbage (all zero,
        NaN, no valid reading) is ``degraded`` although its source is online: fusion skips
        those frames and counts them."""
        cams = {w.source.name: w.status(now) for w in self.workers}
        for w in self.workers:  # a remote camera's node state (liveliness, clock) overrides its own
            health = getattr(w.source, "health", None)
            if callable(health) and w.source.name in cams:
                cams[w.source.name].update(health())
        fusion = getattr(self.fuse, "__self__", None)
        fstats = fusion.stats() if hasattr(fusion, "stats") else {}
        for name, fs in fstats.items():
            cam = cams.get(name)
            if cam is not None and cam["state"] == "online" and fs.get("skip_run", 0) >= GARBAGE_FRAMES:
                cam["state"] = "degraded"
                cam["garbage"] = fs.get("last_skip", "")
        return cams

    def degraded(self, now: float | None = None) -> bool:
        now = time.monotonic() if now is None else now
        return any(c["state"] != "online" for c in self._camera_status(now).values())
