"""``mdcad node``: a sensor node. It opens its local cameras (any source kind), stamps each frame
on its own clock, runs the per-camera stage of :mod:`mdcad.fusion` (validity, background,
working volume, back-projection, crops: :meth:`~mdcad.fusion.fusion.Fusion.camera_points`) and
publishes the camera's cloud, or its depth image (``node.payload: depth``), with intrinsics,
extrinsics and timing (:mod:`mdcad.distributed.wire`) on ``<prefix>/cloud/<node>/<camera>``.

It also holds a liveliness token ``<prefix>/node/<node>/alive`` and answers the clock queryable
``<prefix>/node/<node>/clock`` with its wall clock (the fusion node measures offsets with it).

A node file is a daemon config (``rig``, ``cameras``, ``simulation``, ``fusion``, ``pipeline``,
``logging``, ``transport``) plus a ``node:`` section (:class:`~mdcad.distributed.config.NodeSection`).
Replayed and simulated cameras run on a clock shared by every node: their ``t = 0`` falls on the
wall-clock time ``node.start_at`` (default: the start of the current UTC day), so nodes started
apart play the same instant of a recording or of the simulated motion at the same time.
"""

from __future__ import annotations

import logging
import signal
import struct
import threading
import time
from pathlib import Path

import numpy as np

from mdcad.config import Config, build_dataclass, parse_config, read_yaml_document
from mdcad.distributed import wire
from mdcad.distributed.config import NodeSection
from mdcad.distributed.session import alive_key, clock_key, cloud_key, open_session
from mdcad.errors import ConfigError

__all__ = ["NodeConfig", "load_node_config", "SensorNode"]

log = logging.getLogger("mdcad.node")


class NodeConfig:
    """A parsed node file: ``daemon`` (a :class:`~mdcad.config.Config`) and ``node``
    (:class:`NodeSection`)."""

    def __init__(self, daemon: Config, node: NodeSection):
        self.daemon, self.node = daemon, node


def load_node_config(path: str) -> NodeConfig:
    """Read and validate a node file; every problem raises :class:`ConfigError` naming the key."""
    doc = read_yaml_document(path)
    if not isinstance(doc, dict):
        raise ConfigError(path, "", "expected a mapping of sections at the top level")
    doc = dict(doc)
    node = build_dataclass(NodeSection, doc.pop("node", None), path, "node")
    if not node.name:
        node.name = Path(path).stem
    cfg = parse_config(doc, path)
    if any(c.source == "zenoh" for c in cfg.cameras):
        raise ConfigError(path, "cameras",
                          "a sensor node reads local cameras; 'zenoh' cameras belong to the fusion node")
    problem = cfg.transport.check_exposure()
    if problem:
        key, _, why = problem.partition(": ")
        raise ConfigError(path, key, why)
    names = [c.name for c in cfg.cameras] if cfg.cameras else [f"k{i}" for i in range(cfg.simulation.cameras)]
    for i, c in enumerate(node.cameras):
        if c not in names:
            raise ConfigError(path, f"node.cameras[{i}]",
                              f"no camera {c!r} in this file (cameras: {', '.join(names)})")
    return NodeConfig(cfg, node)


def day_start(now: float | None = None) -> float:
    now = time.time() if now is None else now
    return float(int(now // 86400) * 86400)


class SensorNode:
    """The running node (``start``, ``stop``, ``status``); see the module docstring."""

    def __init__(self, config: NodeConfig):
        self.config = config
        self.name = config.node.name
        self.stop_event = threading.Event()
        self.published = 0
        self.bytes = 0
        self.skipped = 0
        self.errors = 0
        # camera -> [messages, bytes, first send, last send] (monotonic)
        self.per_camera: dict[str, list] = {}
        self._lock = threading.Lock()
        self.session = None
        self.workers: list = []

    # ------------------------------------------------------------------ clock
    def wall(self) -> float:
        """This node's wall clock (s), including the ``node.clock_offset_s`` test offset."""
        return time.time() + self.config.node.clock_offset_s

    def _build(self):
        from mdcad.fusion.fusion import Fusion
        from mdcad.sensors import base as sensors

        cfg, node = self.config.daemon, self.config.node
        start_at = node.start_at if node.start_at is not None else day_start()
        origin = time.monotonic() - (time.time() - start_at)  # monotonic instant of t = 0
        if cfg.simulated:
            from mdcad.sensors.simulated import rig_source
            from mdcad.sim.rig import SimulatedRig

            s = cfg.simulation
            try:
                rig = SimulatedRig(cameras=s.cameras, motion=s.motion or None, seed=s.seed, rate_hz=s.rate_hz)
            except ConfigError as exc:
                raise ConfigError(cfg.path, f"simulation.{exc.key}", exc.problem) from exc
            rig.clock_origin = origin
            cameras = list(rig.cameras)
            chosen = node.cameras or [c.name for c in cameras]
            sources = [rig_source(rig, c, process=s.render_process, priority=s.render_priority) for c in chosen]
        else:
            from mdcad.formats.v1 import load_rig
            from mdcad.sensors.recorded import set_replay_start

            rig_cams = {c.name: c for c in load_rig(cfg.rig)}
            cameras = list(rig_cams.values())
            chosen = node.cameras or [e.name for e in cfg.cameras]
            sources = []
            for e in cfg.cameras:
                if e.name in chosen:
                    opts = e.source_options()
                    if e.source == "recording":
                        set_replay_start(opts["path"], float(opts.get("speed", 1.0)), origin)
                    sources.append(sensors.create(e.source, e.name, rig_cams[e.name], **opts))
        self.cameras = {c.name: c for c in cameras}
        self.fusion = Fusion(cameras, cfg.fusion)  # the whole rig: the working volume needs every view
        return sources

    # ------------------------------------------------------------------ publishing
    def _sink(self, publisher, camera):
        node = self.config.node
        fusion = self.fusion
        wall_minus_mono = time.time() - time.monotonic()

        def sink(frame) -> None:
            try:
                host_wall = frame.host_ts + wall_minus_mono + node.clock_offset_s
                live = abs(frame.t - frame.host_ts) < 1e-9
                T = camera.T_world_camera
                msg = wire.CameraMessage(self.name, camera.name, int(frame.seq),
                                         host_wall if live else float(frame.t),
                                         host_wall, 0.0, float(frame.device_ts), camera.width, camera.height,
                                         (camera.fx, camera.fy, camera.cx, camera.cy), T,
                                         host_clock=live)  # fmt: skip
                if node.payload == "depth":
                    msg.kind = wire.KIND_DEPTH
                    msg.depth_mm = np.clip(np.rint(frame.depth_m * 1000.0), 0, 65535).astype(np.uint16)
                else:
                    tab = fusion._tables[camera.name]
                    if tab.background is not None and not tab.background.ready:
                        fusion.learn_background(camera.name, frame.depth_m)
                        return
                    res = fusion.camera_points(camera.name, frame.depth_m)
                    if res is None:
                        msg.kind, msg.note = wire.KIND_SKIPPED, tab.last_skip
                        with self._lock:
                            self.skipped += 1
                    else:
                        msg.points = res[0]
                msg.sent_wall = self.wall()
                data = wire.encode(msg, compress=node.compress)
                publisher.put(data)
                now = time.monotonic()
                with self._lock:
                    self.published += 1
                    self.bytes += len(data)
                    c = self.per_camera.setdefault(camera.name, [0, 0, now, now])
                    c[0] += 1
                    c[1] += len(data)
                    c[3] = now
            except Exception as exc:  # noqa: BLE001 - one bad frame must not stop the camera
                with self._lock:
                    self.errors += 1
                    n = self.errors
                if n <= 3 or n % 100 == 0:
                    log.error("camera %s: publishing a frame failed (%d so far): %s", camera.name, n, exc)

        return sink

    def _reply_clock(self, query) -> None:
        try:
            query.reply(query.key_expr, struct.pack("<d", self.wall()))
        except Exception as exc:  # noqa: BLE001
            log.debug("clock reply failed: %s", exc)

    def start(self) -> None:
        import zenoh

        from mdcad.server.pipeline import CaptureWorker

        sources = self._build()
        t = self.config.daemon.transport
        self.session = open_session(t)
        from mdcad.distributed import remote

        remote._USED[0] = True
        try:
            self._queryable = self.session.declare_queryable(clock_key(t.prefix, self.name),
                                                             self._reply_clock)
            self.publishers = {}
            for src in sources:
                pub = self.session.declare_publisher(cloud_key(t.prefix, self.name, src.name),
                                                     congestion_control=zenoh.CongestionControl.DROP,
                                                     express=True)  # fmt: skip
                self.publishers[src.name] = pub
                cam = self.cameras[src.name]
                self.workers.append(CaptureWorker(src, self._sink(pub, cam), self.config.daemon.pipeline,
                                                  self.stop_event, cam))  # fmt: skip
            self._token = self.session.liveliness().declare_token(alive_key(t.prefix, self.name))
        except Exception:
            self.session.close()
            raise
        for w in self.workers:
            w.start()
        eps = ", ".join(t.endpoints)
        log.info("node %s publishing %s of camera(s) %s on %s (%s)", self.name, self.config.node.payload,
                 ", ".join(self.publishers), cloud_key(t.prefix, self.name, "*"), eps)  # fmt: skip

    def status(self) -> dict:
        now = time.monotonic()
        with self._lock:
            return {"node": self.name, "published": self.published, "bytes": self.bytes,
                    "skipped": self.skipped, "errors": self.errors,
                    "cameras": {w.source.name: w.status(now) for w in self.workers}}  # fmt: skip

    def stop(self) -> None:
        from mdcad.distributed.remote import close_session

        self.stop_event.set()
        for w in self.workers:
            w.join(1.5)
        if self.session is not None:
            handles = [getattr(self, "_token", None), getattr(self, "_queryable", None),
                       *getattr(self, "publishers", {}).values()]  # fmt: skip
            close_session(self.session, handles)
            self.session = None
            self.publishers = {}

    def run(self) -> int:
        """Start, serve until SIGTERM / SIGINT, stop; returns the exit status."""
        stop = threading.Event()

        def on_stop(signum, frame):
            stop.set()

        signal.signal(signal.SIGTERM, on_stop)
        signal.signal(signal.SIGINT, on_stop)
        self.start()
        interval = self.config.node.status_interval_s
        next_log = time.monotonic() + interval if interval else float("inf")
        try:
            while not stop.wait(0.1):
                if time.monotonic() >= next_log:
                    next_log += interval
                    st = self.status()
                    cams = ", ".join(f"{k} {v['state']} {v['fps']:.1f} fps" for k, v in st["cameras"].items())
                    log.info("node %s: %d messages, %.1f MB, %d skipped; %s", self.name, st["published"],
                             st["bytes"] / 1e6, st["skipped"], cams)  # fmt: skip
        finally:
            self.stop()
        with self._lock:
            for cam, (n, b, first, last) in self.per_camera.items():
                rate = b / (last - first) if last > first else 0.0
                log.info("node %s camera %s: %d messages, %d bytes, %.0f bytes/s, %.1f messages/s",
                         self.name, cam, n, b, rate,
                         (n - 1) / (last - first) if last > first else 0.0)  # fmt: skip
        log.info("node %s stopped", self.name)
        return 0

