"""Real sensor-node processes and a fusion process on loopback endpoints only: poses on UDP and on
the Zenoh pose key, a node killed shows in STATUS and `mdcad health`, tracking goes on with the
other camera, the node restarted rejoins the running fusion node."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed")

from mdcad.distributed.config import TransportConfig  # noqa: E402
from mdcad.distributed.session import free_tcp_port, open_session  # noqa: E402
from mdcad.errors import MdcadError  # noqa: E402
from mdcad.server.client import PoseClient, free_udp_port, query_status  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "config" / "examples" / "distributed"


def _start(args, log):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "mdcad", *args], stdout=log, stderr=subprocess.STDOUT,
                            env=env, cwd=ROOT)  # fmt: skip


def _status(port):
    try:
        return query_status("127.0.0.1", port, 1.0)
    except (MdcadError, OSError):
        return None


def _until(cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    return None


def _stop(p):
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            return p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
    return p.returncode


@pytest.mark.slow
def test_two_node_processes_and_a_fusion_process(tmp_path):
    zport, uport = free_tcp_port(), free_udp_port()
    ep = f"tcp/127.0.0.1:{zport}"
    fusion = tmp_path / "fusion.yaml"
    fusion.write_text(
        f"rig: {EXAMPLES / 'rig.yaml'}\nsubject: {EXAMPLES / 'subject.yaml'}\n"
        "cameras:\n  - {name: k0, source: zenoh, options: {node: node-k0}}\n"
        "  - {name: k1, source: zenoh, options: {node: node-k1}}\n"
        f"transport: {{listen: [{ep}]}}\n"
    )
    nodes = {}
    for k in (0, 1):
        f = tmp_path / f"node-k{k}.yaml"
        f.write_text(f"node: {{name: node-k{k}, cameras: [k{k}]}}\n"
                     "simulation: {cameras: 2, seed: 0, render_process: false}\n"
                     f"transport: {{connect: [{ep}]}}\n")  # fmt: skip
        nodes[k] = f
    logs = {n: open(tmp_path / f"{n}.log", "w") for n in ("fusion", "k0", "k1", "k1b")}
    procs = {"fusion": _start(["run", "--config", str(fusion), "--port", str(uport)], logs["fusion"])}
    procs["k0"] = _start(["node", "--config", str(nodes[0])], logs["k0"])
    procs["k1"] = _start(["node", "--config", str(nodes[1])], logs["k1"])
    watcher = open_session(TransportConfig(connect=[ep]))
    zposes = []
    _sub = watcher.declare_subscriber(  # kept referenced for the test's length
        "mdcad/poses", lambda s: zposes.append(bytes(s.payload.to_bytes())))
    try:
        with PoseClient("127.0.0.1", uport, timeout=2.0) as c:
            assert _until(lambda: _status(uport), 120), "fusion node does not answer"
            # the watcher's subscription reaches the fusion node's session some time after it is
            # declared: the UDP poses are collected once the Zenoh key delivers, so both streams
            # cover the same stretch
            assert _until(lambda: zposes, 150), "no pose on the Zenoh key mdcad/poses"
            c.subscribe()
            got = list(c.poses(count=20, idle_timeout=150))
        assert len(got) == 20 and all(p["class"] == "POSE" for p in got)
        zs = {z["seq"]: z for z in (json.loads(b) for b in list(zposes))}
        common = [p for p in got if p["seq"] in zs]
        assert common, "the Zenoh key and the UDP stream share no pose"
        assert all(zs[p["seq"]] == p for p in common)  # the same POSE object on both
        # (whether the track has locked on yet depends on the machine's load, not on the transport)
        st = _status(uport)
        from protocol_check import VALIDATOR

        VALIDATOR.validate(st)
        assert st["transport"]["nodes"]["node-k1"]["state"] == "online"
        assert abs(st["transport"]["nodes"]["node-k1"]["offset_ms"]) < 16.7  # one clock: offset ~ 0

        procs["k1"].kill()  # dies without a goodbye
        t0 = time.monotonic()
        off = _until(lambda: (s := _status(uport)) and s["cameras"]["k1"]["state"] == "offline" and s, 10)
        seen = time.monotonic() - t0
        assert off, "a killed node never showed offline"
        assert seen < 3.0, f"the killed node showed offline after {seen:.2f} s"
        VALIDATOR.validate(off)
        assert off["state"] == "degraded" and off["transport"]["nodes"]["node-k1"]["state"] == "offline"
        health = subprocess.run([sys.executable, "-m", "mdcad", "health", "--json", "--no-self-test",
                                 "--port", str(uport)], capture_output=True, text=True, timeout=120,
                                env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=tmp_path)  # fmt: skip
        report = json.loads(health.stdout)
        daemon = next(ch for ch in report["checks"] if ch["name"] == "daemon")
        assert any(p.startswith("node node-k1 is offline") for p in daemon["problems"]), daemon
        assert any(p.startswith("camera k1 of node node-k1 is offline") for p in daemon["problems"]), daemon
        assert not any("USB" in p for p in daemon["problems"] if "k1" in p), daemon  # no cable advice
        with PoseClient("127.0.0.1", uport, timeout=2.0) as c:  # tracking goes on with camera k0
            c.subscribe()
            after = list(c.poses(count=10, idle_timeout=30))
        assert len(after) == 10 and after[-1]["seq"] > got[-1]["seq"]

        procs["k1"] = _start(["node", "--config", str(nodes[1])], logs["k1b"])  # restarted
        back = _until(lambda: (s := _status(uport)) and s["cameras"]["k1"]["state"] == "online" and s, 90)
        assert back, "the restarted node did not rejoin"
        assert back["transport"]["nodes"]["node-k1"]["joins"] == 2
        assert procs["fusion"].poll() is None  # the fusion node was never restarted
    finally:
        watcher.close()
        codes = {n: _stop(p) for n, p in procs.items()}
        for f in logs.values():
            f.close()
    assert codes["fusion"] == 0 and codes["k0"] == 0, codes


@pytest.mark.slow
def test_a_node_cut_off_is_dropped_by_its_lease_and_rejoins(tmp_path):
    """SIGSTOP freezes a node process as a cut cable would: no goodbye, the socket open. The lease
    (transport.lease_ms, 1 s) drops it; SIGCONT brings it back into the same fusion side."""
    from mdcad.distributed.remote import Transport

    port = free_tcp_port()
    tr = Transport(TransportConfig(listen=[f"tcp/127.0.0.1:{port}"], clock_interval_s=0.2))
    f = tmp_path / "n0.yaml"
    f.write_text("node: {name: n0, cameras: [k0]}\nsimulation: {cameras: 2, seed: 0, render_process: false}\n"
                 f"transport: {{connect: [tcp/127.0.0.1:{port}]}}\n")  # fmt: skip
    log = open(tmp_path / "n0.log", "w")
    p = _start(["node", "--config", str(f)], log)
    try:
        assert _until(lambda: tr.node("n0").alive, 120), "the node never joined"
        p.send_signal(signal.SIGSTOP)
        t0 = time.monotonic()
        assert _until(lambda: not tr.node("n0").alive, 10), "a frozen node was never dropped"
        dropped = time.monotonic() - t0
        assert 0.3 < dropped < 3.0, dropped  # by the lease, not at once (nothing told it) and not never
        p.send_signal(signal.SIGCONT)
        assert _until(lambda: tr.node("n0").alive, 30), "the node did not rejoin"
        assert tr.node("n0").joins == 2
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)
        code = _stop(p)
        log.close()
        tr.close()
    assert code == 0
