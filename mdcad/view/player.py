"""``mdcad view REC``: a recording tracked frame by frame, shown on the live view's page, with
play, pause and step.

The player runs the offline pipeline (grouping, fusion and the tracker, as ``mdcad track``) in a
thread of its own and hands every frame group, cloud and pose to a
:class:`~mdcad.view.scene.Scene`. Playing paces the frames at the recording's own rate, or slower
when tracking is slower.
"""

from __future__ import annotations

import threading
import time

from mdcad.errors import MdcadError
from mdcad.view.scene import Scene

__all__ = ["Player", "ACTIONS"]

#: The control actions of ``/api/control``.
ACTIONS = ("play", "pause", "step")


class Player:
    """Plays ``recording`` (``mdcad.sensors.recorded.open_offline``) through ``tracker``.

    ``fusion`` and ``grouping``: their config sections (None = defaults). ``playing``: start
    playing (else paused on the first frame). ``on_frame(cloud, pose)``: called per frame.
    """

    def __init__(self, recording, tracker, fusion=None, grouping=None, playing: bool = True, on_frame=None):
        from mdcad.fusion.fusion import Fusion, FusionConfig
        from mdcad.tracker.offline import iter_groups, prefetch

        self.recording = recording
        self.tracker = tracker
        self.on_frame = on_frame
        self.fusion = Fusion(recording.cameras, fusion or FusionConfig())
        tracker.on_follow = self.fusion.follow
        names = [c.name for c in recording.cameras]
        self._groups = iter_groups(prefetch(recording.frames()), names, grouping)
        self.total = max(len(recording) // max(len(names), 1), 1)
        self.scene = Scene(self.status, tracker=tracker, always=True)
        self.frames = 0
        self.state = "playing" if playing else "paused"
        self.error = ""
        self._wake = threading.Condition()
        self._steps = 1 if not playing else 0  # paused: show the first frame
        self._stop = False
        self._rate = 0.0
        self._thread = threading.Thread(target=self._run, name="player", daemon=True)

    # ------------------------------------------------------------------ control
    def control(self, action: str) -> dict:
        """``play``, ``pause`` or ``step`` (one frame, then paused); returns :meth:`status`."""
        if action not in ACTIONS:
            raise MdcadError(f"unknown action {action!r} (known: {', '.join(ACTIONS)})")
        with self._wake:
            if self.state in ("finished", "failed"):
                return self.status()
            if action == "play":
                self.state = "playing"
            elif action == "pause":
                self.state = "paused"
            else:
                self.state = "paused"
                self._steps += 1
            self._wake.notify_all()
        return self.status()

    def status(self) -> dict:
        names = [c.name for c in self.recording.cameras]
        st = {
            "state": self.state,
            "frame": self.frames,
            "frames": self.total,
            "fps": round(self._rate, 2),
            "cameras": {n: {"state": "online", "frames": self.frames} for n in names},
        }
        lik = getattr(self.tracker, "lik", None)
        if lik is not None:
            st["likelihood"] = type(lik).__name__
        if self.error:
            st["error"] = self.error
        return st

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify_all()
        self._thread.join(5)

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until the recording is played to its end (True) or ``timeout`` s pass."""
        self._thread.join(timeout)
        return not self._thread.is_alive()

    # ------------------------------------------------------------------ the loop
    def _next(self) -> bool:
        """Wait until a frame may be shown; False when stopping."""
        with self._wake:
            while not self._stop and self.state == "paused" and self._steps == 0:
                self._wake.wait(0.5)
            if self._stop:
                return False
            if self._steps:
                self._steps -= 1
            return True

    def _run(self) -> None:
        period = None
        t_prev = None
        try:
            for group in self._groups:
                if not self._next():
                    return
                t0 = time.monotonic()
                cloud = self.fusion.fuse(group.frames, t=group.t, seq=group.seq, missing=group.missing)
                self.scene.offer_group(group)
                pose = self.tracker.step(cloud)
                self.scene.offer_pose(cloud, pose)
                self.frames += 1
                if self.on_frame is not None:
                    self.on_frame(cloud, pose)
                if t_prev is not None:
                    period = max(group.t - t_prev, 0.0)
                t_prev = group.t
                spent = time.monotonic() - t0
                if self.state == "playing" and period and spent < period:
                    time.sleep(period - spent)  # the recording's own rate
                self._rate = 1.0 / max(time.monotonic() - t0, 1e-6)
            with self._wake:
                self.state = "finished"
        except MdcadError as exc:
            self.error = str(exc)
            self.state = "failed"
        finally:
            self._groups.close()
