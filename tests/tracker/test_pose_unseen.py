"""Which joints of a pose the cloud supports (``mdcad.tracker.visibility``) and the POSE ``unseen`` field."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.tracker.visibility import JOINT_PARTS, PART_ENDS, part_support, unseen_joints


def test_a_joint_is_seen_by_the_points_on_its_side_of_the_parts_that_meet_there():
    from mdcad.model import BodyDimensions, forward_kinematics, rest_pose
    from mdcad.model.kinematics import JOINT_INDEX, JOINTS, PARTS

    joints = forward_kinematics(rest_pose((0.0, 0.0, 0.95)), BodyDimensions.standard(1.75)).joints[0]
    # points per part and the stretch of it (fractions from its proximal to its distal end) they cover
    spec = {"t": (400, 0, 1), "rua": (40, 0, 1), "rla": (40, 0, 1), "lua": (36, 0, 1), "lla": (12, 0, 1),
            "rul": (40, 0.0, 0.3),  # only the top of the thigh in view (the image's edge below it)
            "lul": (0, 0, 1), "rll": (0, 0, 1), "lll": (0, 0, 1)}  # fmt: skip
    rng = np.random.default_rng(0)
    pts, cols = [], []
    for q, name in enumerate(PARTS):
        n, f0, f1 = spec[name]
        a, b = (joints[JOINT_INDEX[j]] for j in PART_ENDS[name])
        f = np.linspace(f0, f1, n)
        pts.append(a + f[:, None] * (b - a) + rng.normal(0, 0.01, (n, 3)))
        c = np.full((10, n), 4.0)
        c[q] = 0.1  # each point on its part, well inside alpha
        cols.append(c)
    pts.append(np.zeros((50, 3)))
    cols.append(np.full((10, 50), 4.0))  # points no part explains (cost alpha^2 = 1 or more)
    P, C = np.concatenate(pts), np.concatenate(cols, axis=1)
    support = part_support(C, 1.0, P, joints)
    assert support.sum(axis=1).tolist() == [spec[p][0] for p in PARTS]
    assert support[PARTS.index("rul")].tolist() == [40, 0]  # all nearer the hip than the knee
    unseen = unseen_joints(C, 1.0, 15, P, joints)
    # the left forearm's 12 points do not show the wrist (its elbow: the upper arm's half there does);
    # the top of the right thigh shows the hip, not the knee; nothing shows the left leg
    assert unseen == ["lwrist", "rknee", "rankle", "lhip", "lknee", "lankle"]
    assert unseen_joints(C, 1.0, 1, P, joints) == ["rknee", "rankle", "lhip", "lknee", "lankle"]
    assert set(JOINT_PARTS) == set(JOINTS) | {"head"}
    assert unseen_joints(np.zeros((10, 0)), 1.0, 15, np.zeros((0, 3)), joints) == [*JOINTS, "head"]


# ------------------------------------------------------------------ the POSE field


def test_pose_unseen_field_on_the_wire():
    import json
    from pathlib import Path

    import jsonschema

    from mdcad.server import protocol as P
    from mdcad.tracker.pose import PoseEstimate

    schema = json.loads((Path(__file__).resolve().parents[2] / "schema" / "protocol-v1.json").read_text())
    validator = jsonschema.Draft202012Validator(schema)
    legs = ["rhip", "rknee", "rankle", "lhip", "lknee", "lankle"]
    pose = PoseEstimate(3, 0.1, False, np.zeros(22), np.ones((14, 3)), 0.9, 500, unseen=legs)
    msg = json.loads(P.encode_pose(pose.to_message()))
    validator.validate(msg)
    assert msg["unseen"] == legs
    pose.unseen = []
    assert json.loads(P.encode_pose(pose.to_message()))["unseen"] == []  # checked: every joint seen
    pose.unseen = None
    assert "unseen" not in pose.to_message()  # not checked (tracker.unseen_points: 0)
    # a datagram trimmed to fit keeps it: without it a client would take the legs as measured
    big = PoseEstimate(3, 0.1, False, np.full(22, 1e6), np.full((14, 3), 1e6), unseen=legs,
                       extra={"note": "x" * 900})  # fmt: skip
    data = P.encode_pose(big.to_message())
    trimmed = json.loads(data)
    assert "note" not in trimmed and trimmed["unseen"] == legs and len(data) <= P.MAX_DATAGRAM
    lost = PoseEstimate(4, 0.2, True, np.full(22, np.nan), np.full((14, 3), np.nan), unseen=legs)
    assert "unseen" not in lost.to_message()  # no positions, nothing to qualify
    lost = PoseEstimate(4, 0.2, True, np.zeros(22), np.ones((14, 3)), unseen=legs)  # a lost track's last pose
    msg_lost = json.loads(P.encode_pose(lost.to_message()))
    validator.validate(msg_lost)
    assert "unseen" not in msg_lost and "joints" not in msg_lost
    with pytest.raises(jsonschema.ValidationError):
        validator.validate({**msg_lost, "unseen": legs})
    for bad in (["knee"], ["rknee", "rknee"], "rknee"):
        with pytest.raises(jsonschema.ValidationError):
            validator.validate({**msg, "unseen": bad})
