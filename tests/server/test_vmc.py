"""VMC protocol output: bundles decoded with python-osc, bone names, unit quaternions, Unity's
frame (recomputed joint positions against the pose's own, mirrored into Unity), the hips following
the pose, lost poses, --vmc parsing, the outputs' per-output smoothing."""

import socket

import numpy as np
import pytest
from poses import random_poses
from pythonosc.osc_bundle import OscBundle

from mdcad.config import parse_config
from mdcad.model import humanoid as H
from mdcad.model.kinematics import DOF, JOINTS, forward_kinematics
from mdcad.model.subject import BodyDimensions
from mdcad.server import vmc as V
from mdcad.server.outputs import Outputs
from mdcad.tracker.pose import PoseEstimate


def decode(dgram: bytes) -> list[tuple[str, list]]:
    assert OscBundle.dgram_is_bundle(dgram)
    return [(m.address, list(m.params)) for m in OscBundle(dgram)]


def _pose(x, dims=None, seq=1, t=2.5, lost=False):
    j = forward_kinematics(x, dims or BodyDimensions()).joints[0]
    return PoseEstimate(seq, t, lost, x, j, 0.8, 1000)


def _unity_rotate(q, v):
    """Unity's Quaternion * Vector3 (q = (x, y, z, w)), written out."""
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)


def _unity_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])  # fmt: skip


def test_bundle_messages_names_and_unit_quaternions():
    x = random_poses(1, seed=11)[0]
    msgs = decode(V.vmc_bundle(_pose(x)))
    assert [a for a, _ in msgs[:3]] == ["/VMC/Ext/OK", "/VMC/Ext/T", "/VMC/Ext/Root/Pos"]
    assert msgs[0][1] == [1, 3, 0, 1] and msgs[1][1] == [pytest.approx(2.5)]
    bones = [(p[0], p[1:]) for a, p in msgs[3:] if a == "/VMC/Ext/Bone/Pos"]
    assert len(msgs) == 3 + 17 and [b for b, _ in bones] == list(H.BONES)
    for _, v in bones:
        assert len(v) == 7 and all(isinstance(f, float) for f in v)
        assert np.linalg.norm(v[3:]) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_unity_frame_reproduces_the_pose_mirrored_into_unity(seed):
    """Chain the bundle's local positions and rotations the way Unity does (localPosition in the
    parent's frame, rotation = parent.rotation * localRotation): every bone lands on the pose's joint
    mapped to Unity's (-y, z, x), within 1 mm."""
    dims = BodyDimensions.standard(1.6 + 0.1 * seed)
    for x in random_poses(20, seed=seed):
        pose = _pose(x, dims)
        msgs = decode(V.vmc_bundle(pose))
        root = np.array(msgs[2][1][1:4])
        bones = {p[0]: (np.array(p[1:4]), np.array(p[4:8])) for a, p in msgs if a == "/VMC/Ext/Bone/Pos"}
        world_pos, world_rot = {}, {}
        for b in H.BONES:
            lp, lq = bones[b]
            parent = H.BONE_PARENT[b]
            if parent is None:
                world_pos[b], world_rot[b] = root + lp, lq  # the root is unturned
            else:
                world_pos[b] = world_pos[parent] + _unity_rotate(world_rot[parent], lp)
                world_rot[b] = _unity_mul(world_rot[parent], lq)
        named = dict(zip(JOINTS, pose.joints, strict=True))
        named["head"] = H.head_joint(pose.joints)
        for b, jn in H.BONE_JOINT.items():
            if jn:
                expect = V.to_unity(named[jn])
                assert np.linalg.norm(world_pos[b] - expect) < 1e-3, (b, world_pos[b], expect)
        # the hips follow the pose: the root under the pelvis, the hips at its height
        np.testing.assert_allclose(root, V.to_unity([*pose.joints[0][:2], 0.0]), atol=1e-5)
        assert bones["Hips"][0][1] == pytest.approx(pose.joints[0][2], abs=1e-5)


def test_unity_frame_is_left_handed_y_up_facing_z():
    """The T-pose at the origin: up is +y, the person's left hand at -x, facing +z; a turn to the
    person's left (+yaw about world z) is a turn about Unity's y the other way round in numbers."""
    x = np.zeros(DOF)
    x[2], x[7], x[11] = 1.0, np.pi / 2, np.pi / 2
    j = dict(zip(JOINTS, V.to_unity(forward_kinematics(x, BodyDimensions()).joints[0]), strict=True))
    assert j["neck"][1] > j["pelvis"][1] and j["lwrist"][0] < -0.5 and j["rwrist"][0] > 0.5
    x[3] = np.pi / 2
    q = V.quat_to_unity(H.bone_rotations(x)[0, 0])  # hips, Unity (x, y, z, w)
    np.testing.assert_allclose(q, [0, -np.sin(np.pi / 4), 0, np.cos(np.pi / 4)], atol=1e-12)
    # facing +z turned 90 degrees to the person's left faces Unity -x
    np.testing.assert_allclose(_unity_rotate(q, np.array([0, 0, 1.0])), [-1, 0, 0], atol=1e-12)


def test_lost_pose_sends_state_without_bones():
    msgs = decode(V.vmc_bundle(PoseEstimate(4, 3.0, True, np.full(DOF, np.nan), np.full((14, 3), np.nan))))
    assert msgs == [("/VMC/Ext/OK", [1, 3, 0, 0]), ("/VMC/Ext/T", [3.0])]


@pytest.mark.parametrize("text", ["127.0.0.1", "127.0.0.1:", ":39539", "127.0.0.1:0", "127.0.0.1:70000",
                                  "host name:1", "127.0.0.1:x"])  # fmt: skip
def test_bad_destinations_are_refused(text):
    with pytest.raises(ValueError):
        V.parse_destination(text)


def test_destinations_parse():
    assert V.parse_destination("127.0.0.1:39539") == V.VmcConfig("127.0.0.1", 39539)
    assert V.parse_destination("[::1]:4000") == V.VmcConfig("::1", 4000)


def _listener():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(5.0)
    return s


def test_outputs_smooth_only_the_output_configured():
    rx = _listener()
    port = rx.getsockname()[1]
    cfg = parse_config({"vmc": {"host": "127.0.0.1", "port": port},
                        "smoothing": {"vmc": "one_euro", "min_cutoff": 0.5, "beta": 0.0}})  # fmt: skip
    sent = []
    out = Outputs(cfg, sent.append)
    try:
        rng = np.random.default_rng(0)
        base = random_poses(1, seed=5)[0]
        vmc_hips, poses = [], []
        for n in range(60):
            x = base.copy()
            x[0:3] += rng.normal(0, 0.01, 3)  # a noisy pelvis, standing still
            poses.append(_pose(x, seq=n, t=n / 30))
            out(poses[-1])
            msgs = decode(rx.recv(65536))
            vmc_hips.append(msgs[2][1][1:4])
        json_pelvis = np.array([p.joints[0] for p in sent])
        raw = np.std(np.diff(json_pelvis, axis=0), axis=0).mean()
        smooth = np.std(np.diff(np.array(vmc_hips), axis=0), axis=0)[[0, 2]].mean()
        # JSON: the tracker's poses
        assert len(sent) == 60 and all(a is b for a, b in zip(sent, poses, strict=True))
        assert smooth < 0.3 * raw, (smooth, raw)  # the VMC output is smoothed, the JSON stream is not
    finally:
        out.close()
        rx.close()


def test_outputs_refuse_a_vmc_destination_outside_allow():
    from mdcad.errors import ConfigError

    cfg = parse_config({"vmc": {"host": "192.0.2.7", "port": 39539}})
    with pytest.raises(ConfigError, match="outside server.allow"):
        Outputs(cfg, lambda p: None)


@pytest.mark.parametrize("flag", ["nonsense", "127.0.0.1:0"])
def test_run_refuses_a_bad_vmc_flag_in_one_line(flag):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "mdcad", "run", "--vmc", flag], capture_output=True, text=True,
                       env=env, timeout=120)  # fmt: skip
    assert r.returncode == 2 and "--vmc" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_run_exits_78_for_a_vmc_destination_outside_allow():
    """Refused before anything is sent (192.0.2.7: a documentation address, never contacted)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "mdcad", "run", "--port", "0", "--vmc", "192.0.2.7:39539"],
                       capture_output=True, text=True, env=env, timeout=120)  # fmt: skip
    assert r.returncode == 78, r.stderr
    assert "vmc.host" in r.stderr and "server.allow" in r.stderr and "Traceback" not in r.stderr
