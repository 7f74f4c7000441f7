import numpy as np
import pytest

from mdcad.model import (
    DOF,
    JOINTS,
    LOWER,
    PARTS,
    UPPER,
    BodyDimensions,
    clamp_to_limits,
    forward_kinematics,
    rest_pose,
)
from mdcad.model.kinematics import JOINT_INDEX

BONES = {
    ("rshoulder", "relbow"): "upper_arm",
    ("lshoulder", "lelbow"): "upper_arm",
    ("relbow", "rwrist"): "lower_arm",
    ("lelbow", "lwrist"): "lower_arm",
    ("rhip", "rknee"): "upper_leg",
    ("lhip", "lknee"): "upper_leg",
    ("rknee", "rankle"): "lower_leg",
    ("lknee", "lankle"): "lower_leg",
    ("rshoulder", "lshoulder"): "shoulder_width",
    ("rhip", "lhip"): "hip_width",
    ("pelvis", "neck"): "torso",
}


def random_poses(rng, m):
    lo = np.where(np.isfinite(LOWER), LOWER, -3.0)
    hi = np.where(np.isfinite(UPPER), UPPER, 3.0)
    return rng.uniform(lo, hi, size=(m, DOF))


def test_shapes_and_bone_lengths_are_kept():
    rng = np.random.default_rng(0)
    dims = BodyDimensions.standard(1.68)
    fk = forward_kinematics(random_poses(rng, 500), dims)
    assert fk.transforms.shape == (500, len(PARTS), 4, 4)
    assert fk.joints.shape == (500, len(JOINTS), 3)
    for (a, b), key in BONES.items():
        length = np.linalg.norm(fk.joint(a) - fk.joint(b), axis=1)
        np.testing.assert_allclose(length, getattr(dims, key), atol=1e-9, err_msg=f"{a}-{b}")


def test_part_frames_are_rigid_and_follow_the_bones():
    rng = np.random.default_rng(1)
    dims = BodyDimensions.standard()
    fk = forward_kinematics(random_poses(rng, 200), dims)
    R = fk.transforms[..., :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    # the z-axis of the right lower arm points from the elbow to the wrist
    axis = R[:, PARTS.index("rla"), :, 2]
    bone = fk.joint("rwrist") - fk.joint("relbow")
    np.testing.assert_allclose(axis * dims.lower_arm, bone, atol=1e-9)
    inv = fk.world_to_part()
    np.testing.assert_allclose(inv @ fk.transforms, np.broadcast_to(np.eye(4), inv.shape), atol=1e-9)


def test_rest_pose_is_anatomical():
    dims = BodyDimensions.standard()
    fk = forward_kinematics(rest_pose(), dims)
    j = {n: fk.joints[0, i] for n, i in JOINT_INDEX.items()}
    # facing +x: the subject's right is -y
    assert j["rshoulder"][1] < 0 < j["lshoulder"][1]
    assert j["rankle"][1] < 0 < j["lankle"][1]
    # arms and legs hang down
    assert j["rwrist"][2] < j["relbow"][2] < j["rshoulder"][2]
    assert j["rankle"][2] < j["rknee"][2] < j["rhip"][2]
    # elbow flexion brings the wrist forward, knee flexion the ankle backward
    x = rest_pose()
    x[9] = np.pi / 2
    x[17] = np.pi / 2
    fk2 = forward_kinematics(x, dims)
    assert fk2.joint("rwrist")[0, 0] > j["relbow"][0] + 0.8 * dims.lower_arm
    assert fk2.joint("rankle")[0, 0] < j["rknee"][0] - 0.8 * dims.lower_leg


def test_yaw_turns_the_body_about_world_z():
    dims = BodyDimensions.standard()
    x = rest_pose()
    x[3] = np.pi / 2
    fk = forward_kinematics(x, dims)
    # facing +y now: the right shoulder is at +x
    assert fk.joint("rshoulder")[0, 0] > 0.1


def test_limits_are_enforced():
    rng = np.random.default_rng(2)
    x = rng.normal(0, 5, size=(1000, DOF))
    c = clamp_to_limits(x)
    assert np.all(c >= LOWER) and np.all(c <= UPPER)
    inside = (x >= LOWER) & (x <= UPPER)
    arm = np.zeros(DOF, bool)
    arm[[6, 7, 10, 11]] = True  # flexion and abduction: the shoulder coupling may move them
    np.testing.assert_array_equal(c[inside & ~arm], x[inside & ~arm])
    assert np.all(c[:, 9] >= 0) and np.all(c[:, 17] >= 0)
    for f, a in ((6, 7), (10, 11)):  # abduction over 95 degrees only with flexion in 0-90 degrees
        high = c[:, a] > np.radians(95) + 1e-12
        assert np.all((c[high, f] >= 0) & (c[high, f] <= np.radians(90) + 1e-12))
        free = (x[:, a] <= np.radians(95)) | ((x[:, f] >= 0) & (x[:, f] <= np.pi / 2))
        ok = inside[:, f] & inside[:, a] & free
        np.testing.assert_array_equal(c[ok][:, [f, a]], x[ok][:, [f, a]])  # admissible: untouched


def test_shoulder_coupling_keeps_one_cover_and_reaches_a_sideways_raise():
    """An arm raised sideways over the shoulder with the elbow bent forwards is reachable;
    its twin with the elbow's hinge turned over (flexion + 180, 180 - abduction) is not."""
    from mdcad.model.kinematics import constrain_arms

    a = np.radians([[15.0, 125.0, 0.0, 45.0]])
    assert np.array_equal(constrain_arms(a.copy()), a)
    down = np.radians([[-20.0, 30.0, 10.0, 40.0]])  # a hanging arm, and its turned-over twin:
    twin = np.radians([[160.0, 150.0, 10.0, 40.0]])
    assert np.array_equal(constrain_arms(down.copy()), down)
    moved = constrain_arms(twin.copy())
    assert moved[0, 1] == pytest.approx(np.radians(95))  # nearer: abduction back to 95 degrees
    near = np.radians([[95.0, 150.0, 0.0, 0.0]])  # flexion 5 degrees out: flexion moves instead
    assert constrain_arms(near.copy())[0, 0] == pytest.approx(np.radians(90))


def test_bad_shape_is_refused():
    with pytest.raises(ValueError, match="22 columns"):
        forward_kinematics(np.zeros((3, 21)), BodyDimensions.standard())


def test_partial_limb_kinematics_agree_with_full_fk():
    from mdcad.model.kinematics import PARTITION_PARTS, PARTITIONS, limb_root, limb_transforms, torso_frame

    rng = np.random.default_rng(7)
    dims = BodyDimensions.standard(1.9)
    x = random_poses(rng, 50)
    fk = forward_kinematics(x, dims)
    R_t, pelvis = torso_frame(x[:, :6])
    np.testing.assert_allclose(R_t, fk.transforms[:, 0, :3, :3], atol=1e-12)
    for name in ("rarm", "larm", "rleg", "lleg"):
        root = limb_root(name, R_t, pelvis, dims)
        T, end = limb_transforms(name, R_t, root, x[:, list(PARTITIONS[name])], dims)
        np.testing.assert_allclose(T, fk.transforms[:, list(PARTITION_PARTS[name])], atol=1e-12)
        end_joint = {"rarm": "rwrist", "larm": "lwrist", "rleg": "rankle", "lleg": "lankle"}[name]
        np.testing.assert_allclose(end, fk.joint(end_joint), atol=1e-12)


def test_limb_end_height_is_the_full_chains_height():
    """The support prior's shortcut: the end joint's height from the rotation chain's third row
    alone equals the full chain's to rounding, for one torso rotation shared by all particles and
    for one per particle, every limb, angles over and beyond the joint limits."""
    from mdcad.model.kinematics import PARTITIONS, limb_end_height, limb_root, limb_transforms, torso_frame

    rng = np.random.default_rng(9)
    dims = BodyDimensions.standard(1.7)
    x = random_poses(rng, 400)
    x[:200, 6:] += rng.uniform(-3.0, 3.0, (200, 16))  # beyond the limits: the formula is not theirs
    R_t, pelvis = torso_frame(x[:, :6])
    for name in ("rarm", "larm", "rleg", "lleg"):
        a = x[:, list(PARTITIONS[name])]
        root = limb_root(name, R_t, pelvis, dims)
        np.testing.assert_allclose(limb_end_height(name, R_t, root, a, dims),
                                   limb_transforms(name, R_t, root, a, dims)[1][:, 2], rtol=0, atol=1e-12)
        shared = limb_end_height(name, R_t[0], root[0], a, dims)  # one torso for every particle
        np.testing.assert_allclose(shared, limb_transforms(name, R_t[0], root[0], a, dims)[1][:, 2],
                                   rtol=0, atol=1e-12)
        # and not a constant: the heights spread over the limb's reach
        assert np.ptp(shared) > 0.5 * (dims.upper_leg if name.endswith("leg") else dims.upper_arm)


def test_limb_world_to_part_is_the_inverse_of_limb_transforms():
    from mdcad.model.kinematics import limb_transforms, limb_world_to_part, rigid_inverse, torso_frame

    rng = np.random.default_rng(8)
    dims = BodyDimensions.standard(1.6)
    x = random_poses(rng, 300)
    R_t, pelvis = torso_frame(x[:1, :6])
    for name, dof in (("rarm", slice(6, 10)), ("larm", slice(10, 14)), ("rleg", slice(14, 18)),
                      ("lleg", slice(18, 22))):  # fmt: skip
        root = pelvis[0] + np.array([0.02, -0.1, 0.3])
        T, _ = limb_transforms(name, R_t[0], root, x[:, dof], dims)
        for k in (1, 2):
            np.testing.assert_allclose(limb_world_to_part(name, R_t[0], root, x[:, dof], dims, k),
                                       rigid_inverse(T[:, :k]), atol=1e-12)  # fmt: skip
