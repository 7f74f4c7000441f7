"""Authenticated sensor nodes: mutual TLS between the nodes and the fusion node, with keys made by
tools/make-node-certs; a publisher without a certificate of the rig's CA cannot inject clouds
(real Zenoh sessions on loopback)."""

import shutil
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed")

from mdcad.distributed import wire as W  # noqa: E402
from mdcad.distributed.config import TransportConfig  # noqa: E402
from mdcad.distributed.remote import RemoteSource, Transport  # noqa: E402
from mdcad.distributed.session import alive_key, clock_key, cloud_key, free_tcp_port, open_session  # noqa: E402
from mdcad.errors import MdcadError  # noqa: E402
from mdcad.geometry import Camera  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")


def _wait(cond, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return bool(cond())


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    subprocess.run([str(ROOT / "tools" / "make-node-certs"), str(d / "rig"), "fusion", "node-k0"], check=True,
                   capture_output=True, timeout=60)  # fmt: skip
    subprocess.run([str(ROOT / "tools" / "make-node-certs"), str(d / "other"), "rogue"], check=True,
                   capture_output=True, timeout=60)  # fmt: skip
    assert (d / "rig" / "node-k0.key").stat().st_mode & 0o077 == 0  # private keys are private
    return d


def _tls(d, name, ca="rig"):
    return {"root_ca": str(d / "rig" / "ca.pem"), "certificate": str(d / ca / f"{name}.pem"),
            "private_key": str(d / ca / f"{name}.key")}  # fmt: skip


def _publisher(cfg, name="node-k0"):
    """A session acting as node ``name``: token, clock, and a function putting a valid cloud message."""
    s = open_session(cfg)
    q = s.declare_queryable(clock_key("mdcad", name),
                            lambda query: query.reply(query.key_expr, struct.pack("<d", time.time())))
    tok = s.liveliness().declare_token(alive_key("mdcad", name))
    cam = _cam()

    def put(seq):
        now = time.time()
        s.put(cloud_key("mdcad", name, "k0"), W.encode(W.CameraMessage(
            name, "k0", seq, now, now, now, 0.0, cam.width, cam.height, (cam.fx, cam.fy, cam.cx, cam.cy),
            cam.T_world_camera, host_clock=True, points=np.ones((5, 3), np.float32))))  # fmt: skip

    return s, put, (q, tok)


def _cam():
    return Camera("k0", 64, 48, 57.5, 57.5, 31.5, 23.5)


def test_mutual_tls_admits_the_rigs_nodes_and_no_one_else(certs):
    port = free_tcp_port()
    fusion = TransportConfig(listen=[f"tls/127.0.0.1:{port}"], tls=_tls(certs, "fusion"),
                             clock_interval_s=0.1)
    assert fusion.authenticated and fusion.check_exposure() is None
    tr = Transport(fusion)
    src = RemoteSource("k0", _cam(), node="node-k0", transport=tr)
    rogues = []
    try:
        # without credentials: plain TCP to the TLS port, TLS without a client certificate, and a
        # certificate of another CA; each tries to pose as node-k0 and to publish its camera
        attempts = {
            "plain tcp": TransportConfig(connect=[f"tcp/127.0.0.1:{port}"]),
            "no client certificate": None,
            "another CA": TransportConfig(connect=[f"tls/127.0.0.1:{port}"],
                                          tls=_tls(certs, "rogue", "other")),
        }
        for cfg in attempts.values():
            if cfg is None:  # root CA only: the server is verified, the client shows nothing
                import json

                z = zenoh.Config()
                z.insert_json5("scouting/multicast/enabled", "false")
                z.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
                z.insert_json5("transport/link/tls",
                               json.dumps({"root_ca_certificate": str(certs / "rig/ca.pem")}))
                s = zenoh.open(z)
                cam = _cam()

                def put(seq, s=s, cam=cam):
                    s.put(cloud_key("mdcad", "node-k0", "k0"), W.encode(W.CameraMessage(
                        "node-k0", "k0", seq, 1.0, time.time(), time.time(), 0.0, cam.width, cam.height,
                        (cam.fx, cam.fy, cam.cx, cam.cy), cam.T_world_camera,
                        points=np.ones((5, 3), np.float32))))

                rogues.append(s)
            else:
                try:
                    s, put, keep = _publisher(cfg)
                except MdcadError:
                    continue  # refused at once: nothing to inject with
                rogues.append((s, keep))
            tr.attach("k0", "node-k0", _cam())
            for seq in range(20):
                put(seq)
                time.sleep(0.02)
        time.sleep(1.0)
        assert not tr.node("node-k0").alive, "a rogue's liveliness token reached the fusion node"
        assert tr.cameras["k0"].messages == 0 and tr.garbage == 0 and tr.unknown == 0, \
            "a rogue's cloud got in"
        # the rig's own node, with its certificate, is heard
        node, put, keep = _publisher(TransportConfig(connect=[f"tls/127.0.0.1:{port}"],
                                                     tls=_tls(certs, "node-k0")))
        rogues.append((node, keep))
        assert _wait(lambda: tr.node("node-k0").alive and tr.node("node-k0").offset is not None)
        src.open()
        assert _wait(lambda: (put(100), bool(src._cam.queue))[1], 10)
        f = src.read(1.0)
        assert f is not None and f.points.shape == (5, 3)
    finally:
        for r in rogues:
            (r[0] if isinstance(r, tuple) else r).close()
        tr.close()


def test_tls_endpoints_without_certificates_are_refused_before_any_session():
    cfg = TransportConfig(connect=["tls/127.0.0.1:7447"], tls={"root_ca": "/x/ca.pem"})
    assert "mutual TLS" in cfg.check_exposure()
    mixed = TransportConfig(listen=["tls/0.0.0.0:7447", "tcp/0.0.0.0:7448"],
                            tls={"root_ca": "a", "certificate": "b", "private_key": "c"})  # fmt: skip
    assert not mixed.authenticated and mixed.check_exposure()  # one plain door is a door
