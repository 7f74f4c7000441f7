"""The support prior (tracker.support): the floor carries the body. Its cost through the filter's
public methods, its condition (the lower legs in view), its configuration, and a tracked body
in a loose skirt whose legs it keeps on the floor."""

import re

import numpy as np
import pytest
from tracking_helpers import CAMS, DIMS, STAND_Z, cfg, cloud

from mdcad.fusion.cloud import PointCloud
from mdcad.model import forward_kinematics, rest_pose
from mdcad.model.kinematics import JOINT_INDEX, limb_root, torso_frame
from mdcad.tracker.config import SupportConfig, TrackerConfig
from mdcad.tracker.tracker import Tracker


def _filter(**kw):
    tr = Tracker(cfg(**kw), CAMS, subject=DIMS)
    tr.filter.set_dims(DIMS)
    return tr.filter


def _leg(x, name="rleg"):
    R, p = torso_frame(x[None, 0:6])
    return R[0], limb_root(name, R, p, DIMS)[0]


ON = SupportConfig(enabled=True)


def test_support_costs_nothing_standing_and_grows_with_the_ankle_raised():
    filt = _filter(support=ON)
    x = rest_pose((0.0, 0.0, STAND_Z))
    pts = np.asarray(cloud(x).points)
    top = filt.support_top(pts)
    assert top == pytest.approx(0.039 * DIMS.height + ON.tolerance)
    R, root = _leg(x)
    standing = np.zeros((1, 4))
    knee_up = np.array([[1.2, 0.0, 0.0, 1.4]])  # hip flexed, knee bent: the ankle ~0.5 m up
    folded = np.array([[1.6, 0.0, 0.0, 2.6]])  # the shank folded up against the thigh
    c = [float(filt.support_cost("rleg", R, root, a, 100, top)[0]) for a in (standing, knee_up, folded)]
    assert c[0] == 0.0 and 0.0 < c[1] < c[2]
    # one alpha^2 / (2 sigma^2) per point and softness of excess, squared
    y = np.concatenate([x[:14], knee_up[0], x[18:]])
    end = forward_kinematics(y, DIMS).joints[0][JOINT_INDEX["rankle"], 2]
    assert c[1] == pytest.approx(100 / (2 * 0.35**2) * ((end - top) / 0.05) ** 2, rel=1e-6)
    # while the other ankle stands, a raised leg (a kick, a step) costs nothing
    other = float(forward_kinematics(x, DIMS).joints[0][JOINT_INDEX["lankle"], 2])
    assert filt.support_cost("rleg", R, root, folded, 100, top, other)[0] == 0.0
    assert filt.support_cost("rleg", R, root, folded, 100, top, top + 0.5)[0] > 0.0


def test_support_is_off_without_lower_legs_in_view_or_when_disabled():
    filt = _filter(support=ON)
    x = rest_pose((0.0, 0.0, STAND_Z))
    pts = np.asarray(cloud(x).points)
    upper = pts[pts[:, 2] > 0.8]  # an upper body: someone behind a desk, close to a camera
    assert filt.support_top(pts) is not None and filt.support_top(upper) is None
    assert _filter().support_top(pts) is not None  # on by default
    assert _filter(support=SupportConfig(enabled=False)).support_top(pts) is None


@pytest.mark.parametrize("key,value,text", [("tolerance", -0.1, ">= 0"), ("softness", 0.0, "> 0"),
                                            ("seen_below", 1.5, "in (0, 1)"), ("min_points", 0, ">= 1")])
def test_support_config_is_checked(key, value, text):
    with pytest.raises(ValueError, match=re.escape(f"tracker.support.{key}: must be {text}")):
        SupportConfig(**{key: value})
    with pytest.raises(ValueError, match="tracker.support.enabled"):
        SupportConfig(enabled="yes")
    assert TrackerConfig().support.enabled and TrackerConfig().support.tracking
    assert TrackerConfig().support.tolerance == 0.12


def _skirt(x, rng, n=2500):
    """Points of a flared skirt (a cone shell from the hips, 0.16 m, to 0.30 m at 0.55 m below
    them) around the body of pose ``x``."""
    pelvis = x[0:3]
    h = rng.uniform(0.0, 0.55, n)
    r = 0.16 + (0.30 - 0.16) * h / 0.55
    a = rng.uniform(-np.pi, np.pi, n)
    return np.stack([pelvis[0] + r * np.cos(a), pelvis[1] + r * np.sin(a), pelvis[2] + 0.05 - h], 1)


def _skirted(x, rng, seq, t):
    body = cloud(x, seq, t)
    pts = np.asarray(body.points)
    cut = pts[:, 2] > x[2] - 0.50  # under the skirt the thighs are hidden
    inside = np.linalg.norm(pts[:, :2] - x[:2], axis=1) < 0.3
    keep = ~(cut & inside & (pts[:, 2] < x[2] + 0.05))
    sk = _skirt(x, rng)
    out = np.concatenate([pts[keep], sk]).astype(np.float32)
    ids = np.concatenate([np.asarray(body.camera_ids)[keep], (sk[:, 0] > x[0]).astype(np.uint8)])
    return PointCloud(out, ids, t=t, seq=seq)


def test_legs_stay_on_the_floor_under_a_flared_skirt():
    """A standing person in a flared skirt (many more points than the shins below its hem),
    tracked for 12 frames with the prior and without: with it the lower ankle stays within the
    tolerance of its standing height; without it the legs fold up into the skirt."""
    x = rest_pose((0.1, -0.1, STAND_Z), yaw=0.4)
    ankle = 0.039 * DIMS.height
    lowest = {}
    for on in (True, False):
        rng = np.random.default_rng(5)
        tr = Tracker(cfg(support=SupportConfig(enabled=on)), CAMS, subject=DIMS)
        zs = []
        for i in range(12):
            est = tr.step(_skirted(x, rng, i, i / 30))
            j = est.joints
            zs.append(min(j[JOINT_INDEX["rankle"], 2], j[JOINT_INDEX["lankle"], 2]))
        lowest[on] = max(zs[4:])
    assert lowest[True] <= ankle + SupportConfig().tolerance + 0.05, lowest
    assert lowest[False] > lowest[True] + 0.15, lowest  # without it the legs fold up into the skirt
