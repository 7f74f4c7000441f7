"""Clients that really run against a real daemon: the VMC output decoded, the C# client compiled with
Mono's mcs (Unity's API level) and run, the Godot 3 client node moving a skeleton headless, and the
Blender script importing `mdcad track --bvh` output. Each engine test skips with one line when its
binary is absent (tools/install-system-deps installs them)."""

from __future__ import annotations

import json
import os
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pythonosc.osc_bundle import OscBundle

from mdcad.model.humanoid import BONES
from mdcad.server import protocol as P
from mdcad.server.client import free_udp_port
from mdcad.server.vmc import to_unity

ROOT = Path(__file__).resolve().parents[2]
CLIENTS = ROOT / "clients"
pytestmark = pytest.mark.slow  # one daemon for the module, started once (~20 s on a loaded machine)


def _env(**extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


def _need(*binaries):
    missing = [b for b in binaries if shutil.which(b) is None]
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed (tools/install-system-deps installs it)")


class Daemon:
    def __init__(self, tmp: Path):
        self.port, self.vmc_port = free_udp_port(), free_udp_port()
        self.vmc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vmc.bind(("127.0.0.1", self.vmc_port))  # bound before the daemon sends
        self.vmc.settimeout(2.0)
        cfg = tmp / "mdcad.yaml"
        cfg.write_text("simulation: {cameras: 2, motion: procedural-wave, seed: 1}\n"
                       "tracker: {particles: 300, max_points: 800}\n")  # fmt: skip
        self.log = open(tmp / "daemon.log", "w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mdcad", "run", "--config", str(cfg), "--port", str(self.port),
             "--vmc", f"127.0.0.1:{self.vmc_port}"],
            env=_env(), stdout=subprocess.DEVNULL, stderr=self.log,
        )  # fmt: skip

    def subscribe(self, timeout=90.0) -> socket.socket:
        """A subscribed socket, once the daemon answers (its lease lasts 10 s: see renew)."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(0.5)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            assert self.proc.poll() is None, self.text()[-2000:]
            s.sendto(P.watch_request(), ("127.0.0.1", self.port))
            try:
                msgs = [json.loads(s.recvfrom(2048)[0]) for _ in range(2)]
            except TimeoutError:
                continue
            cookie = next(m["cookie"] for m in msgs if m["class"] == "CHALLENGE")
            self.watch = P.watch_request(cookie=cookie)
            s.sendto(self.watch, ("127.0.0.1", self.port))
            s.settimeout(5.0)
            return s
        raise AssertionError("daemon did not answer\n" + self.text()[-2000:])

    def text(self) -> str:
        if self.log.closed:
            return self.final
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def stop(self):
        self.vmc.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.final = self.text()
        self.log.close()


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = Daemon(tmp_path_factory.mktemp("daemon"))
    try:
        d.subscribe(timeout=120.0).close()  # warmed up: it serves
        yield d
    finally:
        d.stop()
    assert "Traceback" not in d.text()


def test_vmc_bundles_follow_the_json_stream(daemon):
    """The daemon's VMC bundles (python-osc decodes them): every bone by its HumanBodyBones name, unit
    quaternions, the root under the pelvis and the hips at its height for the pose of the same time."""
    sub = daemon.subscribe()
    daemon.vmc.settimeout(0.01)
    try:
        while True:  # the bundles sent before the subscription: not needed
            daemon.vmc.recv(65536)
    except TimeoutError:
        pass
    poses, bundles, matched = {}, [], 0
    end = time.monotonic() + 120
    try:
        renew = time.monotonic() + 3.0
        while matched < 3 and time.monotonic() < end:
            if time.monotonic() > renew:
                sub.sendto(daemon.watch, ("127.0.0.1", daemon.port))
                renew = time.monotonic() + 3.0
            # both streams read as they come (a loop draining one of them would never end while
            # the daemon keeps the cameras' rate, and the other's socket would drop what it missed)
            ready, _, _ = select.select([sub, daemon.vmc], [], [], 0.1)
            if sub in ready:
                msg = json.loads(sub.recv(2048))
                if msg["class"] == "POSE" and not msg["lost"]:
                    poses[round(msg["t"], 3)] = msg
            if daemon.vmc in ready:
                bundles.append([(m.address, list(m.params)) for m in OscBundle(daemon.vmc.recv(65536))])
            matched = sum(_check_bundle(b, poses) for b in bundles[-120:])
    finally:
        sub.close()
    assert matched >= 3, (len(bundles), matched, sorted(poses)[:5])


def _check_bundle(b, poses) -> bool:
    """Checks one decoded bundle; True when it matched a JSON pose of the same time."""
    addr = [a for a, _ in b]
    assert addr[:2] == ["/VMC/Ext/OK", "/VMC/Ext/T"]
    if b[0][1][3] == 0:  # tracking lost: no bones
        assert len(b) == 2
        return False
    assert addr[2] == "/VMC/Ext/Root/Pos" and [p[0] for a, p in b[3:]] == list(BONES)
    for _, p in b[3:]:
        assert np.linalg.norm(p[4:8]) == pytest.approx(1.0, abs=1e-5)
    pose = poses.get(round(b[1][1][0], 3))
    if pose is None:
        return False
    pelvis = pose["joints"]["pelvis"]
    np.testing.assert_allclose(b[2][1][1:4], to_unity([pelvis[0], pelvis[1], 0.0]), atol=2e-4)
    assert b[3][1][2] == pytest.approx(pelvis[2], abs=2e-4)  # Hips: y = the pelvis' height
    return True


def test_csharp_client_compiled_with_mcs_receives_poses(daemon, tmp_path):
    _need("mcs", "mono")
    exe = tmp_path / "MdcadListen.exe"
    r = subprocess.run(["mcs", "-langversion:7", "-warnaserror+", f"-out:{exe}",
                        str(CLIENTS / "csharp" / "MdcadClient.cs"),
                        str(CLIENTS / "csharp" / "MdcadListen.cs")],
                       capture_output=True, text=True, timeout=180)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run(["mono", str(exe), "127.0.0.1", str(daemon.port), "5"], capture_output=True, text=True,
                       timeout=240)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    rows = re.findall(r"^POSE (\d+) t=\S+ bones=17 hips_unity=(\S+) norm_err=(\S+) joint_err_mm=(\S+)$",
                      r.stdout, re.M)  # fmt: skip
    assert len(rows) >= 3, r.stdout
    seqs = [int(s) for s, *_ in rows]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert max(float(e) for *_, e in rows) < 1.0, r.stdout  # bones -> joints in C#, < 1 mm
    assert max(float(n) for _, _, n, _ in rows) < 3e-4


def test_godot_client_node_moves_a_skeleton_headless(daemon, tmp_path):
    _need("godot3-server")
    project = tmp_path / "godot"
    shutil.copytree(CLIENTS / "godot", project)
    r = subprocess.run(["godot3-server", "--path", str(project), "-s", "check_client.gd"],
                       env=_env(HOME=str(tmp_path), MDCAD_HOST="127.0.0.1", MDCAD_PORT=str(daemon.port),
                                MDCAD_COUNT="5"),
                       capture_output=True, text=True, timeout=240)  # fmt: skip
    assert r.returncode == 0 and "GODOT_DONE poses=5" in r.stdout, r.stdout + r.stderr
    rows = re.findall(r"^GODOT_POSE seq=\d+ joint_err_mm=(\S+) hips=(\S+)$", r.stdout, re.M)
    assert len(rows) >= 3, r.stdout
    assert max(float(e) for e, _ in rows) < 1.0, r.stdout  # the skeleton's bones on the POSE's joints
    hips = np.array([[float(v) for v in h.split(",")] for _, h in rows])
    # y up: the pelvis about a standing person's height
    assert np.all((hips[:, 1] > 0.5) & (hips[:, 1] < 1.5))


def test_blender_imports_track_bvh_output(sim_recording, tmp_path):
    _need("blender")
    poses, bvh = tmp_path / "poses.jsonl", tmp_path / "poses.bvh"
    r = subprocess.run([sys.executable, "-m", "mdcad", "track", str(sim_recording), "--out", str(poses),
                        "--bvh", str(bvh), "--particles", "300"],
                       env=_env(), capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    frames = int(re.search(r"^Frames: (\d+)", bvh.read_text(), re.M).group(1))
    blend = tmp_path / "out.blend"
    r = subprocess.run(["blender", "-b", "--factory-startup", "--python",
                        str(CLIENTS / "blender" / "import_mdcad_bvh.py"), "--", str(bvh), str(blend)],
                       env=_env(HOME=str(tmp_path)), capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    m = re.search(r"^MDCAD_BVH armature=\S+ bones=(\d+) frames=(\d+) fps=(\d+)$", r.stdout, re.M)
    assert m, r.stdout[-2000:]
    assert int(m.group(1)) == 15 and int(m.group(2)) == frames and int(m.group(3)) == 30
    assert blend.is_file() and blend.stat().st_size > 0
    tracked = [p for p in map(json.loads, poses.read_text().splitlines()) if not p["lost"]]
    at = {(int(f), b): np.array([float(x), float(y), float(z)]) for f, b, x, y, z in
          re.findall(r"^MDCAD_BONE frame=(\d+) bone=(\w+) (\S+) (\S+) (\S+)$", r.stdout, re.M)}  # fmt: skip
    # BVH frames are an even grid from the first tracked pose, lost poses interpolated over
    # (docs/export.md): frame 1 is the first tracked pose; the last frame's time is compared
    # with the tracked joints interpolated at that time
    ft = float(re.search(r"^Frame Time: (\S+)", bvh.read_text(), re.M).group(1))
    t_last = tracked[0]["t"] + (frames - 1) * ft
    ts = np.array([p["t"] for p in tracked])

    def joints_at(t: float, name: str) -> np.ndarray:
        return np.array([np.interp(t, ts, [p["joints"][name][k] for p in tracked]) for k in range(3)])

    for frame, t in ((1, tracked[0]["t"]), (frames, t_last)):
        for bone, joint in (("Hips", "pelvis"), ("LeftHand", "lwrist"), ("RightHand", "rwrist")):
            x, y, z = joints_at(t, joint)
            # Blender: mdcad's world turned
            np.testing.assert_allclose(at[frame, bone], [y, -x, z], atol=0.01)
