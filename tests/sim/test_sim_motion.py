"""BVH parsing, the chained 360-degree walk, procedural motions and seamless loops."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.errors import ConfigError, RecordingError
from mdcad.sim.bvh import bvh_world_positions, load_bvh, parse_bvh
from mdcad.sim.motion import BVH_CLIPS, PROCEDURAL, heading, load_motion
from mdcad.sim.skeleton import SIM_INDEX, bone_lengths

TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Knee
  {
    OFFSET 0 -40 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 90 0 0 0 0 0 0 0
10 90 0 90 0 0 0 0 0
"""


def test_parser_composes_channels_and_maps_y_up_centimetres_to_z_up_metres():
    clip = parse_bvh(TINY, "tiny.bvh")
    assert clip.names == ["Hips", "Knee"] and clip.frames == 2
    P = bvh_world_positions(clip)
    # frame 0: hips at y_bvh = 90 cm -> z = 0.9 m; knee 40 cm below
    assert np.allclose(P[0, 0], [0, 0, 0.9]) and np.allclose(P[0, 1], [0, 0, 0.5])
    # frame 1: root moved 10 cm along x_bvh (-> world y), hips rotated 90 deg about z_bvh
    # (the knee offset (0,-40,0) turns to (+40, 0, 0) in BVH -> world y += 0.4)
    assert np.allclose(P[1, 0], [0, 0.1, 0.9])
    assert np.allclose(P[1, 1], [0, 0.5, 0.9], atol=1e-9)


@pytest.mark.parametrize(
    "text, problem",
    [
        ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n}\n", "no MOTION"),
        (TINY.replace("Frames: 2", "Frames: 3"), "only 2 frame lines"),
        (TINY.replace("10 90 0 90 0 0 0 0 0", "10 90 0 90 0 0 0 0"), "frame 2 .* 8 values, expected 9"),
        (TINY.replace("Zrotation Xrotation Yrotation\n    End", "Zrotation Xrotation Wrotation\n    End"),
         "unknown channel"),
        (TINY.replace("OFFSET 0 -40 0\n    CHANNELS", "OFFSET 0 x 0\n    CHANNELS"), "expected a number"),
    ],
)  # fmt: skip
def test_malformed_bvh_gives_a_clear_error(text, problem):
    with pytest.raises(RecordingError, match=problem):
        parse_bvh(text, "bad.bvh")


def test_missing_bvh_file_names_the_file(tmp_path):
    with pytest.raises(RecordingError, match="nope.bvh"):
        load_bvh(tmp_path / "nope.bvh")


def test_shared_clips_give_plausible_constant_bone_lengths(mocap_dir):
    for name in ("walk", "run", "wave", "turn-left"):
        clip = load_bvh(mocap_dir / BVH_CLIPS[name])
        assert abs(clip.frame_time - 1 / 30) < 1e-4
        P = bvh_world_positions(clip)
        idx = clip.index
        for a, b, lo, hi in [("UpperArm_L", "LowerArm_L", 0.22, 0.38), ("LowerArm_R", "Hand_R", 0.18, 0.32),
                             ("UpperLeg_L", "LowerLeg_L", 0.32, 0.55), ("LowerLeg_R", "Foot_R", 0.32, 0.55),
                             ("UpperArm_L", "UpperArm_R", 0.15, 0.45)]:  # fmt: skip
            d = np.linalg.norm(P[:, idx(a)] - P[:, idx(b)], axis=-1)
            assert lo < d.mean() < hi, (name, a, b, d.mean())
            if a[:-2] != b[:-2]:
                assert d.std() < 0.005
        head = P[:, idx("Head"), 2]
        assert 1.2 < np.median(head) < 1.8  # the head is up: z is the vertical axis
        feet = np.minimum(P[:, idx("Toes_L"), 2], P[:, idx("Toes_R"), 2])
        assert np.median(feet) < 0.15


def test_left_joints_are_on_the_subjects_left_when_walking(mocap_dir):
    P = bvh_world_positions(load_bvh(mocap_dir / BVH_CLIPS["walk"]))
    clip = load_bvh(mocap_dir / BVH_CLIPS["walk"])
    hips = (P[:, clip.index("UpperLeg_L")] + P[:, clip.index("UpperLeg_R")]) / 2
    forward = hips[-1] - hips[0]
    left = P[0, clip.index("UpperLeg_L")] - P[0, clip.index("UpperLeg_R")]
    assert np.cross(forward, left)[2] > 0  # forward x left = up


def test_circle_walk_turns_full_circle_around_the_room_centre(mocap_dir, monkeypatch):
    monkeypatch.setenv("MDCAD_MOCAP_DIR", str(mocap_dir))
    m = load_motion("circle-walk")
    yaw = np.unwrap(heading(np.concatenate([m.joints, m.joints[:1]])))
    assert abs(yaw[-1] - yaw[0]) >= np.deg2rad(359.0)
    # the heading sweeps all directions: every side of the body faces each camera
    cover = np.unique(np.floor(np.mod(yaw, 2 * np.pi) / np.deg2rad(10)))
    assert cover.size == 36
    r = np.linalg.norm(m.joints[:, SIM_INDEX["pelvis"], :2], axis=1)
    assert 0.7 < r.min() and r.max() < 1.5
    centre = m.joints[:, SIM_INDEX["pelvis"], :2].mean(axis=0)
    assert np.linalg.norm(centre) < 0.2
    assert m.period > 6.0
    _assert_seamless(m)


def _assert_seamless(m):
    """Looping adds no jump: the step across the wrap is no bigger than the motion's own steps."""
    J = m.joints
    steps = np.linalg.norm(np.diff(J, axis=0), axis=-1).max(axis=1)
    wrap = np.linalg.norm(J[0] - J[-1], axis=-1).max()
    assert wrap <= max(1.5 * np.percentile(steps, 99), 0.01)


@pytest.mark.parametrize("name", sorted(set(BVH_CLIPS) - {"circle-walk"}))
def test_named_clips_load_recentred_and_loop(name, mocap_dir, monkeypatch):
    monkeypatch.setenv("MDCAD_MOCAP_DIR", str(mocap_dir))
    m = load_motion(name)
    p = m.joints[:, SIM_INDEX["pelvis"], :2]
    assert np.abs(p).max() < 1.5  # stays in the middle of the room
    _assert_seamless(m)
    src = bone_lengths(m.joints)
    assert src[:, SIM_INDEX["relbow"]].std() < 0.01  # BVH bones keep their lengths


def test_named_clip_missing_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.setenv("MDCAD_MOCAP_DIR", str(tmp_path))
    with pytest.raises(ConfigError, match=str(tmp_path)):
        load_motion("circle-walk")
    with pytest.raises(ConfigError, match="unknown motion"):
        load_motion("moonwalk")
    with pytest.raises(ConfigError, match="not found"):
        load_motion(str(tmp_path / "x.bvh"))


@pytest.mark.parametrize("name", PROCEDURAL)
def test_procedural_motions_need_no_files_and_loop(name, tmp_path, monkeypatch):
    monkeypatch.setenv("MDCAD_MOCAP_DIR", str(tmp_path))
    m = load_motion(name)
    assert m.joints.shape[1:] == (17, 3) and np.isfinite(m.joints).all()
    _assert_seamless(m)
    assert abs(abs(m.total_turn()) - 2 * np.pi) < 1e-6  # each turns once per loop


def _turned_back(v, yaw):
    """World vectors ``v`` ``(T, ..., 3)`` in a frame turned by ``yaw`` ``(T,)`` about z."""
    c, s = (f(yaw).reshape(-1, *[1] * (v.ndim - 2)) for f in (np.cos, np.sin))
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def _rel(m, joint):
    """A joint relative to the pelvis, in the body's heading frame (x forward, y left)."""
    return _turned_back(m.joints[:, SIM_INDEX[joint]] - m.joints[:, SIM_INDEX["pelvis"]], heading(m.joints))


def test_motions_on_the_spot_do_what_they_are_named():
    squat = load_motion("procedural-squat")
    # feet planted (they turn with the body, on the spot) while the pelvis drops by more than 0.25 m
    yaw = 2 * np.pi * np.arange(squat.frames) / squat.frames  # one turn per loop
    ankles = squat.joints[:, [SIM_INDEX["rankle"], SIM_INDEX["lankle"]]]
    assert np.ptp(_turned_back(ankles, yaw), axis=0).max() < 1e-6
    assert np.ptp(squat.joints[:, SIM_INDEX["pelvis"], 2]) > 0.25
    kick = load_motion("procedural-kick")
    fwd = {side: _rel(kick, side + "ankle")[:, 0] for side in "rl"}
    up = {side: kick.joints[:, SIM_INDEX[side + "ankle"], 2] for side in "rl"}
    # each foot goes forward and up in turn, never both at once
    assert min(fwd["r"].max(), fwd["l"].max()) > 0.5 and min(up["r"].max(), up["l"].max()) > 0.6
    assert np.minimum(up["r"], up["l"]).max() < 0.1
    bow = load_motion("procedural-bow")
    neck = _rel(bow, "neck")
    assert neck[:, 0].max() > 0.35 and neck[:, 0].min() < 0.05  # the trunk bends forward and back up
    assert np.ptp(bow.joints[:, SIM_INDEX["rankle"], 2]) < 0.01  # the feet stay down
    punch = load_motion("procedural-punch")
    reach = {side: _rel(punch, side + "wrist")[:, 0] for side in "rl"}
    # a straight punch of each arm in turn: one wrist far forward while the other stays in guard
    assert min(reach["r"].max(), reach["l"].max()) > 0.5
    assert np.minimum(reach["r"], reach["l"]).max() < 0.45
    jacks = load_motion("procedural-jacks")
    wrist_up = _rel(jacks, "rwrist")[:, 2]
    ankles = jacks.joints[:, [SIM_INDEX["rankle"], SIM_INDEX["lankle"]]]
    feet_apart = np.linalg.norm(ankles[:, 0] - ankles[:, 1], axis=1)
    assert wrist_up.max() > 0.7 and wrist_up.min() < 0  # hands over the head and down by the sides
    assert np.ptp(feet_apart) > 0.3
    side = load_motion("procedural-sidestep")
    pelvis = _turned_back(side.joints[:, SIM_INDEX["pelvis"]], heading(side.joints))
    # the pelvis goes 0.3 m to the subject's left and right, not forwards or backwards
    assert np.ptp(pelvis[:, 1]) > 0.55 and np.ptp(pelvis[:, 0]) < 0.05
    ankles = side.joints[:, [SIM_INDEX["rankle"], SIM_INDEX["lankle"]]]
    apart = np.linalg.norm(ankles[:, 0] - ankles[:, 1], axis=1)
    assert np.ptp(apart) > 0.1  # the legs open and close


def test_default_motion_is_the_procedural_circle_walk(tmp_path, monkeypatch):
    monkeypatch.setenv("MDCAD_MOCAP_DIR", str(tmp_path))
    m = load_motion(None)
    assert m.name == "procedural-walk"
    r = np.linalg.norm(m.joints[:, 0, :2], axis=1)
    assert np.allclose(r, 0.95, atol=1e-6)
    # arm swing: the wrists move back and forth relative to the pelvis
    rel = m.joints[:, SIM_INDEX["rwrist"]] - m.joints[:, SIM_INDEX["pelvis"]]
    assert np.ptp(np.einsum("ij,ij->i", rel[:, :2], m.joints[:, 0, :2] * 0 + _forward(m))) > 0.2


def _forward(m):
    yaw = heading(m.joints)
    return np.stack([np.cos(yaw), np.sin(yaw)], axis=1)


def test_sampling_interpolates_and_wraps():
    m = load_motion("stand")
    assert np.allclose(m.sample(0.0), m.joints[0])
    assert np.allclose(m.sample(m.period), m.joints[0])
    mid = m.sample(0.5 / m.fps)
    assert np.allclose(mid, (m.joints[0] + m.joints[1]) / 2)
    assert m.sample(np.array([0.1, 0.2])).shape == (2, 17, 3)


def test_a_motion_played_backwards_walks_backwards(tmp_path, monkeypatch):
    """NAME-backwards plays NAME's loop in reverse: the same poses, the heading as before,
    and the pelvis moving against it (forwards in the original walk)."""
    monkeypatch.setenv("MDCAD_MOCAP_DIR", str(tmp_path))
    fwd, back = load_motion("procedural-walk"), load_motion("procedural-walk-backwards")
    assert back.name == "procedural-walk-backwards" and back.frames == fwd.frames
    assert np.array_equal(back.joints, fwd.joints[::-1])
    for m, sign in ((fwd, 1.0), (back, -1.0)):
        step = np.diff(m.joints[:, SIM_INDEX["pelvis"], :2], axis=0)
        along = np.einsum("ij,ij->i", step, _forward(m)[:-1])
        assert sign * np.median(along) > 0.01  # 0.7 m/s at 30 Hz: 2.3 cm a frame
    with pytest.raises(ConfigError, match="unknown motion 'moonwalk-backwards'"):
        load_motion("moonwalk-backwards")
