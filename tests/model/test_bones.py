"""Bone rotations in POSE (protocol 1.1): the humanoid skeleton, its T-pose, and the round trip
rotations -> joint positions against the POSE's own joints."""

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from poses import random_poses

from mdcad.model import humanoid as H
from mdcad.model.kinematics import DOF, JOINTS, forward_kinematics
from mdcad.model.subject import BodyDimensions
from mdcad.server import protocol as P
from mdcad.tracker.pose import PoseEstimate

SCHEMA = json.loads((Path(__file__).resolve().parents[2] / "schema" / "protocol-v1.json").read_text())
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def _wire(x, dims, seq=1):
    """The POSE datagram of one state, decoded as a client sees it."""
    j = forward_kinematics(x, dims).joints[0]
    data = P.encode_pose(PoseEstimate(seq, 0.5, False, x, j, 0.8, 1200).to_message())
    msg = json.loads(data)
    VALIDATOR.validate(msg)
    return msg, data


def _reconstruct(msg):
    """Joint positions from the POSE's bones, a skeleton measured from its joints, its pelvis."""
    offsets = H.rest_offsets_from_joints(msg["joints"])
    P_ = H.joints_from_rotations(msg["joints"]["pelvis"], np.array(msg["bones"]), offsets)
    return {H.BONE_JOINT[b]: P_[i] for i, b in enumerate(H.BONES) if H.BONE_JOINT[b]}


@pytest.mark.parametrize("height", [1.30, 1.75, 2.05])
def test_rotations_reproduce_the_pose_joints_within_1_mm(height):
    dims = BodyDimensions.standard(height)
    worst, sizes = 0.0, []
    for n, x in enumerate(random_poses(300, seed=int(height * 100))):
        msg, data = _wire(x, dims, n)
        sizes.append(len(data))
        rebuilt = _reconstruct(msg)
        assert set(rebuilt) == set(JOINTS) | {"head"}
        for name, p in rebuilt.items():
            worst = max(worst, float(np.linalg.norm(p - np.array(msg["joints"][name]))))
    assert worst < 1e-3, f"worst joint {worst * 1e3:.3f} mm"
    assert max(sizes) <= P.MAX_DATAGRAM


def test_bones_are_unit_quaternions_in_unity_order():
    x = random_poses(50, seed=4)
    q = H.bone_rotations(x)
    assert q.shape == (50, len(H.BONES), 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    assert (q[..., 0] >= 0).all()
    values = [H.UNITY_VALUE[b] for b in H.BONES]
    assert values == sorted(values) and len(set(values)) == len(values)  # the enum's order
    msg, _ = _wire(x[0], BodyDimensions())
    assert len(msg["bones"]) == 17
    np.testing.assert_allclose(np.linalg.norm(msg["bones"], axis=1), 1.0, atol=3e-4)


def test_t_pose_is_the_identity_and_a_known_turn_is_its_quaternion():
    x = np.zeros(DOF)
    x[2] = 1.0
    x[7] = x[11] = np.pi / 2  # arms abducted straight out: the T-pose
    np.testing.assert_allclose(H.bone_rotations(x)[0], np.tile([1.0, 0, 0, 0], (17, 1)), atol=1e-12)
    x[3] = np.pi / 2  # turned to face +y: every world rotation is 90 degrees about z
    w = H.bone_rotations(x, "world")[0]
    np.testing.assert_allclose(w, np.tile([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], (17, 1)), atol=1e-12)
    local = H.bone_rotations(x)[0]
    assert np.allclose(local[0], w[0]) and np.allclose(local[1:], [1, 0, 0, 0])
    x[9] = np.pi / 2  # right elbow bent 90 degrees: the forearm swings forwards (+y after the turn)
    j = forward_kinematics(x, BodyDimensions()).joints[0]
    fore = j[JOINTS.index("rwrist")] - j[JOINTS.index("relbow")]
    np.testing.assert_allclose(fore / np.linalg.norm(fore), [0, 1, 0], atol=1e-12)


def test_local_rotations_compose_into_world_rotations():
    x = random_poses(20, seed=9)
    L, W = H.bone_rotations(x), H.bone_rotations(x, "world")
    for i, b in enumerate(H.BONES):
        parent = H.BONE_PARENT[b]
        if parent is None:
            np.testing.assert_allclose(L[:, i], W[:, i], atol=1e-12)
            continue
        q = H.quat_multiply(W[:, H.BONE_INDEX[parent]], L[:, i])
        q[q[:, 0] < 0] *= -1
        np.testing.assert_allclose(q, W[:, i], atol=1e-9)


def test_quaternion_matrix_round_trip_near_half_turns():
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 190), np.full(10, np.pi)])
    q = np.column_stack([np.cos(angles / 2), axes * np.sin(angles / 2)[:, None]])
    R = H.matrix_from_quat(q)
    back = H.quat_from_matrix(R)
    np.testing.assert_allclose(H.matrix_from_quat(back), R, atol=1e-12)


def test_head_joint_rides_on_the_torso_axis():
    dims = BodyDimensions.standard(1.75)
    x = random_poses(1, seed=2)[0]
    msg, _ = _wire(x, dims)
    pelvis, neck, head = (np.array(msg["joints"][k]) for k in ("pelvis", "neck", "head"))
    assert np.linalg.norm(head - neck) == pytest.approx(0.105, abs=2e-4)  # 0.06 of 1.75 m
    np.testing.assert_allclose(np.cross(head - neck, neck - pelvis), 0.0, atol=1e-4)


def test_lost_pose_has_no_bones():
    j = np.full((14, 3), np.nan)
    msg = json.loads(P.encode_pose(PoseEstimate(3, 1.0, True, np.full(DOF, np.nan), j).to_message()))
    VALIDATOR.validate(msg)
    assert msg["lost"] is True and "bones" not in msg and "joints" not in msg


def test_a_lost_pose_with_positions_sends_no_bones():
    """A pose the tracker marks lost (confirming, re-initialising) may still hold numbers: none of
    them, bones included, goes on the wire."""
    x = random_poses(1, seed=8)[0]
    j = forward_kinematics(x, BodyDimensions()).joints[0]
    msg = json.loads(P.encode_pose(PoseEstimate(5, 1.0, True, x, j).to_message()))
    VALIDATOR.validate(msg)
    assert msg["lost"] is True and not {"bones", "joints", "markers", "dof"} & set(msg)
    with pytest.raises(jsonschema.ValidationError):
        VALIDATOR.validate({**msg, "bones": [[1, 0, 0, 0]] * 17})


def test_the_published_quaternions_are_the_matrix_model_s():
    """bone_quaternions (plain floats, what POSE and VMC send) against bone_rotations (the rotation
    matrices of forward_kinematics)."""
    x = random_poses(500, seed=12)
    ref = H.bone_rotations(x)
    fast = np.array([H.bone_quaternions(p) for p in x])
    np.testing.assert_allclose(fast, ref, atol=1e-12)


def test_world_quaternions_are_the_matrix_model_s():
    x = random_poses(300, seed=21)
    ref = H.bone_rotations(x, frame="world")
    fast = np.array([H.world_bone_quaternions(p) for p in x])
    np.testing.assert_allclose(fast, ref, atol=1e-12)


def _reconstruct_world(msg):
    """Joint positions from world bone rotations: p(b) = p(parent) + W(parent) offset(b)."""
    offsets = H.rest_offsets_from_joints(msg["joints"])
    W = {b: np.array(q, dtype=np.float64) for b, q in zip(H.BONES, msg["bones_world"], strict=True)}
    out, pos = {}, {}
    for i, b in enumerate(H.BONES):
        parent = H.BONE_PARENT[b]
        if parent is None:
            pos[b] = np.array(msg["joints"]["pelvis"], dtype=np.float64)
        else:
            pos[b] = pos[parent] + H.matrix_from_quat(W[parent]) @ offsets[i]
        if H.BONE_JOINT[b]:
            out[H.BONE_JOINT[b]] = pos[b]
    return out


@pytest.mark.parametrize("height", [1.30, 2.05])
def test_bones_message_world_rotations_reproduce_the_joints(height):
    from mdcad.tracker.pose import bones_message

    dims = BodyDimensions.standard(height)
    worst = 0.0
    for n, x in enumerate(random_poses(150, seed=int(height * 10))):
        msg, _ = _wire(x, dims, n)
        data = P.encode(bones_message(msg))
        bones = json.loads(data)
        VALIDATOR.validate(bones)
        assert bones["seq"] == msg["seq"] and bones["t"] == msg["t"] and len(data) < 700
        for name, p in _reconstruct_world({**msg, **bones}).items():
            worst = max(worst, float(np.linalg.norm(p - np.array(msg["joints"][name]))))
    assert worst < 1e-3, f"worst joint {worst * 1e3:.3f} mm"
    assert bones_message({"class": "POSE", "seq": 1, "t": 0.0, "lost": True}) is None


def test_watch_bones_world_gets_a_bones_datagram_after_each_pose():
    import socket

    from mdcad.config import ServerConfig
    from mdcad.server.server import PoseServer

    assert P.parse_request(P.watch_request(bones="world")).bones == "world"
    assert P.parse_request(P.watch_request()).bones == "local"
    with pytest.raises(Exception, match="'bones' must be"):
        P.parse_request(b'{"class":"WATCH","enable":true,"bones":"parent"}')
    server = PoseServer(ServerConfig(host="127.0.0.1", port=0), lambda: {"state": "running"})
    server.bind()
    clients = {}
    try:
        for frame in ("local", "world"):
            c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            c.bind(("127.0.0.1", 0))
            c.settimeout(5)
            addr = c.getsockname()
            replies = server.handle(P.watch_request(bones=frame), addr)
            cookie = next(json.loads(r)["cookie"] for r in replies if json.loads(r)["class"] == "CHALLENGE")
            assert server.handle(P.watch_request(cookie=cookie, bones=frame), addr) == []
            clients[frame] = c
        x = random_poses(1, seed=3)[0]
        dims = BodyDimensions.standard()
        pose = PoseEstimate(7, 0.5, False, x, forward_kinematics(x, dims).joints[0], 0.8, 1200)
        assert server.publish(pose) == 2
        local = json.loads(clients["local"].recvfrom(2048)[0])
        pose_w = json.loads(clients["world"].recvfrom(2048)[0])
        bones = json.loads(clients["world"].recvfrom(2048)[0])
        assert local == pose_w and "bones" in local  # the POSE is the same for everyone
        assert bones["class"] == "BONES" and bones["seq"] == 7 and bones["frame"] == "world"
        np.testing.assert_allclose(bones["bones_world"], H.world_bone_quaternions(local["dof"]), atol=6e-5)
        clients["local"].settimeout(0.3)
        with pytest.raises(TimeoutError):
            clients["local"].recvfrom(2048)  # no BONES for a subscriber that did not ask
        # a renewal may change it; a lost pose has no BONES
        addr = clients["world"].getsockname()
        server.handle(P.watch_request(cookie=server.subs[addr].cookie, bones="local"), addr)
        server.publish(pose)
        clients["world"].recvfrom(2048)
        clients["world"].settimeout(0.3)
        with pytest.raises(TimeoutError):
            clients["world"].recvfrom(2048)
    finally:
        server.close()
        for c in clients.values():
            c.close()


def test_the_reference_client_asks_for_world_bones():
    import socket

    from mdcad.server.client import PoseClient

    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    srv.settimeout(5)
    try:
        with PoseClient("127.0.0.1", srv.getsockname()[1], bones="world") as c:
            c.cookie = "c" * 22
            c.renew()
            req = P.parse_request(srv.recvfrom(2048)[0])
            assert req.bones == "world" and req.cookie == "c" * 22
    finally:
        srv.close()
    with pytest.raises(Exception, match="bones must be"):
        PoseClient("127.0.0.1", 7110, bones="parent")
