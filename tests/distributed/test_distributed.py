"""The distributed transport on loopback with real Zenoh sessions: node liveliness, clock
offsets, refusals of garbage and of a wrong layout version, the zenoh source, the configs."""

import logging
import re
import struct
import time
import zlib

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed")

from mdcad import config as C  # noqa: E402
from mdcad.distributed import wire as W  # noqa: E402
from mdcad.distributed.config import TransportConfig  # noqa: E402
from mdcad.distributed.remote import RemoteSource, Transport  # noqa: E402
from mdcad.distributed.session import alive_key, clock_key, cloud_key, free_tcp_port, open_session  # noqa: E402
from mdcad.errors import ConfigError, SourceError  # noqa: E402
from mdcad.geometry import Camera  # noqa: E402


def _wait(cond, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.02)
    return cond()


class FakeNode:
    """A node's side by hand: a session, a liveliness token, a clock queryable (its clock off by
    ``offset`` s) and a publisher per camera, publishing crafted messages."""

    def __init__(self, port, name="n0", offset=0.0):
        self.name, self.offset = name, offset
        self.session = open_session(TransportConfig(connect=[f"tcp/127.0.0.1:{port}"]))
        self.q = self.session.declare_queryable(clock_key("mdcad", name), self._clock)
        self.token = self.session.liveliness().declare_token(alive_key("mdcad", name))
        self.seq = 0

    def _clock(self, query):
        query.reply(query.key_expr, struct.pack("<d", time.time() + self.offset))

    def put(self, camera, data=None, cam=None, points=None):
        if data is None:
            self.seq += 1
            now = time.time() + self.offset
            data = W.encode(W.CameraMessage(self.name, camera, self.seq, 100.0 + self.seq / 30, now, now, 0.0,
                                            cam.width, cam.height, (cam.fx, cam.fy, cam.cx, cam.cy),
                                            cam.T_world_camera, points=points if points is not None
                                            else np.ones((10, 3), np.float32)))  # fmt: skip
        self.session.put(cloud_key("mdcad", self.name, camera), data)

    def close(self):
        self.session.close()


def _cam(name="k0"):
    return Camera(name, 64, 48, 57.5, 57.5, 31.5, 23.5)


@pytest.fixture
def fusion_side():
    port = free_tcp_port()
    tr = Transport(TransportConfig(listen=[f"tcp/127.0.0.1:{port}"], clock_interval_s=0.1), half_frame=1 / 60)
    src = RemoteSource("k0", _cam(), node="n0", transport=tr)
    yield port, tr, src
    tr.close()


def test_frames_flow_through_the_source_contract_with_stamps_on_this_clock(fusion_side):
    port, tr, src = fusion_side
    node = FakeNode(port)
    try:
        assert _wait(lambda: tr.node("n0").alive and tr.node("n0").offset is not None)
        src.open()
        pts = np.arange(30, dtype=np.float32).reshape(10, 3)
        _wait(lambda: (node.put("k0", cam=src.camera, points=pts), src._cam.queue)[1], 5)
        f = src.read(timeout=2.0)
        assert f is not None and f.camera == "k0" and np.array_equal(f.points, pts)
        assert f.t == pytest.approx(100.0 + f.seq / 30)  # a replayed camera keeps its capture time
        assert abs(f.host_ts - time.monotonic()) < 2.0  # mapped onto this process's monotonic clock
        assert src.health() == {"node": "n0"}
        st = tr.status()["nodes"]["n0"]
        assert st["state"] == "online" and abs(st["offset_ms"]) < 16.7 and "reason" not in st
        assert st["cameras"] == ["k0"]
        assert tr.stats()["k0"]["messages"] >= 1 and tr.stats()["k0"]["bytes"] > 120
    finally:
        node.close()


def test_a_node_that_goes_shows_offline_within_a_second_and_rejoins(fusion_side):
    port, tr, src = fusion_side
    node = FakeNode(port)
    assert _wait(lambda: tr.node("n0").alive)
    src.open()
    node.close()
    t0 = time.monotonic()
    assert _wait(lambda: not tr.node("n0").alive, 3.0)
    assert time.monotonic() - t0 < 1.0
    assert src.health()["state"] == "offline"
    with pytest.raises(SourceError, match="left"):
        src.read(0.1)
    with pytest.raises(SourceError, match="not connected"):
        src.open()
    node = FakeNode(port)  # restarted: the same fusion side takes it back
    try:
        assert _wait(lambda: tr.node("n0").alive and not tr.node("n0").refused)
        src.open()
        _wait(lambda: (node.put("k0", cam=src.camera), src._cam.queue)[1], 5)
        assert src.read(2.0) is not None
        assert tr.status()["nodes"]["n0"]["joins"] == 2
    finally:
        node.close()


def test_a_node_whose_clock_is_off_by_more_than_half_a_frame_is_refused(fusion_side):
    port, tr, src = fusion_side
    node = FakeNode(port, offset=0.040)  # 40 ms > 16.7 ms
    try:
        assert _wait(lambda: tr.node("n0").offset is not None and len(tr.node("n0").samples) >= 3)
        src.open()
        n = tr.node("n0")
        # the estimate is good to half its round trip (NTP's bound), whatever the machine's load
        assert abs(n.offset - 0.040) <= n.rtt / 2 + 1e-3, (n.offset, n.rtt)
        h = src.health()
        assert h["state"] == "degraded" and re.search(
            r"clock off by \+\d+\.\d ms \(more than 16\.7 ms, half a frame\)", h["reason"]), h  # fmt: skip
        node.put("k0", cam=src.camera)
        assert _wait(lambda: src._cam.refused >= 1, 5)
        assert src.read(0.2) is None  # its frames are dropped
        assert tr.status()["nodes"]["n0"]["state"] == "refused"
    finally:
        node.close()


def test_estimate_mode_corrects_the_offset():
    port = free_tcp_port()
    tr = Transport(TransportConfig(listen=[f"tcp/127.0.0.1:{port}"], clock="estimate", clock_interval_s=0.1))
    src = RemoteSource("k0", _cam(), node="n0", transport=tr)
    node = FakeNode(port, offset=-2.5)
    try:
        assert _wait(lambda: tr.node("n0").offset is not None and not tr.node("n0").refused)
        src.open()
        _wait(lambda: (node.put("k0", cam=src.camera), src._cam.queue)[1], 5)
        f = src.read(2.0)
        # the node stamped arrival 2.5 s early; corrected, the frame is a few ms old at most
        assert abs(time.monotonic() - f.host_ts) < 0.5
    finally:
        node.close()
        tr.close()


def test_garbage_and_a_wrong_layout_version_are_refused_with_a_clear_line(fusion_side, caplog):
    port, tr, src = fusion_side
    node = FakeNode(port)
    try:
        assert _wait(lambda: tr.node("n0").alive)
        src.open()
        with caplog.at_level(logging.WARNING, logger="mdcad.transport"):
            node.put("k0", data=b"\x80\x04garbage")
            good = bytearray(W.encode(W.CameraMessage("n0", "k0", 1, 1.0, 1.0, 1.0, 1.0, 64, 48,
                                                      (57.5, 57.5, 31.5, 23.5), np.eye(4),
                                                      points=np.zeros((1, 3), np.float32))))  # fmt: skip
            good[4] = 2
            body = bytes(good[:-4])
            node.put("k0", data=body + struct.pack("<I", zlib.crc32(body)))
            assert _wait(lambda: tr.garbage >= 2, 5)
        lines = [r.getMessage() for r in caplog.records]
        assert any("refused a message on mdcad/cloud/n0/k0: not a camera message" in m for m in lines)
        assert any("layout version 2, this build reads version 1" in m for m in lines)
        assert not src._cam.queue and tr.status()["garbage"] == 2
    finally:
        node.close()


def test_a_message_whose_calibration_differs_from_the_rig_is_refused(fusion_side):
    port, tr, src = fusion_side
    node = FakeNode(port)
    try:
        assert _wait(lambda: tr.node("n0").alive and not tr.node("n0").refused)
        src.open()
        moved = Camera("k0", 64, 48, 57.5, 57.5, 31.5, 23.5)
        moved.T_world_camera[0, 3] = 0.1
        node.put("k0", cam=moved)
        assert _wait(lambda: src._cam.refused >= 1, 5)
        assert "extrinsics differ" in src.health()["reason"]
    finally:
        node.close()


# ---------------------------------------------------------------------------- configuration
def test_transport_section_is_validated(tmp_path):
    for text, key in [("transport: {listen: [127.0.0.1:7447]}", "transport.listen[0]"),
                      ("transport: {clock: gps}", "transport.clock"),
                      ("transport: {tls: {key: x}}", "transport.tls.key")]:  # fmt: skip
        f = tmp_path / "c.yaml"
        f.write_text(text)
        with pytest.raises(ConfigError) as e:
            C.load_config(f)
        assert e.value.key == key
    rig = tmp_path / "rig.yaml"
    rig.write_text((C.Path(__file__).parents[2] / "config/examples/distributed/rig.yaml").read_text())
    f = tmp_path / "c.yaml"
    f.write_text(f"rig: {rig}\ncameras: [{{name: k0, source: zenoh}}]\n")
    with pytest.raises(ConfigError, match="needs transport.listen or transport.connect"):
        C.load_config(f)


def test_example_configs_match_the_built_in_simulated_rig():
    from mdcad.distributed.node import load_node_config
    from mdcad.formats.v1 import load_rig
    from mdcad.model.subject import BodyDimensions
    from mdcad.sim.rig import SimulatedRig

    root = C.Path(__file__).parents[2] / "config/examples/distributed"
    fusion = C.load_config(root / "fusion.yaml")
    assert [c.source for c in fusion.cameras] == ["zenoh", "zenoh"] and fusion.transport.loopback_only
    sim = SimulatedRig(cameras=2, seed=0)
    for c in load_rig(fusion.rig):
        s = sim.camera(c.name)
        assert (c.width, c.height, c.fx, c.fy, c.cx, c.cy) == (s.width, s.height, s.fx, s.fy, s.cx, s.cy)
        assert np.allclose(c.T_world_camera, s.T_world_camera, atol=1e-9)
    truth = sim.subject
    given = BodyDimensions.from_yaml(fusion.subject)
    assert given == truth
    for k in (0, 1):
        n = load_node_config(root / f"node-k{k}.yaml")
        assert n.node.cameras == [f"k{k}"] and n.node.name == f"node-k{k}"
        assert n.daemon.transport.connect == fusion.transport.listen


def test_a_node_refuses_an_exposed_unauthenticated_transport(tmp_path):
    from mdcad.distributed.node import load_node_config

    f = tmp_path / "n.yaml"
    f.write_text("node: {name: n}\ntransport: {connect: [tcp/192.0.2.1:7447]}\n")
    with pytest.raises(ConfigError, match="beyond loopback without authentication"):
        load_node_config(f)
    f.write_text("node: {name: n}\ntransport: {connect: [tcp/192.0.2.1:7447], insecure: true}\n")
    assert load_node_config(f).daemon.transport.insecure
    f.write_text("node: {name: n}\ntransport: {connect: [tls/192.0.2.1:7447]}\n")
    with pytest.raises(ConfigError, match="mutual TLS"):
        load_node_config(f)
    f.write_text("node: {name: n, cameras: [k7]}\ntransport: {connect: [tcp/127.0.0.1:7447]}\n")
    with pytest.raises(ConfigError) as e:
        load_node_config(f)
    assert e.value.key == "node.cameras[0]"


def test_node_and_fusion_commands_refuse_an_exposed_transport_with_exit_78(tmp_path, capsys):
    from mdcad.cli import main
    from mdcad.server.daemon import _transport

    f = tmp_path / "n.yaml"
    f.write_text("node: {name: n}\ntransport: {connect: [tcp/192.0.2.1:7447]}\n")
    assert main(["node", "--config", str(f)]) == 78
    err = capsys.readouterr().err
    assert "transport" in err and "insecure: true" in err and "Traceback" not in err
    rig = C.Path(__file__).parents[2] / "config/examples/distributed/rig.yaml"
    g = tmp_path / "f.yaml"
    g.write_text(f"rig: {rig}\ncameras: [{{name: k0, source: zenoh}}]\n"
                 "transport: {listen: [tcp/0.0.0.0:7447]}\n")
    with pytest.raises(ConfigError, match="beyond loopback"):
        _transport(C.load_config(g))


@pytest.mark.parametrize("rescue", [0.0, 0.30])
def test_local_and_remote_cameras_mixed_fuse_as_all_local(rescue):
    """Camera k0 local (its depth), camera k1 from a node (camera_points run there, through the
    wire): the same cloud as both local; with the view rescue on, k1's points are the local ones
    less those only the rescue adds (a node's cloud has no readings outside the working volume)."""
    from mdcad.distributed.remote import RemoteFrame
    from mdcad.fusion.fusion import Fusion, FusionConfig
    from mdcad.sim.rig import SimulatedRig

    rig = SimulatedRig(cameras=2, seed=0)
    cams = list(rig.cameras)
    depth = {c.name: rig.render(c.name, 1.0)[0] for c in cams}
    cfg = FusionConfig(view_rescue=rescue)
    local = Fusion(cams, cfg).fuse(depth, t=1.0)
    pts, _ = Fusion(cams, cfg).camera_points("k1", depth["k1"])  # on the node
    c = cams[1]
    msg = W.decode(W.encode(W.CameraMessage("node-k1", "k1", 1, 1.0, 0.0, 0.0, 1.0, c.width, c.height,
                                            (c.fx, c.fy, c.cx, c.cy), c.T_world_camera,
                                            points=pts)))  # fmt: skip
    remote = RemoteFrame("k1", 1, 1.0, 1.0, 1.0, np.zeros((0, 0), np.float32), None, msg.points)
    mixed = Fusion(cams, cfg).fuse({"k0": depth["k0"], "k1": remote}, t=1.0)
    assert len(local) > 500 and set(mixed.cameras) == {"k0", "k1"}

    def of(cloud, cam):
        p = cloud.points[cloud.camera_ids == cloud.cameras.index(cam)]
        return {tuple(r) for r in p.round(6).tolist()}

    assert of(mixed, "k0") == of(local, "k0")
    if rescue == 0:
        assert of(mixed, "k1") == of(local, "k1")
    else:
        assert of(mixed, "k1") <= of(local, "k1")
        assert len(of(local, "k1")) - len(of(mixed, "k1")) <= local.extra.get("rescued", 0)


def test_config_check_validates_node_files(capsys):
    from mdcad.cli import main

    root = C.Path(__file__).parents[2] / "config/examples/distributed"
    assert main(["config", "check", str(root / "node-k0.yaml")]) == 0
    assert "sensor node node-k0, cloud of k0, tcp/127.0.0.1:7447" in capsys.readouterr().out
    assert main(["config", "check", str(root / "fusion.yaml")]) == 0
