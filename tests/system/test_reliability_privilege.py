"""Issue 7 item 8: privilege. The systemd unit runs the daemon unprivileged and hardened; the
config, rig and subject files are only ever parsed with ``yaml.safe_load`` (tags that would build
Python objects are a clear ConfigError); nothing from the network is used as a file path."""

from __future__ import annotations

import ast
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mdcad.config import ServerConfig, load_config
from mdcad.errors import ConfigError
from mdcad.server import protocol as P
from mdcad.server.server import PoseServer, ServerThread

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "mdcad.service"


def unit_settings(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("#", ";", "[")) and "=" in line:
            k, v = line.split("=", 1)
            out.setdefault(k.strip(), []).append(v.strip())
    return out


# ------------------------------------------------------------------------------ the unit
def test_unit_is_unprivileged_and_hardened():
    s = unit_settings(UNIT.read_text())
    # an unprivileged user: a dynamic one, never root; no privileged Exec prefixes (+ ! !!)
    assert s.get("DynamicUser") == ["yes"] or (s.get("User") and s["User"][0] not in ("root", "0"))
    assert s.get("User", ["mdcad"])[0] not in ("root", "0")
    assert s.get("Group", ["mdcad"])[0] not in ("root", "0")
    for k in ("ExecStart", "ExecStartPre", "ExecStartPost", "ExecReload", "ExecStop"):
        for v in s.get(k, []):
            assert not v.startswith(("+", "!", "@+")), (k, v)
    assert "PermissionsStartOnly" not in s
    # no capabilities at all, and none can be gained
    assert s["CapabilityBoundingSet"] == [""] and s.get("AmbientCapabilities", [""]) == [""]
    hardening = "NoNewPrivileges ProtectHome PrivateTmp ProtectKernelTunables ProtectKernelModules "
    hardening += "ProtectKernelLogs ProtectControlGroups ProtectClock ProtectHostname RestrictNamespaces "
    hardening += "RestrictRealtime RestrictSUIDSGID LockPersonality"
    for key in hardening.split():
        assert s.get(key) == ["yes"], key
    assert s["ProtectSystem"] == ["strict"]  # the whole file system read-only ...
    assert "ReadWritePaths" not in s  # ... with no exception but the cache directory
    assert s["CacheDirectory"] == ["mdcad"]
    assert s["SystemCallFilter"] == ["@system-service"] and s["SystemCallArchitectures"] == ["native"]
    families = s["RestrictAddressFamilies"][0].split()
    assert set(families) <= {"AF_UNIX", "AF_INET", "AF_INET6", "AF_NETLINK"}  # no AF_PACKET, raw sockets
    assert s["DevicePolicy"] == ["closed"]
    assert all(not d.startswith(("/dev/mem", "/dev/sd", "char-mem", "block-")) for d in s["DeviceAllow"])
    assert s["UMask"] == ["0077"]
    # the config is read from /etc, never written (ProtectSystem=strict)
    assert s["ExecStart"][0].endswith("run --config /etc/mdcad/mdcad.yaml")


def _unit_for_here(tmp_path: Path) -> Path:
    text = UNIT.read_text().replace("ExecStart=/opt/mdcad/bin/mdcad", f"ExecStart={sys.executable} -m mdcad")
    unit = tmp_path / "mdcad.service"
    unit.write_text(text)
    return unit


def test_systemd_analyze_verify_and_security(tmp_path):
    """`systemd-analyze verify` is clean, and the offline exposure score is at most 3.0 ('OK';
    10 = fully exposed). ExecStart points at this interpreter (the installed path is not here)."""
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip(
            "systemd-analyze not installed (check with: systemd-analyze verify systemd/mdcad.service)"
        )
    unit = _unit_for_here(tmp_path)
    r = subprocess.run([tool, "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "mdcad.service" not in r.stdout + r.stderr, r.stdout + r.stderr
    r = subprocess.run([tool, "security", "--offline=yes", str(unit)], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    m = re.search(r"Overall exposure level for mdcad\.service: ([0-9.]+)", r.stdout + r.stderr)
    if m is None:
        pytest.skip(f"systemd-analyze security --offline not supported here: {r.stderr.strip()[:120]}")
    assert float(m.group(1)) <= 3.0, r.stdout[-3000:]


# ------------------------------------------------------------------------------ YAML is data
EVIL = '!!python/object/apply:os.system ["touch {probe}"]'


def test_python_tags_are_refused_in_config_rig_and_subject(tmp_path):
    from mdcad.formats.v1 import load_rig
    from mdcad.model.subject import BodyDimensions

    probe = tmp_path / "executed"
    evil = EVIL.format(probe=probe)
    cases = {
        "mdcad.yaml": (f"server: {evil}\n", load_config),
        "rig.yaml": (f"cameras:\n  - {evil}\n", load_rig),
        "subject.yaml": (f"subject: {evil}\n", BodyDimensions.from_yaml),
        "new.yaml": ("server: !!python/object/new:dict {}\n", load_config),
        "name.yaml": ("server: !!python/name:os.system\n", load_config),
    }
    for name, (text, loader) in cases.items():
        f = tmp_path / name
        f.write_text(text)
        with pytest.raises(ConfigError) as e:
            loader(f)
        assert str(f) in str(e.value) and "python/" in str(e.value), e.value
    assert not probe.exists()


def test_package_uses_only_safe_yaml_loading():
    """No yaml.load / unsafe_load / full_load / yaml.Loader / UnsafeLoader anywhere in the package, and no
    eval or exec."""
    bad = []
    for py in (ROOT / "mdcad").rglob("*.py"):
        tree = ast.parse(py.read_text(), str(py))
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id == "yaml"
            ):
                if node.attr in ("load", "load_all", "unsafe_load", "full_load", "Loader", "UnsafeLoader",
                                 "FullLoader", "unsafe_load_all", "full_load_all"):  # fmt: skip
                    bad.append(f"{py.relative_to(ROOT)}:{node.lineno} yaml.{node.attr}")
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in ("eval", "exec")
            ):
                bad.append(f"{py.relative_to(ROOT)}:{node.lineno} {node.func.id}()")
    assert not bad, bad


# ------------------------------------------------------------------------------ paths from the network
FILE_CALLS = {"open", "Path", "PurePath", "listdir", "scandir", "stat", "load_config", "load_rig",
              "Recording", "read_text", "read_bytes", "imread", "from_yaml", "system", "popen", "Popen",
              "run", "eval", "exec", "__import__", "import_module", "loads_pickle", "load"}  # fmt: skip


def test_request_handling_code_touches_no_files():
    """The modules that see datagrams (protocol.py: parsing; server.py: handling) call nothing that opens,
    lists or executes a file, so no field of a datagram can be used as a path."""
    found = []
    for mod in ("protocol.py", "server.py"):
        py = ROOT / "mdcad" / "server" / mod
        for node in ast.walk(ast.parse(py.read_text())):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
                if name in FILE_CALLS:
                    found.append(f"{mod}:{node.lineno} {name}()")
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", "") or ""]
                for n in names:
                    assert n.split(".")[0] not in (
                        "pathlib",
                        "subprocess",
                        "pickle",
                        "shutil",
                        "yaml",
                        "io",
                    ), (mod, n)
    assert not found, found


def test_datagrams_carrying_paths_cause_no_file_access(tmp_path):
    """Requests whose fields hold file paths (config, rig, path, cookie, pad, ...) sent to a live server
    socket: an audit hook sees no file opened or listed by the server thread, and the probe paths are
    neither created nor read."""
    probe = tmp_path / "probe.yaml"
    probe.write_text("server: {port: 1}\n")
    paths = [str(probe), "/etc/passwd", "/etc/shadow", "../../etc/passwd", str(tmp_path / "new-file"),
             "/proc/self/environ", "file:///etc/passwd", str(tmp_path)]  # fmt: skip
    events: list[tuple[str, tuple]] = []
    sends: list[tuple] = []
    active = threading.Event()

    def hook(event, args):
        if active.is_set() and threading.current_thread().name == "server" and event in (
            "open", "os.listdir", "os.scandir", "os.remove", "os.rename", "os.mkdir", "subprocess.Popen",
            "os.system", "exec", "compile", "import", "shutil.copyfile", "os.chmod",
        ):  # fmt: skip
            events.append((event, args[:1]))
        elif active.is_set() and event == "socket.sendto" and threading.current_thread().name == "server":
            sends.append(args[1:2])

    sys.addaudithook(hook)  # process-wide and permanent; inert unless ``active`` is set
    server = PoseServer(ServerConfig(host="127.0.0.1", port=0), lambda: {"state": "running", "uptime_s": 1.0,
                                                                          "fps": 0.0})  # fmt: skip
    server.bind()
    stop = threading.Event()
    th = ServerThread(server, stop)
    th.start()
    addr = server.address
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    replies = 0
    try:
        time.sleep(0.2)  # the server thread is up and has done its imports
        active.set()
        for p in paths:
            for field in (
                "config",
                "path",
                "rig",
                "subject",
                "file",
                "recording",
                "uri",
                "cookie",
                "pad",
                "class",
            ):
                for cls in ("WATCH", "STATUS", "RELOAD"):
                    msg = {"class": cls, "enable": True, field: p}
                    if field == "pad":
                        msg[field] = p + " " * 300
                    s.sendto(P.encode(msg), addr)
        deadline = time.monotonic() + 3.0
        while server.counters["requests"] < len(paths) * 30 and time.monotonic() < deadline:
            try:
                s.recv(4096)
                replies += 1
            except TimeoutError:
                pass
        while True:  # the replies already queued (the server may have finished before the loop ran)
            try:
                s.recv(4096)
                replies += 1
            except TimeoutError:
                break
        time.sleep(0.1)
        active.clear()
    finally:
        active.clear()
        stop.set()
        th.join(1.0)
        server.close()
        s.close()
    assert server.counters["requests"] == len(paths) * 30
    assert not events, events[:10]
    assert replies > 0 and len(sends) >= replies  # the hook does watch the server thread
    assert not (tmp_path / "new-file").exists() and not server.subs
    assert probe.read_text() == "server: {port: 1}\n"
