"""sd_notify against a fake notify socket, and the daemon's READY / WATCHDOG / STATUS / STOPPING."""

from __future__ import annotations

import os
import socket
import time

import pytest

from mdcad.server.notify import Notifier, watchdog_interval


@pytest.fixture
def notify_socket(tmp_path):
    path = str(tmp_path / "notify")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(2)
    yield path, s
    s.close()


def recv_all(sock, timeout=0.2) -> list[str]:
    out = []
    sock.settimeout(timeout)
    while True:
        try:
            out.append(sock.recv(4096).decode())
        except TimeoutError:
            return out


def test_messages_reach_the_socket(notify_socket):
    path, sock = notify_socket
    n = Notifier(path)
    assert n.enabled
    assert n.ready("serving")
    assert n.watchdog() and n.status("ok: 30 fps") and n.stopping()
    assert recv_all(sock) == ["READY=1\nSTATUS=serving", "WATCHDOG=1", "STATUS=ok: 30 fps", "STOPPING=1"]
    n.close()


def test_abstract_socket_name():
    name = f"mdcad-test-{os.getpid()}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + name)
    try:
        assert Notifier("@" + name).ready()
        s.settimeout(1)
        assert s.recv(100) == b"READY=1"
    finally:
        s.close()


def test_without_notify_socket_everything_is_a_noop(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    n = Notifier()
    assert not n.enabled and not n.ready() and not n.watchdog()


def test_vanished_manager_is_counted_not_raised(tmp_path):
    n = Notifier(str(tmp_path / "gone"))
    assert not n.ready() and n.errors == 1


def test_watchdog_interval():
    assert watchdog_interval({}) is None
    assert watchdog_interval({"WATCHDOG_USEC": "4000000"}) == pytest.approx(2.0)
    assert watchdog_interval({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid())}) == pytest.approx(
        2.0
    )
    assert watchdog_interval({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_interval({"WATCHDOG_USEC": "bogus"}) is None


def test_daemon_notifies_ready_watchdog_status_stopping(notify_socket, monkeypatch):
    """The daemon's main loop against the fake socket, with in-test pipeline parts (test doubles)."""
    from daemon_helpers import fake_parts

    from mdcad.config import default_config
    from mdcad.server.daemon import Daemon

    path, sock = notify_socket
    monkeypatch.setenv("WATCHDOG_USEC", "200000")  # ping every 0.1 s
    d = Daemon(default_config(), port=0, parts=fake_parts(), notifier=Notifier(path))
    d.start()
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        d.tick()
        time.sleep(0.02)
    d.stop()
    msgs = recv_all(sock)
    assert msgs[0].startswith("READY=1")
    pings = [m for m in msgs if m == "WATCHDOG=1"]
    assert 4 <= len(pings) <= 8
    assert any(m.startswith("STATUS=") for m in msgs)
    assert msgs[-1].startswith("STOPPING=1")


def test_watchdog_withheld_when_a_stage_is_stuck(notify_socket, monkeypatch):
    from daemon_helpers import fake_parts

    from mdcad.config import PipelineConfig, default_config
    from mdcad.server.daemon import Daemon

    path, sock = notify_socket
    monkeypatch.setenv("WATCHDOG_USEC", "200000")
    cfg = default_config()
    cfg.pipeline = PipelineConfig(watchdog_stall_s=0.3)
    parts = fake_parts(track_delay=5.0)  # the tracker hangs on its first frame
    d = Daemon(cfg, port=0, parts=parts, notifier=Notifier(path))
    d.start()
    t_end = time.monotonic() + 1.5
    while time.monotonic() < t_end:
        d.tick()
        time.sleep(0.02)
    msgs = recv_all(sock)
    d.stop()
    pings = [m for m in msgs if m == "WATCHDOG=1"]
    assert len(pings) <= 5  # pings stop ~0.3 s after the tracker hangs


# ------------------------------------------------------------------------------ the systemd unit
UNIT = __import__("pathlib").Path(__file__).resolve().parents[2] / "systemd" / "mdcad.service"


def _unit_settings() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith(("#", "[")) and "=" in line:
            k, v = line.split("=", 1)
            out.setdefault(k, []).append(v)
    return out


def test_unit_has_the_required_settings():
    s = _unit_settings()
    assert (
        s["Type"] == ["notify"] and s["Restart"] == ["on-failure"] and s["RestartPreventExitStatus"] == ["78"]
    )
    assert int(s["WatchdogSec"][0]) > 0 and s["EnvironmentFile"] == ["-/etc/default/mdcad"]
    assert s["ExecStart"][0].endswith("mdcad run --config /etc/mdcad/mdcad.yaml")
    assert s["DynamicUser"] == ["yes"] and s["SupplementaryGroups"] == ["video plugdev"]
    for key in ("NoNewPrivileges", "ProtectHome", "PrivateTmp"):
        assert s[key] == ["yes"], key
    assert s["ProtectSystem"] == ["strict"]
    assert s["RestrictAddressFamilies"] == ["AF_UNIX AF_INET AF_INET6 AF_NETLINK"]
    assert "char-usb_device rw" in s["DeviceAllow"] and s["DevicePolicy"] == ["closed"]
    assert "PrivateDevices" not in s  # it would hide the cameras


def test_unit_passes_systemd_analyze_verify(tmp_path):
    import shutil
    import subprocess
    import sys

    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip(
            "systemd-analyze is not installed (verify with: systemd-analyze verify systemd/mdcad.service)"
        )
    # the installed path of ExecStart does not exist here: point it at this interpreter
    text = UNIT.read_text().replace("ExecStart=/opt/mdcad/bin/mdcad", f"ExecStart={sys.executable} -m mdcad")
    unit = tmp_path / "mdcad.service"
    unit.write_text(text)
    r = subprocess.run([tool, "verify", str(unit)], capture_output=True, text=True, timeout=60)
    ours = [ln for ln in (r.stdout + r.stderr).splitlines() if "mdcad.service" in ln]
    assert r.returncode == 0 and not ours, r.stdout + r.stderr
