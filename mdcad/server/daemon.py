"""The daemon: builds the pipeline and the UDP server from a :class:`~mdcad.config.Config`, runs the
main loop, and talks to systemd.

Main loop (every 50 ms): act on the flags the signal handlers set (``SIGTERM``/``SIGINT``: stop;
``SIGHUP``: reload), send ``WATCHDOG=1`` every half watchdog interval while the pipeline is healthy,
and refresh the ``STATUS=`` line. The signal handlers only set a flag.

Stop: ``STOPPING=1``, stop every thread (bounded waits, 1.2 s in all), close the sources (in their
capture threads) and the socket; :meth:`Daemon.run` returns 0. The whole stop takes well under 2 s.

Reload: the new file is validated first; on any error the old config stays and the error is
logged. A changed ``server`` section is applied in place (subscribers kept unless host/port
change); a change to the cameras, rig, fusion, grouping, tracker, simulation or pipeline sections
rebuilds the pipeline (the track restarts with initialisation); ``logging.level`` applies at once.

In-process use (tests)::

    d = Daemon(load_config(None), port=0)     # port 0: any free port
    d.start()                                  # threads running, socket bound
    host, port = d.server.address
    ...
    d.request_stop(); d.run_loop()            # or d.stop()
"""

from __future__ import annotations

import dataclasses
import logging
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from mdcad import __version__
from mdcad.config import Config, load_config
from mdcad.errors import ConfigError, MdcadError
from mdcad.server import protocol as P
from mdcad.server.notify import Notifier, watchdog_interval
from mdcad.server.outputs import Outputs
from mdcad.server.pipeline import Pipeline
from mdcad.server.priority import current_nice
from mdcad.server.server import PoseServer, ServerThread

__all__ = ["Daemon", "build_pipeline", "PipelineParts"]

log = logging.getLogger("mdcad.daemon")

#: Config sections whose change rebuilds the pipeline on SIGHUP.
_PIPELINE_SECTIONS = ("pipeline", "rig", "subject", "cameras", "simulation", "tracker", "fusion", "grouping")


@dataclasses.dataclass
class PipelineParts:
    """What :func:`build_pipeline` assembles: sources, rig cameras, grouper, fusion, tracker.

    ``sim``: the simulated rig object when running simulated (ground truth for tests), else None.
    """

    sources: list
    cameras: dict
    grouper: Any
    fuse: Callable
    tracker: Any
    sim: Any = None
    on_lost: Callable[[], None] | None = None  # called when the track becomes lost (fusion.reset)
    likelihood: dict | None = None  # the backend chosen at the build (likelihood.backend.check)
    transport: Any = None  # mdcad.distributed.remote.Transport (sensor nodes, poses over Zenoh) or None


def build_pipeline(cfg: Config) -> PipelineParts:
    """Build the real stages from the config: camera sources (or the simulated rig), the frame
    grouper, the fusion and the tracker. Raises ConfigError / MdcadError on a bad setup."""
    from mdcad.fusion.fusion import Fusion
    from mdcad.fusion.grouping import FrameGrouper, GroupingConfig
    from mdcad.likelihood.backend import check_config
    from mdcad.model.subject import BodyDimensions
    from mdcad.sensors import base as sensors
    from mdcad.tracker.anytime import AnytimeTracker

    # the backend is chosen first: a spec that matches nothing exits 78, never a silent fallback
    backend = check_config(cfg.tracker.device if cfg.tracker else "", cfg.path)
    sim = None
    if cfg.simulated:
        from mdcad.sensors.simulated import rig_sources
        from mdcad.sim.rig import SimulatedRig

        s = cfg.simulation
        try:
            sim = SimulatedRig(cameras=s.cameras, motion=s.motion or None, seed=s.seed, rate_hz=s.rate_hz)
        except ConfigError as exc:
            if exc.path is not None:
                raise
            raise ConfigError(cfg.path, f"simulation.{exc.key}", exc.problem) from exc
        cameras, sources = list(sim.cameras), rig_sources(sim, process=s.render_process, priority=s.render_priority)
        subject = sim.subject if s.use_subject else None
    else:
        from mdcad.formats.v1 import load_rig

        rig = {c.name: c for c in load_rig(cfg.rig)}
        cameras = [rig[e.name] for e in cfg.cameras]
        transport = _transport(cfg)
        sources = [sensors.create(e.source, e.name, rig[e.name], **e.source_options(),
                                  **({"transport": transport} if e.source == "zenoh" else {}))
                   for e in cfg.cameras]  # fmt: skip
        subject = None
    if cfg.subject:
        subject = BodyDimensions.from_yaml(cfg.subject)
    grouping = cfg.grouping or GroupingConfig()
    grouper = FrameGrouper([c.name for c in cameras], grouping)
    fusion = Fusion(cameras, cfg.fusion)
    tracker = AnytimeTracker(cfg.tracker, cameras, subject)  # the work per frame set by the budget
    tracker.on_follow = fusion.follow  # the tracker took another person-shaped cluster: fuse it first
    return PipelineParts(
        sources, {c.name: c for c in cameras}, grouper, fusion.fuse_group, tracker, sim, fusion.reset,
        backend, _transport(cfg),
    )


def _transport(cfg: Config):
    """The Zenoh transport of ``cfg`` (one per process and configuration), or None without endpoints."""
    t = getattr(cfg, "transport", None)
    if t is None or not t.endpoints:
        return None
    from mdcad.distributed.remote import get_transport

    problem = t.check_exposure()
    if problem:
        key, _, why = problem.partition(": ")
        raise ConfigError(cfg.path, key, why)
    rate = cfg.grouping.rate_hz if cfg.grouping is not None else 30.0
    return get_transport(t, 0.5 / rate)


class Daemon:
    """``mdcad run``. ``host``/``port`` override the config's server address (and survive reloads).

    ``parts``: pre-built pipeline parts (tests inject sources, a throttled tracker, faults);
    by default :func:`build_pipeline` from the config. ``notifier``: the systemd connection
    (default: ``$NOTIFY_SOCKET``).
    """

    def __init__(
        self,
        config: Config,
        host: str | None = None,
        port: int | None = None,
        parts: PipelineParts | None = None,
        notifier: Notifier | None = None,
        builder: Callable[[Config], PipelineParts] = build_pipeline,
        http: str | None = None,
        vmc=None,
    ):
        self.host_override, self.port_override = host, port
        self.vmc_override = vmc  # a VmcConfig (mdcad run --vmc HOST:PORT), survives reloads
        self.outputs: Outputs | None = None
        self._json_publish: Callable = lambda pose: self.server.publish(pose)
        self.config = self._with_overrides(config)
        self.builder = builder
        self._parts = parts
        self.notifier = notifier if notifier is not None else Notifier()
        self.server = PoseServer(self.config.server, self._status)
        self.view = self._view(http)  # the live view (mdcad.view), or None
        self.on_view: Callable[[str], None] | None = None  # told the view's URL (with its token) once
        self.pipeline: Pipeline | None = None
        self.parts: PipelineParts | None = None
        self._stop_flag = False
        self._reload_flag = False
        self._server_stop = threading.Event()
        self._server_thread: ServerThread | None = None
        self._build_thread: threading.Thread | None = None
        self._built: Pipeline | None = None
        self._build_error: BaseException | None = None
        self._ready_text = ""
        self.stuck: list[str] = []  # threads that did not stop in time (set by stop())
        self.started_at = time.monotonic()
        self.state = "starting"
        self.reloads = 0
        self.reload_errors = 0
        self.watchdog_pings = 0
        self._wd_interval = watchdog_interval()
        self._next_wd = 0.0
        self._next_status = 0.0

    # ------------------------------------------------------------------ config
    def _with_overrides(self, cfg: Config) -> Config:
        server = cfg.server
        if self.host_override is not None:
            server = dataclasses.replace(server, host=self.host_override)
        if self.port_override is not None:
            server = dataclasses.replace(server, port=self.port_override)
        if self.vmc_override is not None:
            cfg = dataclasses.replace(cfg, vmc=self.vmc_override)
        return dataclasses.replace(cfg, server=server)

    def _view(self, http: str | None):
        """The live view's server when ``--http`` or ``view.http`` asks for one (not started)."""
        from mdcad.view.config import ViewConfig

        vcfg = self.config.view or ViewConfig()
        if http is not None:
            try:
                vcfg = dataclasses.replace(vcfg, http=http)
            except ValueError as exc:
                raise ConfigError(self.config.path, "--http", str(exc).split(": ", 1)[-1]) from None
        if not vcfg.http:
            return None
        from mdcad.view.http import ViewServer
        from mdcad.view.scene import Scene

        return ViewServer(vcfg, Scene(self._status))

    def _publish(self, pose) -> None:
        """The pipeline's publish: the outputs (JSON stream, VMC, smoothing) once they exist."""
        out = self.outputs
        (out if out is not None else self._json_publish)(pose)

    def _make_pipeline(self, cfg: Config, parts: PipelineParts | None = None) -> Pipeline:
        parts = parts or self.builder(cfg)
        self.parts = parts
        pipeline = self._new_pipeline(cfg, parts)
        if self.view is not None:
            self.view.scene.tracker = parts.tracker
            pipeline.view = self.view.scene
        return pipeline

    def _new_pipeline(self, cfg: Config, parts: PipelineParts) -> Pipeline:
        publish = self.server.publish
        transport = getattr(parts, "transport", None)
        if transport is not None:  # poses on UDP/JSON as always, and on the Zenoh pose key

            def publish(pose, _udp=self.server.publish, _zenoh=transport.publish_pose):
                data = P.encode_pose(pose if isinstance(pose, dict) else pose.to_message())
                _udp(data)
                _zenoh(data)

        self._json_publish = publish  # the JSON stream's publish (Outputs adds VMC and smoothing)

        return Pipeline(
            parts.sources,
            parts.grouper,
            parts.fuse,
            parts.tracker,
            self._publish,
            cfg.pipeline,
            parts.cameras,
            parts.on_lost,
        )

    # ------------------------------------------------------------------ control
    def start(self, wait: bool = True) -> None:
        """Bind the socket and start the request loop, build and start the pipeline, READY=1.

        ``wait=False`` (what :meth:`run` does) builds the pipeline in a thread, so that a SIGTERM
        during a slow start (OpenCL kernels compiling) is still answered at once; the main loop
        then starts the pipeline and sends READY=1 when the build is done, or raises its error.
        """
        try:
            host, port = self.server.bind()
        except ConfigError as exc:  # name the file: a bad address exits 78 (no restart loop)
            raise ConfigError(self.config.path, exc.key, exc.problem) from exc
        if self.view is not None:
            try:
                self.view.start()
            except ConfigError as exc:
                self.server.close()
                raise ConfigError(self.config.path, exc.key, exc.problem) from exc
            log.info("live view on %s", self.view.url())
            if self.on_view is not None:
                self.on_view(self.view.url())
        try:
            self.outputs = Outputs(self.config, lambda pose: self._json_publish(pose))
        except ConfigError:  # a VMC destination refused or unresolvable: exit 78 like a bad address
            if self.view is not None:
                self.view.stop()
            self.server.close()
            raise
        self._server_thread = ServerThread(self.server, self._server_stop)
        self._server_thread.start()
        mode = "simulated rig" if self.config.simulated else f"{len(self.config.cameras)} camera(s)"
        log.info("mdcad %s serving protocol v1 on udp %s:%d (%s)", __version__, host, port, mode)
        self._ready_text = f"serving on {host}:{port}, {mode}"
        self._build_thread = threading.Thread(target=self._build, name="build", daemon=True)
        self._build_thread.start()
        if wait:
            self._build_thread.join()
            self._finish_start()

    def _build(self) -> None:
        try:
            self._built = self._make_pipeline(self.config, self._parts)
        except BaseException as exc:  # handed to the main thread (ConfigError -> exit 78, ...)
            self._build_error = exc

    def _finish_start(self) -> None:
        """Once the build thread is done: raise its error, or start the pipeline and send READY=1."""
        if self._build_error is not None:
            err, self._build_error = self._build_error, None
            raise err
        if self._built is not None and self.pipeline is None:
            self.pipeline, self._built = self._built, None
            self.pipeline.start()
            self.notifier.ready(self._ready_text)

    def request_stop(self) -> None:
        """Ask the main loop to stop (what the SIGTERM handler does)."""
        self._stop_flag = True

    def request_reload(self) -> None:
        self._reload_flag = True

    def install_signal_handlers(self) -> None:
        """SIGTERM/SIGINT -> stop, SIGHUP -> reload. The handlers only set a flag."""

        def on_stop(signum, frame):
            self._stop_flag = True

        def on_hup(signum, frame):
            self._reload_flag = True

        signal.signal(signal.SIGTERM, on_stop)
        signal.signal(signal.SIGINT, on_stop)
        signal.signal(signal.SIGHUP, on_hup)

    def run(self) -> int:
        """Start, loop until SIGTERM, stop; returns the exit status (0)."""
        self.install_signal_handlers()
        self.start(wait=False)
        return self.run_loop()

    def run_loop(self) -> int:
        try:
            while not self._stop_flag:
                if (
                    self.pipeline is None
                    and self._build_thread is not None
                    and not self._build_thread.is_alive()
                ):
                    self._finish_start()
                self.tick()
                time.sleep(0.05)
        finally:
            self.stop()
        return 0

    def tick(self, now: float | None = None) -> None:
        """One pass of the main loop: reload, watchdog, status line."""
        now = time.monotonic() if now is None else now
        if self._reload_flag:
            self._reload_flag = False
            self.reload()
        pipe = self.pipeline
        healthy = (
            pipe is not None
            and pipe.healthy(now)
            and self._server_thread is not None
            and self._server_thread.is_alive()
        )
        if self._wd_interval and now >= self._next_wd:
            if healthy:
                self.notifier.watchdog()
                self.watchdog_pings += 1
                self._next_wd = now + self._wd_interval
            elif now - self._next_wd > 5.0:
                log.error("pipeline unhealthy: withholding the watchdog ping")
                self._next_wd = now
        if now >= self._next_status and pipe is not None:
            self._next_status = now + 2.0
            st = self._status()
            cams = st.get("cameras", {})
            online = sum(1 for c in cams.values() if c.get("state") == "online")
            self.notifier.status(
                f"{st['state']}: {st['fps']:.1f} poses/s, cameras {online}/{len(cams)} online, "
                f"{len(self.server.subs)} subscriber(s)"
            )

    def stop(self) -> list[str]:
        """Stop everything (bounded); returns the names of threads that did not finish in time."""
        self.state = "stopping"
        self.notifier.stopping("stopping")
        stuck: list[str] = []
        if self.pipeline is not None:
            stuck = self.pipeline.stop(1.2)
        if self._build_thread is not None and self._build_thread.is_alive():
            stuck.append("build")
        self._server_stop.set()
        if self._server_thread is not None:
            self._server_thread.join(0.3)
        self.server.close()
        if self.view is not None:
            self.view.stop()
        transport = getattr(self.parts, "transport", None)
        if transport is not None:
            from mdcad.distributed.remote import close_transport

            close_transport(transport)
        if self.outputs is not None:
            self.outputs.close()
        if stuck:
            from mdcad.likelihood.kernels import building_threads

            building = building_threads()  # in an OpenCL build, which no stop can interrupt
            log.warning("threads still running at exit: %s", ", ".join(
                f"{n} (building OpenCL kernels)" if n in building else n for n in stuck))
        self.stuck = stuck
        log.info("stopped")
        return stuck

    def reload(self) -> bool:
        """Re-read the config file (SIGHUP). Returns True when the new config was applied."""
        path = self.config.path
        if path is None:
            log.info("SIGHUP: running on built-in defaults (no --config); nothing to reload")
            return False
        self.notifier.reloading()
        try:
            new = self._with_overrides(load_config(path))
        except MdcadError as exc:
            self.reload_errors += 1
            log.error("reload: %s; keeping the running configuration", exc)
            self.notifier.ready("reload failed; old configuration kept")
            return False
        old = self.config
        try:
            if any(getattr(new, s) != getattr(old, s) for s in _PIPELINE_SECTIONS):
                log.info("reload: rebuilding the pipeline")
                parts = self.builder(new)  # build first: a failure keeps the old pipeline
                if self.pipeline is not None:
                    self.pipeline.stop(1.2)
                self.pipeline = self._make_pipeline(new, parts)
                self.pipeline.start()
            if new.server != old.server:
                log.info("reload: applying the server section")
                self.server.reconfigure(new.server)
            if (new.vmc, new.smoothing, new.server) != (old.vmc, old.smoothing, old.server):
                outputs, self.outputs = self.outputs, Outputs(new, lambda pose: self._json_publish(pose))
                if outputs is not None:
                    outputs.close()
        except Exception as exc:  # keep serving on the old configuration whatever went wrong
            if not isinstance(exc, MdcadError):
                log.error("reload failed", exc_info=exc)
            self.reload_errors += 1
            log.error("reload: %s; keeping the running configuration", exc)
            self.notifier.ready("reload failed; old configuration kept")
            return False
        if new.logging != old.logging:
            logging.getLogger("mdcad").setLevel(new.logging.level.upper())
        self.config = new
        self.reloads += 1
        log.info("reload: configuration from %s applied", path)
        self.notifier.ready("configuration reloaded")
        return True

    # ------------------------------------------------------------------ status
    def _status(self) -> dict:
        now = time.monotonic()
        out: dict[str, Any] = {"proto_major": P.PROTO_MAJOR, "release": __version__}
        pipe = self.pipeline
        if pipe is not None:
            ps = pipe.status(now)
            if self.state != "stopping":
                if pipe.published == 0:
                    self.state = "starting"
                else:
                    self.state = "degraded" if pipe.degraded(now) or not pipe.healthy(now) else "running"
            out.update(ps)
            transport = getattr(self.parts, "transport", None)
            if transport is not None:  # sensor nodes: liveliness, clock offsets, refusals
                out["transport"] = transport.status(now)
        out["state"] = self.state
        out["uptime_s"] = round(now - self.started_at, 1)
        out["nice"] = current_nice()
        if (backend := self._likelihood()) is not None:
            out["likelihood"] = backend
        out.setdefault("fps", 0.0)
        return out

    def _likelihood(self) -> dict | None:
        """STATUS ``likelihood``: the backend and device of the tracker's likelihood (once built)."""
        from mdcad.likelihood.backend import describe

        lik = getattr(getattr(self.parts, "tracker", None), "lik", None)
        d = describe(lik) or getattr(self.parts, "likelihood", None)
        return None if d is None else {"backend": d["backend"][:16], "device": d["device"][:96]}

    def status(self) -> dict:
        """The STATUS object as a client would get it (including server counters)."""
        return {"class": "STATUS", **self.server.status()}
