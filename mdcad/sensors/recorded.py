"""Recorded cameras: the ``recording`` source (one camera of a v1 directory, paced in real time)
and the offline reader :func:`open_offline` that ``mdcad track`` uses for v1 and ONI recordings.

ONI recording layout (written by ``mdcad record --format oni``)::

    REC/rig.yaml          same format as recording format v1
    REC/<cam>.oni         one ONI file per camera (depth, 16zT, timestamps in integer us)
    REC/subject.yaml      optional, as in v1
    REC/groundtruth.csv   optional, as in v1

Capture time ``t`` (s) <-> ONI timestamp: ``us = round(t * 1e6)``, ``t = us / 1e6``
(:func:`mdcad.formats.oni.seconds_to_us`), exact for times with microsecond resolution.
"""

from __future__ import annotations

import heapq
import logging
import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from mdcad.errors import ConfigError, RecordingError, SourceError
from mdcad.formats import recording_format
from mdcad.formats.v1 import GroundTruth, Recording, load_rig, read_groundtruth
from mdcad.geometry import Camera
from mdcad.sensors.base import Frame, FrameChecker, Source, register

#: Replay clocks of the recordings being played in real time: (path, speed) -> monotonic start.
_CLOCKS: dict[tuple[str, float], float] = {}
_CLOCKS_LOCK = threading.Lock()

__all__ = [
    "RecordedSource",
    "OfflineRecording",
    "open_offline",
    "set_replay_start",
]

log = logging.getLogger("mdcad.sensors.recorded")


def _bool_option(name: str, options: dict, key: str, default: bool) -> bool:
    v = options.get(key, default)
    if not isinstance(v, bool):
        raise SourceError(name, f"option {key!r} must be true or false, got {v!r}")
    return v


@register
class RecordedSource(Source):
    """Source kind ``recording``: one camera of a recording format v1 directory.

    Options: ``path`` (the recording directory, required), ``camera`` (its camera name; default
    the source's name), ``realtime`` (pace frames by their capture times, default true),
    ``speed`` (pacing factor, default 1.0), ``loop`` (start over at the end, with times shifted
    so they keep increasing; default false). Without ``loop`` the end of the recording raises
    :class:`SourceError` ("end of recording") and a later :meth:`open` plays it again.
    The cameras of one recording played in real time share one replay clock (started by
    the first to open; the others, and a reopened one, join it at the frame then due), so
    they keep the phases they were recorded with.

    Frames carry ``t`` = the recorded capture time (plus the loop offset), ``device_ts`` = the
    same, ``host_ts`` = ``time.monotonic()`` when delivered, and the recorded labels if any.
    """

    kind = "recording"

    def __init__(self, name: str, camera: Camera | None = None, **options):
        super().__init__(name, camera, **options)
        self._rec: Recording | None = None
        self._i = 0
        self._checker: FrameChecker | None = None

    def open(self) -> None:
        self.close()
        path = self.options.get("path")
        if not path:
            raise SourceError(self.name, "option 'path' (recording directory) is required")
        cam = str(self.options.get("camera", self.name))
        try:
            self._speed = float(self.options.get("speed", 1.0))
        except (TypeError, ValueError):
            raise SourceError(
                self.name, f"option 'speed' must be a number, got {self.options.get('speed')!r}"
            ) from None
        if not self._speed > 0:
            raise SourceError(self.name, "option 'speed' must be > 0")
        self._realtime = _bool_option(self.name, self.options, "realtime", True)
        self._loop = _bool_option(self.name, self.options, "loop", False)
        try:
            rec = Recording(path)
        except RecordingError as exc:
            self._fault(f"cannot open recording: {exc}")
        except ConfigError as exc:  # rig.yaml is wrong
            self._fault(f"cannot open recording {path}: {exc}")
        if cam not in rec.frames:
            raise SourceError(
                self.name, f"recording {path} has no camera {cam!r} (cameras: {', '.join(rec.frames)})"
            )
        if not rec.frames[cam]:
            raise SourceError(self.name, f"camera {cam!r} of {path} has no frames")
        c = rec.camera(cam)
        if self.camera is not None and (self.camera.width, self.camera.height) != (c.width, c.height):
            raise SourceError(
                self.name,
                f"camera {cam!r} of {path} is {c.width}x{c.height}, "
                f"the rig says {self.camera.width}x{self.camera.height}",
            )
        self._rec, self._cam = rec, cam
        self._checker = FrameChecker(
            self.name,
            self.stats,
            (c.height, c.width),
            reject_empty=_bool_option(self.name, self.options, "reject_empty", True),
        )
        self._i = 0
        self._offset = 0.0
        # one clock for the recording's cameras: each keeps its recorded phase to the others
        self._t0 = min(e[0].t for e in rec.frames.values() if e)
        self._start = time.monotonic()
        if self._realtime:
            self._join_clock(path, rec)
        self._online = True

    def _join_clock(self, path, rec: Recording) -> None:
        """Pace by the recording's shared replay clock: the first of its sources to open
        starts it; a source that opens while it runs (the other cameras, a reopened one)
        joins it at the frame now due, so the cameras keep the phases they were recorded
        with; a frame due less than half a frame period before the source opens is still
        delivered, so that cameras opened together start at their first frames. A clock past
        the end of a recording that does not loop is started afresh."""
        key = (str(Path(path).resolve()), self._speed)
        end = max(e[-1].t for e in rec.frames.values() if e) - self._t0
        times = np.array([e.t for e in rec.frames[self._cam]])
        with _CLOCKS_LOCK:
            now = time.monotonic()
            start = _CLOCKS.get(key)
            if start is not None and (self._loop or (now - start) * self._speed <= end):
                t_now = self._t0 + (now - start) * self._speed
                offset = 0.0
                if self._loop and len(times) > 1:
                    span = times[-1] - times[0]
                    lap = span + span / (len(times) - 1)  # as read() shifts a loop
                    offset = max(0.0, math.floor((t_now - times[0]) / lap)) * lap
                    if t_now > times[-1] + offset:
                        offset += lap
                # a frame due less than half a period ago is still delivered (late by that much):
                # cameras opened together all start at their first frame, whichever opened first
                grace = 0.5 * (times[-1] - times[0]) / (len(times) - 1) if len(times) > 1 else 0.0
                i = int(np.searchsorted(times + offset, t_now - grace))
                if i < len(times):  # frames of this camera are still to come: join
                    self._start, self._i, self._offset = start, i, offset
                    return
            _CLOCKS[key] = self._start = now

    def _fault(self, problem: str):
        self.stats.errors += 1
        self.stats.last_error = problem
        self._online = False
        self._rec = None
        raise SourceError(self.name, problem)

    def read(self, timeout: float = 1.0) -> Frame | None:
        if self._rec is None:
            raise SourceError(self.name, "source is not open")
        entries = self._rec.frames[self._cam]
        if self._i >= len(entries):
            if not self._loop:
                self._fault(f"end of recording after {len(entries)} frames")
            span = entries[-1].t - entries[0].t
            period = span / (len(entries) - 1) if len(entries) > 1 else 1.0 / 30
            self._offset += span + period
            self._i = 0
        entry = entries[self._i]
        t = entry.t + self._offset
        if self._realtime:
            due = self._start + (t - self._t0) / self._speed
            wait = due - time.monotonic()
            if wait > timeout:
                time.sleep(max(timeout, 0.0))
                return None
            if wait > 0:
                time.sleep(wait)
        try:
            depth = self._rec.read_depth_m(self._cam, self._i)
            labels = self._rec.read_labels(self._cam, self._i)
        except RecordingError as exc:
            self._i += 1
            self.stats.errors += 1
            self.stats.last_error = str(exc)
            raise SourceError(self.name, f"frame {self._i - 1}: {exc}") from None
        seq = self._i
        self._i += 1
        depth = self._checker.check(depth, t, seq)
        if depth is None:
            return None
        self._online = True
        return Frame(self.name, seq, t, time.monotonic(), t, depth, labels)

    def close(self) -> None:
        self._rec = None
        self._online = False


# --------------------------------------------------------------------------- offline reader
def set_replay_start(path: str | Path, speed: float, start: float) -> None:
    """Start the replay clock of recording ``path`` played at ``speed`` at ``start``
    (``time.monotonic()`` of its first frame; may lie in the past or the future), so that
    processes that agree on ``start`` play the same instant at the same time (sensor nodes)."""
    with _CLOCKS_LOCK:
        _CLOCKS[(str(Path(path).resolve()), float(speed))] = float(start)


class OfflineRecording:
    """A v1 or ONI recording opened for offline tracking (see :func:`open_offline`).

    ``cameras``: list of :class:`Camera`; ``subject``: BodyDimensions or None; ``groundtruth``:
    GroundTruth or None; ``format``: "v1" or "oni"; ``decoder``: how frames are read
    ("png" for v1; "openni2" = OpenNI2's player in manual lock-step mode, or "onifile" = mdcad's
    own decoder); ``len()``: total number of frames over all cameras.
    """

    def __init__(self, path: str | Path, cameras: list[str] | None = None, decoder: str = "auto"):
        from mdcad.model.subject import BodyDimensions

        self.path = Path(path)
        self.format = recording_format(self.path)
        all_cams = load_rig(self.path / "rig.yaml")
        by_name = {c.name: c for c in all_cams}
        if cameras:
            unknown = [n for n in cameras if n not in by_name]
            if unknown:
                raise RecordingError(
                    str(self.path),
                    f"unknown camera(s) {', '.join(map(repr, unknown))} (cameras: {', '.join(by_name)})",
                )
            if len(set(cameras)) != len(cameras):
                raise RecordingError(str(self.path), f"camera names repeated in {list(cameras)}")
            self.cameras: list[Camera] = [by_name[n] for n in cameras]
        else:
            self.cameras = list(all_cams)
        self._v1: Recording | None = None
        self._oni: dict = {}
        if self.format == "v1":
            self._v1 = Recording(self.path)
            self.subject = self._v1.subject
            self.groundtruth: GroundTruth | None = self._v1.groundtruth
            self._times = {c.name: [e.t for e in self._v1.frames[c.name]] for c in self.cameras}
            self.decoder = "png"
        else:
            from mdcad.formats.oni import read_oni, us_to_seconds

            subj = self.path / "subject.yaml"
            self.subject = BodyDimensions.from_yaml(subj) if subj.is_file() else None
            gt = self.path / "groundtruth.csv"
            self.groundtruth = read_groundtruth(gt) if gt.is_file() else None
            self._times = {}
            for c in self.cameras:
                f = read_oni(self.path / f"{c.name}.oni")
                node = f.check_playable()
                if (node.width, node.height) != (c.width, c.height):
                    raise RecordingError(
                        str(f.path),
                        f"stream is {node.width}x{node.height}, rig.yaml says {c.width}x{c.height}",
                    )
                ts = [r.ts_us for r in node.frames]
                if any(b < a for a, b in zip(ts, ts[1:], strict=False)):
                    raise RecordingError(str(f.path), "frame timestamps go backwards")
                self._oni[c.name] = (f, node)
                self._times[c.name] = [us_to_seconds(t) for t in ts]
            self.decoder = self._choose_decoder(decoder)
        log.info(
            "offline recording %s: format %s, %d cameras, %d frames, decoder %s",
            self.path,
            self.format,
            len(self.cameras),
            len(self),
            self.decoder,
        )

    @staticmethod
    def _choose_decoder(decoder: str) -> str:
        if decoder not in ("auto", "openni2", "onifile"):
            raise ValueError(f"decoder must be auto, openni2 or onifile, got {decoder!r}")
        if decoder != "auto":
            return decoder
        import importlib.util

        from mdcad.sensors.openni2 import find_library_dir

        has_binding = importlib.util.find_spec("openni") is not None
        return "openni2" if has_binding and find_library_dir() is not None else "onifile"

    def __len__(self) -> int:
        return sum(len(v) for v in self._times.values())

    def times(self, camera: str) -> list[float]:
        """Capture times (s) of one camera's frames."""
        return list(self._times[camera])

    def frames(self) -> Iterator[Frame]:
        """All frames of the selected cameras in capture-time order (ties: camera order).

        Each :class:`Frame` has ``t`` = ``device_ts`` = ``host_ts`` = the capture time, ``seq`` =
        the frame's index within its camera, ``depth_m`` ``(h, w)`` float32 metres.
        """
        heads = []
        iters = {}
        for ci, c in enumerate(self.cameras):
            it = self._camera_frames(c)
            iters[c.name] = it
            first = next(it, None)
            if first is not None:
                heads.append((first.t, ci, first.seq, first))
        heapq.heapify(heads)
        try:
            while heads:
                _t, ci, _s, fr = heapq.heappop(heads)
                yield fr
                nxt = next(iters[fr.camera], None)
                if nxt is not None:
                    heapq.heappush(heads, (nxt.t, ci, nxt.seq, nxt))
        finally:
            for it in iters.values():
                it.close()

    def _camera_frames(self, cam: Camera) -> Iterator[Frame]:
        name = cam.name
        times = self._times[name]
        scale = np.float32(cam.depth_scale)
        if self.format == "v1":
            for i, t in enumerate(times):
                depth = self._v1.read_depth_m(name, i)
                yield Frame(name, i, t, t, t, depth, self._v1.read_labels(name, i))
            return
        f, node = self._oni[name]
        if self.decoder == "onifile":
            for i, t in enumerate(times):
                _ts, raw = f.read_depth(node, i)
                yield Frame(name, i, t, t, t, raw.astype(np.float32) * scale)
            return
        from mdcad.sensors.oni import LockstepPlayer

        player = LockstepPlayer(f.path, expected_frames=len(times))
        try:
            for i, (ts_us, _index, raw) in enumerate(player):
                t = times[i]
                if ts_us != node.frames[i].ts_us:
                    raise RecordingError(
                        str(f.path),
                        f"OpenNI2 delivered frame {i} with stamp {ts_us} us, "
                        f"the file says {node.frames[i].ts_us} us",
                    )
                yield Frame(name, i, t, t, t, raw.astype(np.float32) * scale)
        finally:
            player.close()


def open_offline(
    path: str | Path, cameras: list[str] | None = None, decoder: str = "auto"
) -> OfflineRecording:
    """Open a v1 directory or an ONI directory (rig.yaml + ``<cam>.oni``) for offline tracking.

    ``cameras``: names to use, in this order (None = all of rig.yaml); an unknown name raises
    :class:`RecordingError`. ``decoder`` (ONI only): "auto" (OpenNI2's player when libOpenNI2 is
    found, else mdcad's decoder), "openni2" or "onifile"; both give identical frames.
    """
    return OfflineRecording(path, cameras, decoder)
