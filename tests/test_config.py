"""Configuration: the documented default file, errors naming file and key, introspected sections."""

from __future__ import annotations

import dataclasses
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
import yaml

from mdcad import config as C
from mdcad.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FILE = ROOT / "config" / "mdcad.yaml"


def test_default_file_is_valid_and_equals_the_built_in_defaults():
    cfg = C.load_config(DEFAULT_FILE)
    ref = C.default_config()
    for f in dataclasses.fields(C.Config):
        if f.name != "path":
            assert getattr(cfg, f.name) == getattr(ref, f.name), f.name
    assert cfg.simulated and cfg.server.host == "127.0.0.1" and cfg.server.port == 7110


def _walk(cls, doc, key, missing):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init or f.name == "path":
            continue
        k = f"{key}.{f.name}" if key else f.name
        if not isinstance(doc, dict) or f.name not in doc:
            missing.append(k)
            continue
        hint = hints.get(f.name)
        if hint is not None and dataclasses.is_dataclass(hint):
            _walk(hint, doc[f.name], k, missing)


def _commented_keys(text: str, section: str) -> set[str]:
    """Keys written as ``  # key: value`` lines under ``section:`` (up to the next section)."""
    block = re.search(rf"^{section}:.*?\n((?:[ #].*\n|\n)*)", text, re.M).group(1)
    return set(re.findall(r"^  # (\w+):", block, re.M))


def test_every_key_is_documented_in_the_default_file():
    text = DEFAULT_FILE.read_text()
    doc = yaml.safe_load(text)
    missing: list[str] = []
    _walk(C.Config, doc, "", missing)
    missing = [m for m in missing if m.split(".")[0] not in C.EXTERNAL_SECTIONS]
    for name in C.EXTERNAL_SECTIONS:  # the stages' sections: documented as comments, set by default
        assert name in doc and not doc[name], name
        cls = C.section_class(name)
        if cls is not None:
            fields = {f.name for f in dataclasses.fields(cls) if f.init}
            missing += [f"{name}.{k}" for k in sorted(fields - _commented_keys(text, name))]
            assert not _commented_keys(text, name) - fields, f"{name}: documented keys that do not exist"
    assert not missing, f"keys missing from config/mdcad.yaml: {missing}"


@pytest.mark.parametrize(
    "text,key,problem",
    [
        ("servr: {}\n", "servr", "unknown section"),
        ("server:\n  prot: 1\n", "server.prot", "unknown key"),
        ("server:\n  port: '7110'\n", "server.port", "expected an integer"),
        ("server:\n  port: 70000\n", "server.port", "not a UDP port"),
        ("server:\n  lease_s: true\n", "server.lease_s", "expected a number"),
        ("server:\n  lease_s: .nan\n", "server.lease_s", "finite"),
        ("server:\n  push: [{host: a}]\n", "server.push[0].port", "required key is missing"),
        ("server:\n  multicast: {group: 10.0.0.1}\n", "server.multicast.group", "not a multicast address"),
        ("server:\n  rate_limit: {table_size: x}\n", "server.rate_limit.table_size", "expected an integer"),
        ("pipeline:\n  track_queue: 0\n", "pipeline.track_queue", ">= 1"),
        ("logging: {level: loud}\n", "logging.level", "expected one of"),
        ("tracker:\n  particles: 3\n", "tracker.particles", ">= 10"),
        ("tracker:\n  partcles: 3\n", "tracker.partcles", "unknown key"),
        # mechanisms taken out (docs/tracking.md): a file that still names one is refused
        ("tracker:\n  garment: {enabled: true}\n", "tracker.garment", "unknown key"),
        ("fusion:\n  still_dormant: 0.015\n", "fusion.still_dormant", "unknown key"),
        ("fusion:\n  room_box: [[0, 0], [1, 1, 1]]\n", "fusion.room_box[0]", "3 items"),
        ("grouping:\n  rate_hz: fast\n", "grouping.rate_hz", "expected a number"),
        ("cameras: {a: 1}\n", "cameras", "expected a list"),
        ("cameras:\n  - {name: a, source: kinect}\n", "cameras[0].source", "unknown source"),
        ("cameras:\n  - {name: a, source: oni}\n", "cameras[0].path", "needs 'path'"),
        ("cameras:\n  - {name: a, source: oni, path: x.oni}\n", "rig", "no rig file"),
        ("rig: nowhere.yaml\n", "rig", "file not found"),
        ("simulation: {motion: moonwalk}\n", "simulation.motion", "unknown motion"),
        ("simulation: {motion: gone.bvh}\n", "simulation.motion", "file not found"),
        ("simulation: {render_priority: low}\n", "simulation.render_priority", "must be one of camera, idle"),
        ("tracker: {cloud_anchor: 2}\n", "tracker.cloud_anchor", "[0, 1]"),
        ("tracker: {filter: {gap_growth: -1}}\n", "tracker.filter.gap_growth", "in [0, 1]"),
        ("- 1\n", "", "expected a mapping"),
        ("server: [\n", "", "not valid YAML at line"),
    ],
)
def test_errors_name_file_and_key(tmp_path, text, key, problem):
    f = tmp_path / "mdcad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as ei:
        C.load_config(f)
    assert ei.value.path == str(f) and ei.value.key == key and problem in ei.value.problem, str(ei.value)
    assert str(f) in str(ei.value)


def test_cameras_must_be_in_the_rig(tmp_path):
    from mdcad.formats.v1 import save_rig
    from mdcad.geometry import Camera

    save_rig(tmp_path / "rig.yaml", [Camera("left", 640, 480, 575.8, 575.8, 319.5, 239.5, 0.001, np.eye(4))])
    f = tmp_path / "mdcad.yaml"
    f.write_text("rig: rig.yaml\ncameras:\n  - {name: left, source: openni2, uri: 'freenect://0'}\n")
    cfg = C.load_config(f)
    assert cfg.rig == str(tmp_path / "rig.yaml") and cfg.cameras[0].source_options() == {
        "uri": "freenect://0"
    }
    assert not cfg.simulated
    f.write_text("rig: rig.yaml\ncameras:\n  - {name: right, source: openni2, serial: 'A00'}\n")
    with pytest.raises(ConfigError, match=r"cameras\[0\].name.*not in the rig file"):
        C.load_config(f)
    (tmp_path / "left.oni").write_bytes(b"")
    entry = "{name: left, source: oni, path: left.oni, options: {loop: true}}"
    f.write_text(f"rig: rig.yaml\ncameras:\n  - {entry}\n")
    cam = C.load_config(f).cameras[0]
    assert cam.source_options() == {"path": str(tmp_path / "left.oni"), "loop": True}
    f.write_text("rig: rig.yaml\ncameras:\n  - {name: left, source: oni, path: gone.oni}\n")
    with pytest.raises(ConfigError, match=r"cameras\[0\].path: not found"):
        C.load_config(f)


def test_two_cameras_may_not_read_one_device_or_file(tmp_path):
    from mdcad.formats.v1 import save_rig
    from mdcad.geometry import Camera

    save_rig(tmp_path / "rig.yaml", [Camera(n, 640, 480, 575.8, 575.8, 319.5, 239.5, 0.001, np.eye(4))
                                     for n in ("left", "right")])  # fmt: skip
    (tmp_path / "left.oni").write_bytes(b"")
    (tmp_path / "rec").mkdir()
    (tmp_path / "alias.oni").symlink_to(tmp_path / "left.oni")
    f = tmp_path / "mdcad.yaml"
    bad = {
        "cameras[1].path": "[{name: left, source: oni, path: left.oni}, "
                           "{name: right, source: oni, path: alias.oni}]",
        "cameras[1].uri": "[{name: left, source: openni2, uri: 'freenect://0'}, "
                          "{name: right, source: openni2, uri: 'freenect://0'}]",
        "cameras[1].serial": "[{name: left, source: openni2, serial: A1}, "
                             "{name: right, source: openni2, serial: A1}]",
    }  # fmt: skip
    for key, cams in bad.items():
        f.write_text(f"rig: rig.yaml\ncameras: {cams}\n")
        with pytest.raises(ConfigError) as ei:
            C.load_config(f)
        problem = ei.value.problem
        assert ei.value.key == key and "'right'" in problem and "'left'" in problem, ei.value
    # one recording directory holds every camera: one entry per camera of it is right
    f.write_text("rig: rig.yaml\ncameras: [{name: left, source: recording, path: rec}, "
                 "{name: right, source: recording, path: rec}]\n")  # fmt: skip
    assert [c.name for c in C.load_config(f).cameras] == ["left", "right"]
    f.write_text("rig: rig.yaml\ncameras: [{name: left, source: recording, path: rec}, "
                 "{name: right, source: recording, path: rec, options: {camera: left}}]\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"cameras\[1\].path"):
        C.load_config(f)


def test_missing_file_and_empty_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        C.load_config(tmp_path / "absent.yaml")
    (tmp_path / "empty.yaml").write_text("")
    assert C.load_config(tmp_path / "empty.yaml").simulated


def test_yaml_is_never_executed(tmp_path):
    f = tmp_path / "evil.yaml"
    f.write_text("server: !!python/object/apply:os.system ['touch pwned']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        C.load_config(f)
    assert not (tmp_path / "pwned").exists() and not Path("pwned").exists()


@dataclass
class _Inner:
    a: int = 1


@dataclass
class _Probe:
    """A stand-in for another stage's config dataclass: every supported hint."""

    mode: Literal["x", "y"] = "x"
    opt: float | None = None
    items: list[int] = field(default_factory=list)
    pair: tuple[float, float] = (0.0, 0.0)
    inner: _Inner = field(default_factory=_Inner)
    table: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.opt is not None and self.opt < 0:
            raise ValueError(f"probe.opt must be >= 0, got {self.opt}")


def test_sections_are_validated_by_introspecting_dataclasses():
    p = C.build_dataclass(
        _Probe,
        {"mode": "y", "opt": 2, "items": [1, 2], "pair": [1, 2], "inner": {"a": 5}, "table": {"k": [1]}},
        "f.yaml",
        "probe",
    )
    assert p == _Probe("y", 2.0, [1, 2], (1.0, 2.0), _Inner(5), {"k": [1]})
    cases = [
        ({"mode": "z"}, "probe.mode"),
        ({"opt": "1"}, "probe.opt"),
        ({"items": [1, "b"]}, "probe.items[1]"),
        ({"pair": [1]}, "probe.pair"),
        ({"inner": {"b": 1}}, "probe.inner.b"),
        ({"opt": -1}, "probe.opt"),
        ({"table": 3}, "probe.table"),
    ]
    for data, key in cases:
        with pytest.raises(ConfigError) as ei:
            C.build_dataclass(_Probe, data, "f.yaml", "probe")
        assert ei.value.key == key and ei.value.path == "f.yaml"


def test_tracker_section_follows_the_tracker_dataclass():
    cls = C.section_class("tracker")
    if cls is None:
        pytest.skip("the tracker is not installed")
    cfg = C.parse_config({"tracker": {"particles": 500, "device": "numpy"}}, "f.yaml")
    assert isinstance(cfg.tracker, cls) and cfg.tracker.particles == 500
    names = [f.name for f in dataclasses.fields(cls)]
    with pytest.raises(ConfigError, match="known: " + ", ".join(names[:3])):
        C.parse_config({"tracker": {"nope": 1}}, "f.yaml")


def test_config_check_command_exit_status(tmp_path, capsys):
    from mdcad.cli import main

    f = tmp_path / "m.yaml"
    f.write_text("server:\n  port: 7111\n")
    assert main(["config", "check", str(f)]) == 0
    assert "OK" in capsys.readouterr().out
    f.write_text("server:\n  port: x\n")
    assert main(["config", "check", str(f)]) == 78
    err = capsys.readouterr().err
    assert "server.port" in err and str(f) in err
    assert main(["config", "show", str(DEFAULT_FILE)]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["server"]["port"] == 7110 and "tracker" in shown
