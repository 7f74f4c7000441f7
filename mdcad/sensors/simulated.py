"""Source kind ``simulated``: one camera of a :class:`~mdcad.sim.rig.SimulatedRig`, in real time.

Several sources of one rig share the rig's motion and its common clock (started by the first
source that opens, ``t = 0`` at that instant). Each source delivers its camera's frames at the
camera's own capture times (``phase + k * period + jitter``, about 30 Hz, unsynchronised
between cameras), paced by ``time.monotonic()``. A reader that falls behind skips to the
newest frame that is due; the skipped frames are counted in ``stats.dropped``. The motion
loops forever.

Frames carry ``t`` = capture time on the rig's common clock (s), ``host_ts`` =
``time.monotonic()`` on delivery, ``device_ts`` = the capture time on the camera's own clock
(``t`` plus a per-camera offset), ``labels`` = the true person mask.

Two ways to make them::

    rig = SimulatedRig(cameras=2, motion="procedural-walk", seed=0)
    sources = rig_sources(rig)                                # shares this rig object
    # or through the registry (sources with equal cameras/motion/seed/rate_hz share one rig):
    src = mdcad.sensors.base.create("simulated", "k0", None, motion="circle-walk", seed=3)

Options: ``motion`` (name or .bvh path; default the simulator's default), ``seed`` (int, 0),
``cameras`` (number of cameras of the rig, 2), ``rate_hz`` (camera rate, 30), ``play`` (the
rig camera this source plays; default the source's name), ``rig`` (a SimulatedRig to join),
``process`` (bool, default False: render in a child process of its own, see below),
``priority`` (``camera``, the default, or ``idle``: the renderer process's scheduling, see below),
``fallback`` (bool, default True at ``idle`` priority, else False: with ``process``, a frame the
renderer has not drawn a frame period after it is due is drawn in this process instead, counted
in ``rendered_here``).

**Rendering in a child process** (``process=True``, what the daemon uses): ray casting two
640x480 cameras and the sensor model at 30 Hz costs about half a core of NumPy in the
rendering thread, which in the daemon's process competes with the tracker for the
interpreter. With ``process`` each source starts one renderer process (``spawn``) that
builds the same rig (same seed, motion, timing and noise streams, so while the reader keeps
up the frames are identical, tested) and renders its camera on request into shared memory; the source
keeps the pacing and the stamps. Like a real camera's driver, the frames then cost the
daemon a copy. A renderer that dies or stops answering is a camera fault (``SourceError``);
reopening the source starts a new one.

The renderer works **one frame ahead**: as soon as a frame is handed over, the next one (whose
capture time the rig's clock already knows) is requested and drawn meanwhile; rendering each
frame at the moment it is due instead took a core from the tracker's kernels at the worst moment
and delayed each frame by its rendering time (5-8 ms, varying). The frame is still handed over no
earlier than its capture time, and ``host_ts`` is stamped then: a renderer that falls behind
delays the frame, and the stamps say so. A reader that skips frames gets the newest due frame
rendered on demand (the one rendered ahead is discarded). The renderer starts (imports, the rig)
at the source's priority, then takes its own:

- ``camera`` (the default): ``RENDERER_CAMERA_NICE`` (5 nice levels) above the process that
  started it, where the system allows it (root, ``CAP_SYS_NICE``, an ``RLIMIT_NICE`` that permits
  it; else at that process's priority). A real camera's frames come from its own hardware
  whatever else the machine runs: a competing load (a game's busy cores) slows the daemon, not
  its cameras. Without ``fallback`` a late renderer delays its frame; one silent for
  ``RENDERER_FRAME_S`` is a camera fault.
- ``idle``: ``SCHED_IDLE`` (``RENDERER_NICE`` where that is refused), in the time the tracker
  leaves idle. It then gets almost no time on a loaded machine (other processes keep every core
  busy): with ``fallback`` (its default) a frame it has not drawn a frame period after it is due
  is drawn in the source's own process, at the source's priority, where it holds the interpreter
  the tracker needs (the renderer finishes its frame meanwhile, and is asked again once it has).

A renderer that ends is a camera fault at either priority.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from multiprocessing import shared_memory

import numpy as np

from mdcad.errors import MdcadError, SourceError
from mdcad.geometry import Camera
from mdcad.sensors.base import Frame, Source, register

__all__ = ["SimulatedSource", "shared_rig", "rig_source", "rig_sources"]

log = logging.getLogger("mdcad.sensors.simulated")

_RIGS: dict[tuple, object] = {}
_RIGS_LOCK = threading.Lock()


def shared_rig(cameras: int = 2, motion: str | None = None, seed: int = 0, rate_hz: float = 30.0):
    """The process-wide :class:`SimulatedRig` for these parameters (made on first use)."""
    from mdcad.sim.rig import SimulatedRig

    key = (int(cameras), motion or "", int(seed), float(rate_hz))
    with _RIGS_LOCK:
        rig = _RIGS.get(key)
        if rig is None:
            rig = SimulatedRig(
                cameras=int(cameras), motion=motion or None, seed=int(seed), rate_hz=float(rate_hz)
            )
            _RIGS[key] = rig
        return rig


def rig_source(rig, name: str, process: bool = False, priority: str = "camera") -> SimulatedSource:
    """A live source playing camera ``name`` of ``rig`` (a :class:`~mdcad.sim.rig.SimulatedRig`;
    ``process``: rendered in a child process of its own, at ``priority``)."""
    return SimulatedSource(name, rig.camera(name), rig=rig, process=process, priority=priority)


def rig_sources(rig, process: bool = False, priority: str = "camera") -> list[SimulatedSource]:
    """One live source per camera of ``rig``."""
    return [rig_source(rig, c.name, process, priority) for c in rig.cameras]


#: Seconds a renderer process may take to start (imports, building the rig) and per frame.
RENDERER_START_S = 60.0
RENDERER_FRAME_S = 5.0
#: Frame periods a source waits, once a frame is due, for its renderer before drawing the frame
#: itself (``fallback``): at idle priority the renderer gets almost no time on a loaded machine.
RENDERER_LATE_PERIODS = 1.0
#: Niceness added to a renderer process at priority ``idle`` where SCHED_IDLE is refused: it
#: renders ahead in the time the tracker leaves idle.
RENDERER_NICE = 10
#: Niceness added to a renderer process at priority ``camera`` (where the system allows it):
#: a camera's frames come from its own hardware, whatever else the machine is doing.
RENDERER_CAMERA_NICE = -5
#: The renderer priorities (option ``priority``, config ``simulation.render_priority``).
PRIORITIES = ("camera", "idle")


def _renderer_main(camera: str, shm_name: str, priority: str = "camera") -> int:
    """The renderer process (``python -m mdcad.sensors.simulated --render CAMERA SHM
    [PRIORITY]``): reads
    the rig's parameters (a length-prefixed pickle) from stdin, builds the rig, answers
    ``ready``; then for each 8-byte capture time renders ``camera`` into the shared memory
    (depth float32, then labels uint8) and answers ``ok`` or ``error <message>``. End of
    input or a NaN time ends it."""
    import pickle
    import signal
    import struct
    import sys

    from mdcad.sim.rig import SimulatedRig

    # A stop (systemd's SIGTERM to the whole unit, Ctrl-C in a terminal, a hangup) is the
    # daemon's to handle: it closes this process's input when its source closes, and a parent
    # that dies closes it too. So the camera keeps delivering while the daemon shuts down.
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer

    def answer(text: str) -> None:
        stdout.write(text.replace("\n", " ").encode() + b"\n")
        stdout.flush()

    shm = None
    try:
        (size,) = struct.unpack("<Q", stdin.read(8))
        rig = SimulatedRig(**pickle.loads(stdin.read(size)))
        cam = rig.camera(camera)
        rig.prepare(camera)
        shm = shared_memory.SharedMemory(name=shm_name)
        try:  # the parent owns the segment: this process's resource tracker must not unlink it
            from multiprocessing import resource_tracker

            resource_tracker.unregister(shm._name, "shared_memory")
        except Exception:  # noqa: BLE001 - only a warning at exit would follow
            pass
        n = cam.width * cam.height
        depth = np.ndarray((cam.height, cam.width), np.float32, buffer=shm.buf, offset=0)
        labels = np.ndarray((cam.height, cam.width), np.uint8, buffer=shm.buf, offset=4 * n)
        # started (imports, the rig: one-off work, at the daemon's priority, so that a loaded
        # machine does not starve the start); then the frames are rendered ahead of time, at
        # ``camera`` priority above the daemon's (where the system allows: else at its own), as
        # a camera's hardware makes them whatever else runs; at ``idle`` priority on cores
        # nothing else wants (the daemon's source stands in for a late one)
        _set_priority(priority)
        answer("ready")
        while True:
            raw = stdin.read(8)
            if len(raw) < 8:
                break
            (t,) = struct.unpack("<d", raw)
            if t != t:  # NaN: stop
                break
            try:
                d, lab = rig.render(camera, t)
                depth[...] = d
                labels[...] = lab
                answer("ok")
            except Exception as exc:  # noqa: BLE001 - reported to the source as a camera fault
                answer(f"error {type(exc).__name__}: {exc}")
        del depth, labels
        return 0
    except (BrokenPipeError, KeyboardInterrupt, struct.error):
        return 0
    except Exception as exc:  # noqa: BLE001 - the parent reports it
        try:
            answer(f"error {type(exc).__name__}: {exc}")
        except OSError:
            pass
        return 1
    finally:
        if shm is not None:
            shm.close()


def _set_priority(priority: str) -> None:
    """This process's scheduling for ``priority`` (see :data:`PRIORITIES`); a system that refuses
    the change leaves the process as it is (``camera``: at the daemon's priority)."""
    if priority == "camera":
        try:
            os.nice(RENDERER_CAMERA_NICE)
        except OSError:
            pass
        return
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        try:
            os.nice(RENDERER_NICE)
        except OSError:
            pass


class _Renderer:
    """A child process rendering one camera of a rig (see the module docstring)."""

    def __init__(self, name: str, rig, camera: str, priority: str = "camera"):
        import pickle
        import struct
        import subprocess
        import sys

        self.name, self.camera = name, camera
        cam = rig.camera(camera)
        self.shape = (cam.height, cam.width)
        self._pending: float | None = None  # capture time of the frame requested, not yet collected
        self._since = 0.0  # time.monotonic() when the pending frame was requested
        n = cam.width * cam.height
        params = {"cameras": len(rig.cameras), "motion": rig.motion, "seed": rig.seed, "sensor": rig.sensor,
                  "rate_hz": rig.rate_hz}  # fmt: skip
        self._shm = shared_memory.SharedMemory(create=True, size=5 * n)
        self._proc = None
        # one thread per renderer: a multithreaded BLAS would spin on the cores the tracker needs
        env = dict(os.environ)
        env.update({k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")})
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "mdcad.sensors.simulated", "--render", camera, self._shm.name, priority],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
            )  # fmt: skip
            blob = pickle.dumps(params)
            self._proc.stdin.write(struct.pack("<Q", len(blob)) + blob)
            self._proc.stdin.flush()
            self._expect("ready", RENDERER_START_S)
        except BaseException:
            self.close()
            raise
        self._depth = np.ndarray(self.shape, np.float32, buffer=self._shm.buf, offset=0)
        self._labels = np.ndarray(self.shape, np.uint8, buffer=self._shm.buf, offset=4 * n)

    def _died(self) -> SourceError:
        code = self._proc.poll()
        err = b""
        if code is not None and self._proc.stderr is not None:
            err = self._proc.stderr.read()[-300:]
        tail = err.decode(errors="replace").strip().splitlines()[-1:] if err else []
        why = f"exit code {code}" + (f": {tail[0]}" if tail else "")
        return SourceError(self.name, f"simulated renderer process ended ({why})")

    def _expect(self, what: str, timeout: float) -> None:
        import select

        out = self._proc.stdout
        ready, _, _ = select.select([out], [], [], timeout)
        if not ready:
            if self._proc.poll() is not None:
                raise self._died()
            raise SourceError(self.name, f"simulated renderer gave no answer within {timeout:g} s")
        line = out.readline().decode(errors="replace").strip()
        if not line:
            self._proc.wait(1.0)
            raise self._died()
        if line != what:
            raise SourceError(self.name, f"simulated renderer failed: {line.removeprefix('error ')}")

    def _answered(self, timeout: float) -> bool:
        """Whether the renderer's answer to the pending request is there (within ``timeout`` s)."""
        import select

        ready, _, _ = select.select([self._proc.stdout], [], [], max(timeout, 0.0))
        return bool(ready)

    def _check_alive(self) -> None:
        """SourceError when the renderer process ended (one that is alive but slow, starved on
        a loaded machine, is stood in for, not a fault)."""
        if self._proc.poll() is not None:
            raise self._died()

    def request(self, t: float, busy_ok: bool = False) -> None:
        """Ask for the frame at ``t`` without waiting for it (at most one request is pending:
        an earlier one is collected and discarded first; with ``busy_ok``, a renderer still
        drawing an earlier one is left to it and not asked)."""
        import struct

        if self._pending is not None:
            if busy_ok and not self._answered(0.0):
                self._check_alive()
                return
            self._collect()
        try:
            self._proc.stdin.write(struct.pack("<d", float(t)))
            self._proc.stdin.flush()
        except (OSError, ValueError):
            raise self._died() from None
        self._pending, self._since = float(t), time.monotonic()

    def _collect(self) -> None:
        self._pending = None
        self._expect("ok", RENDERER_FRAME_S)

    def render(self, t: float, fallback=None, late_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """``(h, w)`` depth (metres) and labels of the frame at ``t``, copied out: the frame
        requested ahead when it is that one, else rendered now. With ``fallback`` (a function
        drawing the frame in this process), a renderer that has not answered within ``late_s``
        (or is still drawing another frame) is left to finish and ``fallback()`` is returned;
        a renderer that ended is still a SourceError."""
        t = float(t)
        if fallback is None:
            if self._pending != t:
                self.request(t)
            self._collect()
        else:
            if self._pending is not None and self._pending != t:
                if not self._answered(0.0):
                    self._check_alive()
                    return fallback()
                self._collect()  # the frame drawn ahead is not the one due: discarded
            if self._pending is None:
                self.request(t)
            if not self._answered(late_s):
                self._check_alive()
                return fallback()
            self._collect()
        return self._depth.copy(), self._labels.copy()

    def close(self) -> None:
        import subprocess

        proc, self._proc = self._proc, None
        if proc is not None:
            try:
                proc.stdin.close()  # end of input: the renderer returns
            except OSError:
                pass
            # it holds nothing of its own (the parent owns the shared memory): a renderer that
            # does not end at once (at idle priority, starved on a loaded machine) is killed, so
            # that closing stays within the daemon's stop (1.2 s for every thread)
            try:
                proc.wait(0.1)
            except subprocess.TimeoutExpired:
                proc.kill()
                try:
                    proc.wait(0.5)
                except subprocess.TimeoutExpired:  # killed, not yet reaped (a loaded machine):
                    pass  # subprocess reaps it later; closing must not fail the caller's read
            for f in (proc.stdout, proc.stderr):
                if f is not None:
                    f.close()
        self.__dict__.pop("_depth", None)
        self.__dict__.pop("_labels", None)
        try:
            self._shm.close()
            self._shm.unlink()
        except (FileNotFoundError, BufferError):
            pass


@register
class SimulatedSource(Source):
    """One live camera of a simulated rig (see the module docstring for options and stamps)."""

    kind = "simulated"

    def __init__(self, name: str, camera: Camera | None = None, **options):
        super().__init__(name, camera, **options)
        self._rig = options.get("rig")
        self._play = str(options.get("play", name))
        self._process = bool(options.get("process", False))
        self._priority = str(options.get("priority", "camera"))
        # a renderer at idle priority is stood in for when late; at camera priority it is not
        # starved, and drawing its frames here would hold the interpreter the tracker needs
        self._fallback = bool(options.get("fallback", self._priority == "idle"))
        self.rendered_here = 0  # frames drawn in this process because the renderer was late
        self._renderer: _Renderer | None = None
        self._next = 0
        self._lock = threading.Lock()

    @property
    def rig(self):
        """The :class:`SimulatedRig` this source plays (made on :meth:`open` when not given)."""
        return self._rig

    def open(self) -> None:
        if self._rig is None:
            opts = self.options
            try:
                self._rig = shared_rig(
                    cameras=opts.get("cameras", 2),
                    motion=opts.get("motion"),
                    seed=opts.get("seed", 0),
                    rate_hz=opts.get("rate_hz", 30.0),
                )
            except (TypeError, ValueError) as exc:
                raise SourceError(self.name, f"bad simulated-rig option: {exc}") from None
            except MdcadError as exc:
                raise SourceError(self.name, f"cannot build the simulated rig: {exc}") from None
        names = [c.name for c in self._rig.cameras]
        if self._play not in names:
            raise SourceError(
                self.name, f"the simulated rig has no camera {self._play!r} (cameras: {', '.join(names)})"
            )
        if self.camera is None:
            self.camera = self._rig.camera(self._play)
        if self._priority not in PRIORITIES:
            raise SourceError(self.name, f"bad simulated-rig option: priority {self._priority!r} "
                              f"(known: {', '.join(PRIORITIES)})")  # fmt: skip
        if self._process:
            if self._renderer is None:
                self._renderer = _Renderer(self.name, self._rig, self._play, self._priority)
            if self._fallback:  # the fallback's one-off work (~57 MiB) at start, not when a frame is late
                self._rig.prepare(self._play)
        else:
            for c in self._rig.cameras:  # the one-off work of the whole rig, before its clock starts
                self._rig.prepare(c.name)
        now = self._rig.now()  # starts the common clock on the first open
        # first frame: the next one due from now on
        phase, period = self._rig.camera_clock(self._play)
        self._next = max(0, int((now - phase) / period))
        while self._rig.frame_time(self._play, self._next) < now:
            self._next += 1
        if self._renderer is not None:
            self._renderer.request(float(self._rig.frame_time(self._play, self._next)))
        self._online = True

    def read(self, timeout: float = 1.0) -> Frame | None:
        if self._rig is None or not self._online:
            raise SourceError(self.name, "source is not open")
        with self._lock:
            rig, cam = self._rig, self._play
            k = self._next
            t = float(rig.frame_time(cam, k))
            wait = t - rig.now()
            if wait > timeout:
                time.sleep(max(timeout, 0.0))
                return None
            if wait > 0:
                time.sleep(wait)
            # a late reader skips to the newest frame that is due
            now = rig.now()
            while float(rig.frame_time(cam, k + 1)) <= now:
                k += 1
            if k > self._next:
                self.stats.dropped += k - self._next
                t = float(rig.frame_time(cam, k))
            def here(t=t):
                self.rendered_here += 1
                return rig.render(cam, t)

            try:
                if self._renderer is None:
                    depth, labels = rig.render(cam, t)
                elif self._fallback:
                    late = RENDERER_LATE_PERIODS / float(rig.rate_hz)
                    depth, labels = self._renderer.render(t, fallback=here, late_s=late)
                else:
                    depth, labels = self._renderer.render(t)
            except SourceError as exc:
                self.stats.errors += 1
                self.stats.last_error = exc.problem
                self._close_renderer()
                raise
            except Exception as exc:  # a rendering fault is a camera fault, not a crash
                self.stats.errors += 1
                self.stats.last_error = str(exc)
                raise SourceError(self.name, f"simulated frame {k} failed: {exc}") from exc
            host_ts = time.monotonic()
            self._next = k + 1
            self.stats.frames += 1
            if self._renderer is not None:  # the next frame is drawn while this one is used
                try:
                    self._renderer.request(float(rig.frame_time(cam, self._next)), busy_ok=self._fallback)
                except SourceError as exc:  # reported by the next read; this frame is good
                    log.debug("camera %s: render-ahead request failed: %s", self.name, exc)
            offset = rig.camera_clock_offset(cam)
            return Frame(camera=self.name, seq=k, t=t, host_ts=host_ts, device_ts=t + offset,
                         depth_m=depth, labels=labels)  # fmt: skip

    def _close_renderer(self) -> None:
        r, self._renderer = self._renderer, None
        if r is not None:
            r.close()

    def close(self) -> None:
        self._online = False
        self._close_renderer()


if __name__ == "__main__":
    import sys

    if len(sys.argv) in (4, 5) and sys.argv[1] == "--render":
        sys.exit(_renderer_main(*sys.argv[2:]))
    sys.exit("usage: python -m mdcad.sensors.simulated --render CAMERA SHARED_MEMORY [PRIORITY]")
