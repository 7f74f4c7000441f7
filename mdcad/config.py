"""The daemon's YAML configuration: schema, defaults and validation.

Every section is a dataclass. The sections this module owns (``server``, ``pipeline``,
``simulation``, ``logging``, ``health`` and the ``cameras`` entries) are defined here; the sections
of other stages (``tracker``, ``fusion``, ``grouping``) are validated against *their* dataclasses
(see :data:`EXTERNAL_SECTIONS`) by introspecting the fields and type hints, so a new tracker knob is
a config key the moment it exists, with no second list to keep in step.

Unknown keys and wrong types raise :class:`~mdcad.errors.ConfigError` naming the file and the
dotted key path (``server.port``, ``cameras[1].uri``). The config is parsed with ``yaml.safe_load``
and never executed or evaluated. ``config/mdcad.yaml`` documents every key.
"""

from __future__ import annotations

import dataclasses
import importlib
import ipaddress
import math
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from mdcad.errors import ConfigError

__all__ = [
    "Config",
    "ServerConfig",
    "Destination",
    "MulticastConfig",
    "RateLimitConfig",
    "PipelineConfig",
    "SimulationConfig",
    "CameraEntry",
    "LoggingConfig",
    "HealthConfig",
    "EXTERNAL_SECTIONS",
    "DEFAULT_CONFIG_PATH",
    "load_config",
    "parse_config",
    "default_config",
    "build_dataclass",
    "section_class",
    "config_document",
]

#: Where the systemd unit points ``mdcad run --config``.
DEFAULT_CONFIG_PATH = "/etc/mdcad/mdcad.yaml"

#: Sections owned by other stages: name -> "module:DataclassName" (first importable one wins).
EXTERNAL_SECTIONS: dict[str, tuple[str, ...]] = {
    "tracker": ("mdcad.tracker.config:TrackerConfig",),
    "fusion": ("mdcad.fusion.fusion:FusionConfig", "mdcad.fusion.config:FusionConfig"),
    "grouping": ("mdcad.fusion.grouping:GroupingConfig", "mdcad.fusion.config:GroupingConfig"),
    "view": ("mdcad.view.config:ViewConfig",),
    "transport": ("mdcad.distributed.config:TransportConfig",),
    "vmc": ("mdcad.server.vmc:VmcConfig",),
    "smoothing": ("mdcad.server.smoothing:SmoothingConfig",),
}

SOURCE_KINDS = ("simulated", "openni2", "oni", "recording", "zenoh")


@dataclass
class Destination:
    """A push destination: POSE objects are sent there without a subscription."""

    host: str
    port: int


@dataclass
class MulticastConfig:
    """POSE objects to a multicast group (``group`` empty = off)."""

    group: str = ""
    port: int = 7111
    ttl: int = 1
    interface: str = ""  # local address of the interface to send on ("" = the system's choice)


@dataclass
class RateLimitConfig:
    """Token buckets for replies to requests (ERROR, VERSION/CHALLENGE, STATUS).

    Each address gets ``per_address_hz`` replies per second with bursts of ``per_address_burst``;
    the whole server at most ``global_hz`` / ``global_burst``. ``table_size`` bounds how many
    addresses are remembered (least recently seen forgotten first).
    """

    per_address_hz: float = 10.0
    per_address_burst: float = 20.0
    global_hz: float = 500.0
    global_burst: float = 1000.0
    table_size: int = 4096


@dataclass
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 7110
    max_subscribers: int = 16
    max_per_address: int = 4
    max_per_network: int = 8
    allow: list[str] = field(default_factory=list)
    outputs_outside_allow: bool = False
    lease_s: float = 10.0
    cookie_window_s: float = 30.0
    push: list[Destination] = field(default_factory=list)
    multicast: MulticastConfig = field(default_factory=MulticastConfig)
    rate_limit: RateLimitConfig = field(default_factory=RateLimitConfig)

    def __post_init__(self):
        _check_host(self.host, "server.host", allow_empty=False)
        _check_port(self.port, "server.port", allow_zero=True)
        if self.max_subscribers < 1:
            raise ValueError("server.max_subscribers: must be >= 1")
        if self.max_per_address < 1:
            raise ValueError("server.max_per_address: must be >= 1")
        if self.max_per_network < self.max_per_address:
            raise ValueError("server.max_per_network: must be >= server.max_per_address")
        for i, net in enumerate(self.allow):
            try:
                ipaddress.ip_network(net, strict=False)
            except ValueError:
                raise ValueError(f"server.allow[{i}]: {net!r} is not an address or CIDR network") from None
        if self.lease_s <= 0:
            raise ValueError("server.lease_s: must be positive")
        if self.cookie_window_s < 1:
            raise ValueError("server.cookie_window_s: must be >= 1")
        for i, d in enumerate(self.push):
            _check_host(d.host, f"server.push[{i}].host", allow_empty=False)
            _check_port(d.port, f"server.push[{i}].port")
        if self.multicast.group:
            try:
                ok = ipaddress.ip_address(self.multicast.group).is_multicast
            except ValueError:
                ok = False
            if not ok:
                raise ValueError(
                    f"server.multicast.group: {self.multicast.group!r} is not a multicast address"
                )
            _check_port(self.multicast.port, "server.multicast.port")
            if self.multicast.interface:
                try:
                    ipaddress.IPv4Address(self.multicast.interface)
                except ValueError:
                    raise ValueError(
                        f"server.multicast.interface: {self.multicast.interface!r} is not an IPv4 address"
                    ) from None
            if not 0 <= self.multicast.ttl <= 255:
                raise ValueError("server.multicast.ttl: must be 0..255")


@dataclass
class PipelineConfig:
    """Bounded queues between the stages (each drops its oldest item when full) and reconnection."""

    track_queue: int = 1  # fused clouds waiting for the tracker (fusion waits for room here)
    just_in_time: bool = True  # fuse a group only when the tracker waits for it (lowest latency)
    publish_queue: int = 8  # poses waiting to be sent
    max_track_hz: float = 0.0  # cap on tracked frames per second (0 = as fast as the tracker runs)
    read_timeout_s: float = 0.25  # Source.read timeout
    stall_s: float = 2.0  # a camera without frames for this long is 'stalled'
    reconnect_initial_s: float = 0.5  # first reconnect delay after a camera fault
    reconnect_max_s: float = 10.0  # the delay doubles up to this
    watchdog_stall_s: float = 10.0  # a stage silent this long stops the WATCHDOG=1 pings
    startup_wait_s: float = 5.0  # at start, track only once every camera is online, or after this long
    anytime: bool = True  # fit the tracker's work per frame to budget_ms (the tracker config is the ceiling)
    budget_ms: float = 0.0  # time a frame may take (0 = one camera period at tracker.rate_hz)
    min_particles: int = 100  # the fewest particles per partition the budget goes down to
    confirm_frames: int = 3  # tracked poses in a row before one is published with positions
    nice: int | None = -5  # the daemon's nice value, set at start where allowed (None = as started)

    def __post_init__(self):
        for k in ("track_queue", "publish_queue"):
            if getattr(self, k) < 1:
                raise ValueError(f"pipeline.{k}: must be >= 1")
        for k in ("read_timeout_s", "stall_s", "reconnect_initial_s", "reconnect_max_s", "watchdog_stall_s"):
            if getattr(self, k) <= 0:
                raise ValueError(f"pipeline.{k}: must be positive")
        if self.startup_wait_s < 0:
            raise ValueError("pipeline.startup_wait_s: must be >= 0")
        if self.max_track_hz < 0:
            raise ValueError("pipeline.max_track_hz: must be >= 0")
        if self.budget_ms < 0:
            raise ValueError("pipeline.budget_ms: must be >= 0 (0 = one camera period)")
        if self.min_particles < 10:
            raise ValueError("pipeline.min_particles: must be >= 10")
        if self.confirm_frames < 0:
            raise ValueError("pipeline.confirm_frames: must be >= 0")
        if self.nice is not None and not -20 <= self.nice <= 19:  # the type: checked by the loader
            raise ValueError("pipeline.nice: must be an integer -20..19 or null")
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise ValueError("pipeline.reconnect_max_s: must be >= reconnect_initial_s")


@dataclass
class SimulationConfig:
    """The built-in simulated rig, used when ``cameras:`` is empty."""

    cameras: int = 2
    seed: int = 0
    motion: str = ""  # built-in motion name or a BVH file ("" = the simulator's default)
    rate_hz: float = 30.0
    use_subject: bool = True  # give the tracker the simulated person's true dimensions (as a subject.yaml)
    render_process: bool = True  # render each simulated camera in a child process (not the daemon's)
    render_priority: str = "camera"  # that process's priority: "camera" (above the daemon's) or "idle"

    def __post_init__(self):
        from mdcad.sensors.simulated import PRIORITIES

        if self.render_priority not in PRIORITIES:
            raise ValueError(f"simulation.render_priority: must be one of {', '.join(PRIORITIES)}, "
                             f"got {self.render_priority!r}")  # fmt: skip
        if not 1 <= self.cameras <= 8:
            raise ValueError("simulation.cameras: must be 1..8")
        if self.rate_hz <= 0:
            raise ValueError("simulation.rate_hz: must be positive")


@dataclass
class CameraEntry:
    """One camera of a real rig: which source reads it and the source's options.

    ``name`` must name a camera of the ``rig:`` file (intrinsics and extrinsics). Source options:
    ``uri`` / ``serial`` (openni2), ``path`` (oni file or recording directory, relative to the config
    file); anything else in ``options`` is handed to the source unchanged.
    """

    name: str
    source: str
    uri: str = ""
    serial: str = ""
    path: str = ""
    options: dict = field(default_factory=dict)

    def source_options(self) -> dict:
        opts = {k: getattr(self, k) for k in ("uri", "serial", "path") if getattr(self, k)}
        opts.update(self.options)
        return opts


@dataclass
class LoggingConfig:
    level: Literal["debug", "info", "warning", "error"] = "info"


@dataclass
class HealthConfig:
    status_timeout_s: float = 0.5  # how long `mdcad health` waits for a running daemon's STATUS
    require_opencl: bool = True  # no OpenCL platform is a problem (exit non-zero)
    require_openni2: bool = False  # no libOpenNI2 is a problem (true on a capture box with real cameras)

    def __post_init__(self):
        if self.status_timeout_s <= 0:
            raise ValueError("health.status_timeout_s: must be positive")


@dataclass
class Config:
    """The whole configuration. ``path`` is the file it came from (``None`` = built-in defaults)."""

    server: ServerConfig = field(default_factory=ServerConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    rig: str = ""
    subject: str = ""
    cameras: list[CameraEntry] = field(default_factory=list)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    tracker: Any = None
    fusion: Any = None
    grouping: Any = None
    view: Any = None
    transport: Any = None  # mdcad.distributed.config.TransportConfig (Zenoh: sensor nodes, poses)
    vmc: Any = None  # VMC output (mdcad.server.vmc)
    smoothing: Any = None  # One Euro filter per output (mdcad.server.smoothing)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    health: HealthConfig = field(default_factory=HealthConfig)
    path: str | None = None

    @property
    def simulated(self) -> bool:
        """True when the daemon runs on the built-in simulated rig (no cameras configured)."""
        return not self.cameras


# ---------------------------------------------------------------------------------------------
# validation helpers


def _check_host(host: str, key: str, allow_empty: bool = True) -> None:
    if not host:
        if allow_empty:
            return
        raise ValueError(f"{key}: must not be empty")
    if len(host) > 253 or any(c.isspace() for c in host):
        raise ValueError(f"{key}: {host!r} is not a host name or address")


def _check_port(port: int, key: str, allow_zero: bool = False) -> None:
    if not (0 if allow_zero else 1) <= port <= 65535:
        raise ValueError(f"{key}: {port} is not a UDP port (1..65535)")


def section_class(name: str) -> type | None:
    """The dataclass that validates an external section, or ``None`` when its module is absent."""
    for spec in EXTERNAL_SECTIONS[name]:
        mod, _, cls = spec.partition(":")
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name and (mod == exc.name or mod.startswith(exc.name + ".")):
                continue
            raise
        found = getattr(module, cls, None)
        if found is not None and dataclasses.is_dataclass(found):
            return found
    return None


def _type_name(hint: Any) -> str:
    if hint is type(None):
        return "null"
    if isinstance(hint, type):
        return {
            "str": "a string",
            "int": "an integer",
            "float": "a number",
            "bool": "true or false",
            "list": "a list",
            "dict": "a mapping",
            "tuple": "a list",
        }.get(hint.__name__, hint.__name__)
    return str(hint).replace("typing.", "")


def _coerce(value: Any, hint: Any, path: str | None, key: str) -> Any:
    """Check ``value`` against a type hint; returns the converted value or raises ConfigError."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any or hint is object:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        alts = [a for a in args if a is not type(None)]
        if len(alts) == 1:
            return _coerce(value, alts[0], path, key)
        for a in alts:
            try:
                return _coerce(value, a, path, key)
            except ConfigError:
                continue
        names = " or ".join(_type_name(a) for a in args)
        raise ConfigError(path, key, f"expected {names}, got {value!r}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(path, key, f"expected one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if dataclasses.is_dataclass(hint):
        return build_dataclass(hint, value, path, key)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, key, f"expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, key, f"expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, key, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(path, key, f"expected a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(path, key, f"expected a string, got {value!r}")
        return value
    if hint is Path:
        if not isinstance(value, str):
            raise ConfigError(path, key, f"expected a file path (string), got {value!r}")
        return Path(value)
    if hint in (list, tuple) or origin in (list, tuple):
        if not isinstance(value, list):
            raise ConfigError(path, key, f"expected a list, got {value!r}")
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise ConfigError(path, key, f"expected a list of {len(args)} items, got {len(value)}")
            out = [
                _coerce(v, a, path, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))
            ]
        elif args:
            out = [_coerce(v, args[0], path, f"{key}[{i}]") for i, v in enumerate(value)]
        else:
            out = list(value)
        return tuple(out) if (hint is tuple or origin is tuple) else out
    if hint is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(path, key, f"expected a mapping, got {value!r}")
        if len(args) == 2:
            return {k: _coerce(v, args[1], path, f"{key}.{k}") for k, v in value.items()}
        return dict(value)
    if isinstance(hint, type):
        if not isinstance(value, hint):
            raise ConfigError(path, key, f"expected {_type_name(hint)}, got {value!r}")
        return value
    return value


def build_dataclass(cls: type, data: Any, path: str | None, key: str) -> Any:
    """Validate a YAML mapping against dataclass ``cls`` (field names and type hints) and build it.

    Unknown keys, missing required fields and wrong types raise :class:`ConfigError` with the
    dotted key path; a ``ValueError`` from the dataclass's own ``__post_init__`` check becomes a
    ConfigError too (its message may start with ``section.key:`` to name the key).
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, key, f"expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    flds = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kw = {}
    for k, v in data.items():
        sub = f"{key}.{k}" if key else str(k)
        if k not in flds:
            raise ConfigError(path, sub, f"unknown key (known: {', '.join(flds)})")
        kw[k] = _coerce(v, hints.get(k, Any), path, sub)
    for name, f in flds.items():
        if name not in kw and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(path, f"{key}.{name}" if key else name, "required key is missing")
    try:
        return cls(**kw)
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        head, _, rest = msg.partition(" ")
        head = head.rstrip(":")
        if rest and (head == key or head.startswith(key + ".")):
            raise ConfigError(path, head, rest) from exc
        raise ConfigError(path, key, msg) from exc


# ---------------------------------------------------------------------------------------------


def _external(name: str, data: Any, path: str | None) -> Any:
    cls = section_class(name)
    if cls is None:
        if data:
            raise ConfigError(path, name, "this section's stage is not available in this installation")
        return None
    obj = build_dataclass(cls, data, path, name)
    check = getattr(obj, "validate", None)
    if callable(check):  # the stage's own cross-field checks (raise ConfigError naming the key)
        try:
            check(path or "<config>", name)
        except (ValueError, TypeError) as exc:
            raise ConfigError(path, name, str(exc)) from exc
    return obj


def _camera(entry: Any, path: str | None, key: str) -> CameraEntry:
    cam = build_dataclass(CameraEntry, entry, path, key)
    if not cam.name or "/" in cam.name:
        raise ConfigError(path, f"{key}.name", f"expected a plain camera name, got {cam.name!r}")
    if cam.source not in SOURCE_KINDS:
        raise ConfigError(
            path, f"{key}.source", f"unknown source {cam.source!r} (known: {', '.join(SOURCE_KINDS)})"
        )
    if cam.source == "openni2" and not (cam.uri or cam.serial):
        raise ConfigError(path, f"{key}.uri", "an openni2 camera needs 'uri' or 'serial'")
    if cam.source in ("oni", "recording") and not cam.path:
        raise ConfigError(path, f"{key}.path", f"a {cam.source} camera needs 'path'")
    return cam


def _check_one_camera_each(cameras: list[CameraEntry], path: str | None) -> None:
    """Two entries must not read one device or one file: a device opens once, OpenNI2 plays a
    file to one player only, and the same frames at two rig poses would fuse into nonsense."""
    seen: dict[tuple, int] = {}
    for i, cam in enumerate(cameras):
        keys = []
        if cam.path:  # a recording directory holds every camera: one entry per camera of it
            which = str(cam.options.get("camera", cam.name)) if cam.source == "recording" else ""
            keys.append(("path", cam.source, os.path.realpath(cam.path), which))
        for k in ("uri", "serial"):
            if getattr(cam, k):
                keys.append((k, cam.source, getattr(cam, k)))
        for key in keys:
            if key in seen:
                j = seen[key]
                raise ConfigError(path, f"cameras[{i}].{key[0]}",
                                  f"camera {cam.name!r} reads the same {key[0]} as camera "
                                  f"{cameras[j].name!r} ({key[2]}): each camera needs its own")  # fmt: skip
            seen[key] = i


def parse_config(doc: Any, path: str | None = None) -> Config:
    """Validate a parsed YAML document (a mapping, or ``None`` for an empty file) into a Config."""
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise ConfigError(
            path, "", f"expected a mapping of sections at the top level, got {type(doc).__name__}"
        )
    known = {f.name for f in dataclasses.fields(Config)} - {"path"}
    for k in doc:
        if k not in known:
            raise ConfigError(path, str(k), f"unknown section (known: {', '.join(sorted(known))})")
    cfg = Config(path=path)
    for name in ("server", "pipeline", "simulation", "logging", "health"):
        if name in doc:
            cls = type(getattr(cfg, name))
            setattr(cfg, name, build_dataclass(cls, doc[name], path, name))
    for name in ("rig", "subject"):
        if name in doc:
            setattr(cfg, name, _coerce(doc[name] if doc[name] is not None else "", str, path, name))
    cams = doc.get("cameras") or []
    if not isinstance(cams, list):
        raise ConfigError(path, "cameras", f"expected a list of cameras, got {cams!r}")
    cfg.cameras = [_camera(c, path, f"cameras[{i}]") for i, c in enumerate(cams)]
    names = [c.name for c in cfg.cameras]
    if len(set(names)) != len(names):
        raise ConfigError(path, "cameras", f"camera names must be unique, got {names}")
    for name in EXTERNAL_SECTIONS:
        setattr(cfg, name, _external(name, doc.get(name), path))
    base = Path(path).parent if path else Path.cwd()
    for name in ("rig", "subject"):
        value = getattr(cfg, name)
        if value:
            p = Path(value) if Path(value).is_absolute() else base / value
            if not p.is_file():
                raise ConfigError(path, name, f"file not found: {p}")
            setattr(cfg, name, str(p))
    if cfg.cameras:
        if not cfg.rig:
            raise ConfigError(
                path, "rig", "cameras are configured but no rig file (intrinsics, extrinsics) is given"
            )
        from mdcad.formats.v1 import load_rig

        rig_names = {c.name for c in load_rig(cfg.rig)}
        for i, c in enumerate(cfg.cameras):
            if c.name not in rig_names:
                raise ConfigError(
                    path,
                    f"cameras[{i}].name",
                    f"camera {c.name!r} is not in the rig file {cfg.rig} "
                    f"(it has: {', '.join(sorted(rig_names))})",
                )
    for i, cam in enumerate(cfg.cameras):
        if cam.path:
            p = Path(cam.path) if Path(cam.path).is_absolute() else base / cam.path
            if not p.exists():
                raise ConfigError(path, f"cameras[{i}].path", f"not found: {p}")
            cam.path = str(p)
    _check_one_camera_each(cfg.cameras, path)
    for i, cam in enumerate(cfg.cameras):
        if cam.source == "zenoh" and not (cfg.transport and cfg.transport.endpoints):
            raise ConfigError(path, f"cameras[{i}].source",
                              "a zenoh camera needs transport.listen or transport.connect")
    motion = cfg.simulation.motion
    if motion and not motion.lower().endswith(".bvh"):
        try:
            from mdcad.sim.motion import MOTIONS
        except ImportError:
            MOTIONS = ()
        if MOTIONS and motion not in MOTIONS:
            raise ConfigError(
                path,
                "simulation.motion",
                f"unknown motion {motion!r} (known: {', '.join(MOTIONS)}, or a .bvh file)",
            )
    elif motion:
        p = Path(motion) if Path(motion).is_absolute() else base / motion
        if not p.is_file():
            raise ConfigError(path, "simulation.motion", f"file not found: {p}")
        cfg.simulation.motion = str(p)
    if cfg.subject:
        from mdcad.model.subject import BodyDimensions

        BodyDimensions.from_yaml(cfg.subject)
    return cfg


def load_config(path: str | Path | None) -> Config:
    """Read and validate a config file; ``None`` gives the built-in defaults (simulated rig)."""
    if path is None:
        return parse_config({}, None)
    path = str(path)
    return parse_config(read_yaml_document(path), path)


def read_yaml_document(path: str):
    """The parsed YAML of a config (or node) file; an unreadable file or invalid YAML raises
    :class:`ConfigError`."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ConfigError(path, "", "file not found") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "", f"cannot read: {getattr(exc, 'strerror', None) or exc}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(path, "", f"not valid YAML{where}: {getattr(exc, 'problem', None) or exc}") from exc


def default_config() -> Config:
    return parse_config({}, None)


def _plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    return obj


def config_document(cfg: Config) -> dict:
    """``cfg`` as plain YAML data, every section and key with its effective value (defaults filled
    in), without the file's path: what ``mdcad config show`` prints."""
    doc = _plain(cfg)
    doc.pop("path", None)
    return doc
