"""``mdcad health``: each check's verdict, one line per problem naming the fix, and the exit status."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from mdcad import health as H
from mdcad.errors import CLError


def test_invalid_config_is_a_problem_naming_file_and_key(tmp_path):
    f = tmp_path / "m.yaml"
    f.write_text("server:\n  max_subscribers: many\n")
    check, cfg = H.check_config(str(f))
    assert cfg is None and not check.ok
    (line,) = check.problems
    assert str(f) in line and "server.max_subscribers" in line and "mdcad config check" in line


def test_missing_opencl_names_the_fix(monkeypatch):
    from mdcad.likelihood import device as D

    def none():
        raise CLError("no OpenCL platform found")

    monkeypatch.setattr(D, "list_platforms", none)
    c = H.check_opencl(None, required=True)
    assert not c.ok and "pocl" in c.problems[0] and "\n" not in c.problems[0]
    assert not H.check_opencl(None, required=False).required


def test_self_test_failure_is_one_line(monkeypatch):
    from mdcad.likelihood import device as D

    monkeypatch.setattr(D, "list_platforms", lambda: [{"devices": [1]}])
    monkeypatch.setattr(
        D, "choose_device", lambda spec, source="": SimpleNamespace(device=None, __str__=None)
    )
    from mdcad.likelihood import checking

    monkeypatch.setattr(
        checking, "self_test", lambda dev: (False, 9.0, "build failed with options X:\n\nerror: bad\nmore")
    )
    c = H.check_opencl(None)
    assert not c.ok and "\n" not in c.problems[0] and "error: bad" in c.problems[0]


def test_openni2_missing(monkeypatch):
    import mdcad.sensors.openni2 as O

    monkeypatch.setattr(O, "find_library_dir", lambda configured=None: None)
    c = H.check_openni2(required=True)
    assert not c.ok and "apt install libopenni2-0" in c.problems[0]
    report = H.HealthReport([c, H.check_openni2(required=False)])
    assert len(report.problems) == 1


def test_openni2_found_on_this_machine():
    from mdcad.sensors.openni2 import find_library_dir

    if find_library_dir() is None:
        pytest.skip("libOpenNI2 is not installed here")
    c = H.check_openni2(required=True)
    assert c.ok and any("OniFile" in d for d in c.data["drivers"])


def test_daemon_status_is_reported():
    from daemon_helpers import fake_parts

    from mdcad.config import default_config
    from mdcad.server.daemon import Daemon

    d = Daemon(default_config(), host="127.0.0.1", port=0, parts=fake_parts())
    d.start()
    try:
        host, port = d.server.address
        import time

        time.sleep(0.5)
        c = H.check_daemon(None, host, port, 1.0)
        assert c.ok and c.data["status"]["class"] == "STATUS" and "c0" in c.data["status"]["cameras"]
    finally:
        d.stop()
    c = H.check_daemon(None, host, port, 0.2)  # stopped: a note, not a problem
    assert c.ok and not c.required and "no daemon" in c.summary


def test_command_exit_status_and_json(tmp_path, capsys, monkeypatch):
    from mdcad.cli import main

    f = tmp_path / "bad.yaml"
    f.write_text("nonsense: 1\n")
    assert main(["health", "--config", str(f), "--no-self-test", "--port", "1", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert not out["ok"] and any("nonsense" in p for p in out["problems"])


@pytest.mark.parametrize("backend", ["numpy", pytest.param("opencl", marks=pytest.mark.opencl)])
def test_status_and_health_report_the_likelihood_backend(backend, monkeypatch):
    from daemon_helpers import fake_parts
    from protocol_check import VALIDATOR

    from mdcad.config import default_config
    from mdcad.model.shape import ShapeModel
    from mdcad.model.subject import BodyDimensions
    from mdcad.server.daemon import Daemon
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.tracker import make_likelihood

    monkeypatch.delenv("MDCAD_CL_DEVICE", raising=False)
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    parts = fake_parts()
    parts.likelihood = {"backend": "opencl", "device": "chosen at the build"}
    d = Daemon(default_config(), host="127.0.0.1", port=0, parts=parts)
    d.start()
    try:
        host, port = d.server.address
        # before the likelihood exists (body dimensions still being estimated): the build's choice
        st = H.check_daemon(None, host, port, 1.0).data["status"]
        assert st["likelihood"] == {"backend": "opencl", "device": "chosen at the build"}
        shape = ShapeModel.from_dimensions(BodyDimensions.standard())
        device = "" if backend == "opencl" else "numpy"
        parts.tracker.lik = make_likelihood(TrackerConfig(device=device), shape)
        import time

        time.sleep(0.3)  # STATUS is cached for 0.2 s
        c = H.check_daemon(None, host, port, 1.0)
        st = c.data["status"]
        VALIDATOR.validate(st)
        assert st["likelihood"]["backend"] == backend
        if backend == "opencl":
            dev = parts.tracker.lik.device
            assert st["likelihood"]["device"] == f"{dev.name.strip()} ({dev.platform.name.strip()})"
        assert f"likelihood {backend} on {st['likelihood']['device']}" in c.summary
    finally:
        d.stop()
