"""22-DOF kinematic tree of the paper's section III-A, vectorised over particles.

Frames
------
World: right-handed, metres, z up, floor at z = 0 (``docs/frames.md``).
Body (torso) frame at zero rotation: x = the subject's forward, y = the subject's left,
z = up. The subject's *right* side is therefore -y.

Every body part has a local frame whose origin is its proximal joint and whose z-axis
runs along the part's central axis towards the distal joint (paper, III-B). The x-axis
of every part points to the subject's front when the limb hangs in the rest pose, so the
shape model's quadrants (x > 0 front, x < 0 back) mean the same on every part.

State vector x in R^22 (``DOF_NAMES``)
--------------------------------------
====== ================= =====================================================
index  name              meaning
====== ================= =====================================================
0-2    tx, ty, tz        pelvis (mid-hip) position in the world, metres
3      yaw               heading about world z (unbounded)
4      pitch             torso bend forward (+) / backward, about body y
5      roll              torso lean towards the subject's left (+ is right side up)
6-9    r_sh_*, r_elbow   right shoulder flexion (forward +), abduction (outward +),
                         twist about the arm (outward +), elbow flexion (>= 0)
10-13  l_sh_*, l_elbow   the same, left (mirrored so the limits are symmetric)
14-17  r_hip_*, r_knee   right hip flexion (forward +), abduction (outward +),
                         twist, knee flexion (>= 0, bends backwards)
18-21  l_hip_*, l_knee   the same, left
====== ================= =====================================================

Rotations: torso ``R_t = Rz(yaw) Ry(pitch) Rx(roll)``; shoulder and hip
``R = R_parent Ry(-flex) Rx(s*abd) R0 Rz(s*twist)`` where ``R0`` turns a part to hang
down (a half turn about x) and s = +1 on the left, -1 on the right; elbow ``Ry(e)``,
knee ``Ry(-k)`` in the upper part's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mdcad.model.subject import BodyDimensions

__all__ = [
    "DOF",
    "DOF_NAMES",
    "PARTS",
    "PART_PARENT",
    "PARTITIONS",
    "PARTITION_PARTS",
    "JOINTS",
    "MARKERS",
    "MARKER_JOINTS",
    "LOWER",
    "UPPER",
    "FKResult",
    "forward_kinematics",
    "clamp_to_limits",
    "constrain_arms",
    "rest_pose",
    "rot_x",
    "rot_y",
    "rot_z",
]

DOF = 22
DOF_NAMES = (
    "tx", "ty", "tz", "yaw", "pitch", "roll",
    "r_sh_flex", "r_sh_abd", "r_sh_twist", "r_elbow",
    "l_sh_flex", "l_sh_abd", "l_sh_twist", "l_elbow",
    "r_hip_flex", "r_hip_abd", "r_hip_twist", "r_knee",
    "l_hip_flex", "l_hip_abd", "l_hip_twist", "l_knee",
)  # fmt: skip

#: The 9 body parts, in the order of the paper (and of every (m, 9, ...) array).
PARTS = ("t", "rua", "rla", "lua", "lla", "rul", "lul", "rll", "lll")
PART_PARENT = (-1, 0, 1, 0, 3, 0, 0, 5, 6)

#: Hierarchical partitions of the state (paper IV): torso first, then the four limbs.
PARTITIONS = {
    "torso": tuple(range(0, 6)),
    "rarm": tuple(range(6, 10)),
    "larm": tuple(range(10, 14)),
    "rleg": tuple(range(14, 18)),
    "lleg": tuple(range(18, 22)),
}
#: The body parts each partition moves (indices into PARTS).
PARTITION_PARTS = {
    "torso": (0,),
    "rarm": (1, 2),
    "larm": (3, 4),
    "rleg": (5, 7),
    "lleg": (6, 8),
}

JOINTS = (
    "pelvis", "neck",
    "rshoulder", "relbow", "rwrist",
    "lshoulder", "lelbow", "lwrist",
    "rhip", "rknee", "rankle",
    "lhip", "lknee", "lankle",
)  # fmt: skip
JOINT_INDEX = {name: i for i, name in enumerate(JOINTS)}

#: Evaluation markers of the paper (V-A): wrist and ankle joint centres, subject's own side.
MARKERS = ("RW", "LW", "RA", "LA")
MARKER_JOINTS = {"RW": "rwrist", "LW": "lwrist", "RA": "rankle", "LA": "lankle"}

_D = np.deg2rad
_INF = np.inf
#: Joint limits (radians; translation and heading unbounded), a box, plus one coupling at
#: the shoulder (:func:`constrain_arms`): abduction beyond ``SHOULDER_ABD_FREE`` (95 deg)
#: only while flexion lies in ``SHOULDER_HIGH_FLEX`` (0-90 deg). Beyond 90 deg of abduction
#: the pair (flexion + 180, 180 - abduction) points the arm the same way with the elbow's
#: hinge turned over, a second cover that would let the filter settle on elbows bending the
#: wrong way; the coupling keeps one cover (up to the 85-95 deg band) while an arm raised
#: sideways over the shoulder, elbow bent forwards, stays reachable (a box stopping
#: abduction at 95 deg could reach it only with the twist beyond its limit).
LOWER = np.array(
    [-_INF, -_INF, -_INF, -_INF, _D(-35), _D(-35),
     _D(-80), _D(-30), _D(-95), 0.0,
     _D(-80), _D(-30), _D(-95), 0.0,
     _D(-40), _D(-25), _D(-50), 0.0,
     _D(-40), _D(-25), _D(-50), 0.0]
)  # fmt: skip
UPPER = np.array(
    [_INF, _INF, _INF, _INF, _D(80), _D(35),
     _D(180), _D(180), _D(95), _D(155),
     _D(180), _D(180), _D(95), _D(155),
     _D(125), _D(70), _D(50), _D(155),
     _D(125), _D(70), _D(50), _D(155)]
)  # fmt: skip


SHOULDER_ABD_FREE = _D(95)
SHOULDER_HIGH_FLEX = (0.0, _D(90))


def constrain_arms(angles: np.ndarray) -> np.ndarray:
    """Enforce the shoulder coupling on ``(m, 4)`` arm DOF (flexion, abduction, twist, elbow),
    in place; returns the array. A particle with abduction above ``SHOULDER_ABD_FREE`` and
    flexion outside ``SHOULDER_HIGH_FLEX`` moves to the nearer admissible point: its
    flexion into the range, or its abduction down to ``SHOULDER_ABD_FREE``."""
    a = angles
    high = a[:, 1] > SHOULDER_ABD_FREE
    if not high.any():
        return a
    f = a[high, 0]
    lo, hi = SHOULDER_HIGH_FLEX
    f_in = np.clip(f, lo, hi)
    bad = f_in != f
    if not bad.any():
        return a
    rows = np.flatnonzero(high)[bad]
    by_flex = np.abs(f_in[bad] - f[bad])
    by_abd = a[rows, 1] - SHOULDER_ABD_FREE
    use_flex = by_flex <= by_abd
    a[rows[use_flex], 0] = f_in[bad][use_flex]
    a[rows[~use_flex], 1] = SHOULDER_ABD_FREE
    return a


def _rotation(a: np.ndarray, i: int, j: int) -> np.ndarray:
    """Rotation by ``a`` in the (i, j) plane, ``(*a.shape, 3, 3)``: R[i, j] = -sin, R[j, i] = sin."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*a.shape, 3, 3))
    R[..., 3 - i - j, 3 - i - j] = 1.0
    R[..., i, i] = R[..., j, j] = c
    R[..., i, j], R[..., j, i] = -s, s
    return R


def rot_x(a: np.ndarray) -> np.ndarray:
    """Rotation about x; ``a`` of any shape -> ``(*a.shape, 3, 3)``."""
    return _rotation(a, 1, 2)


def rot_y(a: np.ndarray) -> np.ndarray:
    return _rotation(a, 2, 0)


def rot_z(a: np.ndarray) -> np.ndarray:
    return _rotation(a, 0, 1)


#: A half turn about x: a part that hangs down (its z along the parent's -z), x still forward.
R0 = np.diag([1.0, -1.0, -1.0])


@dataclass
class FKResult:
    """Forward kinematics of m poses.

    ``transforms``: ``(m, 9, 4, 4)`` T_world_part (part -> world), part order ``PARTS``.
    ``joints``: ``(m, 14, 3)`` joint centres in the world, order ``JOINTS``.
    """

    transforms: np.ndarray
    joints: np.ndarray

    def joint(self, name: str) -> np.ndarray:
        """``(m, 3)`` positions of one named joint."""
        return self.joints[:, JOINT_INDEX[name]]

    def markers(self) -> np.ndarray:
        """``(m, 4, 3)`` the evaluation markers RW, LW, RA, LA."""
        return self.joints[:, [JOINT_INDEX[MARKER_JOINTS[k]] for k in MARKERS]]

    def world_to_part(self) -> np.ndarray:
        """``(m, 9, 4, 4)`` M_q(x): world -> part, the inverse rigid transforms."""
        return rigid_inverse(self.transforms)


def _limb(R_parent, origin, a_flex, a_abd, a_twist, side):
    """Rotation of a shoulder/hip child part: R_parent Ry(-flex) Rx(s*abd) R0 Rz(s*twist)."""
    return R_parent @ rot_y(-a_flex) @ rot_x(side * a_abd) @ R0 @ rot_z(side * a_twist)


def forward_kinematics(poses: np.ndarray, dims: BodyDimensions) -> FKResult:
    """Part transforms and joint centres of ``(m, 22)`` (or ``(22,)``) poses.

    Returns an :class:`FKResult` with ``(m, 9, 4, 4)`` transforms and ``(m, 14, 3)`` joints.
    Poses are used as given; call :func:`clamp_to_limits` first to enforce the limits.
    """
    x = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    if x.shape[-1] != DOF:
        raise ValueError(f"poses must have {DOF} columns, got shape {x.shape}")
    m = x.shape[0]
    pelvis = x[:, 0:3]
    R_t = rot_z(x[:, 3]) @ rot_y(x[:, 4]) @ rot_x(x[:, 5])

    def at(R, origin, local):
        return origin + np.einsum("mij,j->mi", R, np.asarray(local, dtype=np.float64))

    neck = at(R_t, pelvis, (0.0, 0.0, dims.torso))
    hs, hh = dims.shoulder_width / 2, dims.hip_width / 2
    rsh = at(R_t, pelvis, (0.0, -hs, dims.torso))
    lsh = at(R_t, pelvis, (0.0, hs, dims.torso))
    rhip = at(R_t, pelvis, (0.0, -hh, 0.0))
    lhip = at(R_t, pelvis, (0.0, hh, 0.0))

    R_rua = _limb(R_t, rsh, x[:, 6], x[:, 7], x[:, 8], -1.0)
    R_lua = _limb(R_t, lsh, x[:, 10], x[:, 11], x[:, 12], 1.0)
    R_rul = _limb(R_t, rhip, x[:, 14], x[:, 15], x[:, 16], -1.0)
    R_lul = _limb(R_t, lhip, x[:, 18], x[:, 19], x[:, 20], 1.0)
    relb = at(R_rua, rsh, (0.0, 0.0, dims.upper_arm))
    lelb = at(R_lua, lsh, (0.0, 0.0, dims.upper_arm))
    rkn = at(R_rul, rhip, (0.0, 0.0, dims.upper_leg))
    lkn = at(R_lul, lhip, (0.0, 0.0, dims.upper_leg))
    R_rla = R_rua @ rot_y(x[:, 9])
    R_lla = R_lua @ rot_y(x[:, 13])
    R_rll = R_rul @ rot_y(-x[:, 17])
    R_lll = R_lul @ rot_y(-x[:, 21])
    rwr = at(R_rla, relb, (0.0, 0.0, dims.lower_arm))
    lwr = at(R_lla, lelb, (0.0, 0.0, dims.lower_arm))
    rank = at(R_rll, rkn, (0.0, 0.0, dims.lower_leg))
    lank = at(R_lll, lkn, (0.0, 0.0, dims.lower_leg))

    rotations = np.stack([R_t, R_rua, R_rla, R_lua, R_lla, R_rul, R_lul, R_rll, R_lll], axis=1)
    origins = np.stack([pelvis, rsh, relb, lsh, lelb, rhip, lhip, rkn, lkn], axis=1)
    T = np.zeros((m, 9, 4, 4))
    T[..., :3, :3] = rotations
    T[..., :3, 3] = origins
    T[..., 3, 3] = 1.0
    joints = np.stack(
        [pelvis, neck, rsh, relb, rwr, lsh, lelb, lwr, rhip, rkn, rank, lhip, lkn, lank], axis=1
    )
    return FKResult(transforms=T, joints=joints)


def clamp_to_limits(poses: np.ndarray) -> np.ndarray:
    """Enforce the joint limits (``LOWER``/``UPPER`` and the shoulder coupling of
    :func:`constrain_arms`) on ``(m, 22)`` poses; returns a new array."""
    out = np.clip(np.atleast_2d(np.asarray(poses, dtype=np.float64)), LOWER, UPPER)
    for arm in (slice(6, 10), slice(10, 14)):
        constrain_arms(out[:, arm])  # in place, through the view
    return out.reshape(np.shape(poses)) if np.ndim(poses) == 1 else out


def rest_pose(position=(0.0, 0.0, 0.95), yaw: float = 0.0) -> np.ndarray:
    """A standing pose, arms hanging slightly away from the body: ``(22,)``."""
    x = np.zeros(DOF)
    x[0:3] = position
    x[3] = yaw
    x[7] = x[11] = np.deg2rad(10)
    x[9] = x[13] = np.deg2rad(10)
    return x


def torso_frame(torso: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``(m, 3, 3)`` and pelvis position ``(m, 3)`` from ``(m, 6)`` torso DOF."""
    torso = np.atleast_2d(np.asarray(torso, dtype=np.float64))
    cy, sy = np.cos(torso[:, 3]), np.sin(torso[:, 3])
    cp, sp = np.cos(torso[:, 4]), np.sin(torso[:, 4])
    cr, sr = np.cos(torso[:, 5]), np.sin(torso[:, 5])
    # Rz(yaw) Ry(pitch) Rx(roll), written out
    R = np.empty((len(torso), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sp, cp * sr, cp * cr
    return R, torso[:, 0:3].copy()


LIMB_SIDE = {"rarm": -1.0, "larm": 1.0, "rleg": -1.0, "lleg": 1.0}


def limb_root(name: str, R_t: np.ndarray, pelvis: np.ndarray, dims: BodyDimensions) -> np.ndarray:
    """World position ``(m, 3)`` of a limb's root joint (shoulder or hip) for torso frames ``(m, 3, 3)``."""
    s = LIMB_SIDE[name]
    if name.endswith("arm"):
        local = np.array([0.0, s * dims.shoulder_width / 2, dims.torso])
    else:
        local = np.array([0.0, s * dims.hip_width / 2, 0.0])
    return pelvis + np.einsum("mij,j->mi", R_t, local)


def limb_transforms(name: str, R_t: np.ndarray, root: np.ndarray, angles: np.ndarray,
                    dims: BodyDimensions) -> tuple[np.ndarray, np.ndarray]:
    """Part->world transforms ``(m, 2, 4, 4)`` of one limb (upper, lower) and its end joint ``(m, 3)``.

    ``R_t``: ``(m, 3, 3)`` or ``(3, 3)`` torso rotation; ``root``: ``(m, 3)`` or ``(3,)``
    shoulder/hip position; ``angles``: ``(m, 4)`` the limb's partition DOF. The same
    conventions as :func:`forward_kinematics` (tested to agree with it).
    """
    a = np.atleast_2d(np.asarray(angles, dtype=np.float64))
    m = a.shape[0]
    s = LIMB_SIDE[name]
    R_t = np.broadcast_to(R_t, (m, 3, 3))
    root = np.broadcast_to(np.asarray(root, dtype=np.float64), (m, 3))
    R_up = _limb(R_t, root, a[:, 0], a[:, 1], a[:, 2], s)
    arm = name.endswith("arm")
    l_up, l_lo = (dims.upper_arm, dims.lower_arm) if arm else (dims.upper_leg, dims.lower_leg)
    mid = root + R_up[:, :, 2] * l_up
    R_lo = R_up @ rot_y(a[:, 3] if arm else -a[:, 3])
    end = mid + R_lo[:, :, 2] * l_lo
    T = np.zeros((m, 2, 4, 4))
    T[:, 0, :3, :3], T[:, 0, :3, 3] = R_up, root
    T[:, 1, :3, :3], T[:, 1, :3, 3] = R_lo, mid
    T[:, :, 3, 3] = 1.0
    return T, end


def limb_end_height(name: str, R_t: np.ndarray, root: np.ndarray, angles: np.ndarray,
                    dims: BodyDimensions) -> np.ndarray:
    """``(m,)`` the height (world z) of a limb's end joint, the same as
    ``limb_transforms(name, R_t, root, angles, dims)[1][:, 2]`` to rounding, from the third row
    of its rotation chain alone (written out): the support prior needs only the ankles' heights
    of every leg particle, and the full chain's 3 x 3 products cost most of its time.

    ``R_t``: ``(3, 3)`` torso rotation, or ``(m, 3, 3)``; ``root``: ``(3,)`` or ``(m, 3)``;
    ``angles``: ``(m, 4)``.
    """
    a = np.atleast_2d(np.asarray(angles, dtype=np.float64))
    side, arm = LIMB_SIDE[name], name.endswith("arm")
    R_t = np.asarray(R_t, dtype=np.float64)
    r0, r1, r2 = (R_t[..., 2, 0], R_t[..., 2, 1], R_t[..., 2, 2])  # the third row, (m,) or scalars
    cf, sf = np.cos(a[:, 0]), np.sin(a[:, 0])
    ca, sa = np.cos(side * a[:, 1]), np.sin(side * a[:, 1])
    ct, st = np.cos(side * a[:, 2]), np.sin(side * a[:, 2])
    # row 2 of R_t Ry(-flex) Rx(side abd) R0 Rz(side twist) (see _limb), one factor at a time
    u0, u1, u2 = r0 * cf + r2 * sf, r1, r2 * cf - r0 * sf  # . Ry(-flex)
    v0, v1, v2 = u0, u1 * ca + u2 * sa, u2 * ca - u1 * sa  # . Rx(side abd)
    w0, w1, w2 = v0, -v1, -v2  # . R0
    up_x, up_z = w0 * ct + w1 * st, w2  # . Rz(side twist): entries 0 and 2 of the row
    knee = a[:, 3] if arm else -a[:, 3]
    lo_z = up_x * np.sin(knee) + up_z * np.cos(knee)  # row 2 of R_up Ry(knee), column 2
    l_up, l_lo = (dims.upper_arm, dims.lower_arm) if arm else (dims.upper_leg, dims.lower_leg)
    root_z = np.asarray(root, dtype=np.float64)[..., 2]
    return root_z + up_z * l_up + lo_z * l_lo


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms ``(..., 4, 4)``."""
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def limb_world_to_part(name: str, R_t: np.ndarray, root: np.ndarray, angles: np.ndarray,
                       dims: BodyDimensions, k: int = 2) -> np.ndarray:
    """M_q ``(m, k, 4, 4)`` (world -> part) of a limb's upper (and lower, k = 2) part for
    ``(m, 4)`` limb DOF, one torso rotation ``R_t`` ``(3, 3)`` and root position ``(3,)``.

    The same transforms as :func:`limb_transforms` followed by :func:`rigid_inverse`
    (tested to agree), with every rotation product written out entry by entry on
    ``(m,)`` arrays (``Ry(-f) Rx(s a) R0 Rz(s t)``, then the hinge ``Ry(+-e)``): stacked
    3x3 matrix products are slow in NumPy for thousands of particles.
    """
    a = np.asarray(angles, dtype=np.float64)
    m = a.shape[0]
    s = LIMB_SIDE[name]
    arm = name.endswith("arm")
    cb, sb = np.cos(a[:, 0]), -np.sin(a[:, 0])  # Ry(-f)
    cg, sg = np.cos(s * a[:, 1]), np.sin(s * a[:, 1])
    cd, sd = np.cos(s * a[:, 2]), np.sin(s * a[:, 2])
    # B = Ry(-f) Rx(s a) R0 by columns, then L = B Rz(s t); entries L[row][col] are (m,) arrays
    B0 = (cb, 0.0, -sb)
    B1 = (-sb * sg, -cg, -cb * sg)
    B2 = (-sb * cg, sg, -cb * cg)
    L = [[B0[i] * cd + B1[i] * sd, B1[i] * cd - B0[i] * sd, B2[i]] for i in range(3)]
    R = np.asarray(R_t, dtype=np.float64)
    # U = R_t L (upper part -> world)
    U = [[R[i, 0] * L[0][j] + R[i, 1] * L[1][j] + R[i, 2] * L[2][j] for j in range(3)] for i in range(3)]
    root = np.asarray(root, dtype=np.float64)
    out = np.zeros((k, 4, 4, m))  # filled entry by entry contiguously, returned as (m, k, 4, 4)
    out[:, 3, 3] = 1.0
    for i in range(3):  # rows of U^T are the columns of U
        for j in range(3):
            out[0, i, j] = U[j][i]
        out[0, i, 3] = -(U[0][i] * root[0] + U[1][i] * root[1] + U[2][i] * root[2])
    if k > 1:
        e = a[:, 3] if arm else -a[:, 3]
        ce, se = np.cos(e), np.sin(e)
        l_up = dims.upper_arm if arm else dims.upper_leg
        Lo = [[U[i][0] * ce - U[i][2] * se, U[i][1], U[i][0] * se + U[i][2] * ce] for i in range(3)]
        mid = [root[i] + U[i][2] * l_up for i in range(3)]
        for i in range(3):
            for j in range(3):
                out[1, i, j] = Lo[j][i]
            out[1, i, 3] = -(Lo[0][i] * mid[0] + Lo[1][i] * mid[1] + Lo[2][i] * mid[2])
    return out.transpose(3, 0, 1, 2)


def torso_world_to_part(torso: np.ndarray, rel: np.ndarray | None = None) -> np.ndarray:
    """M_q for ``(m, 6)`` torso DOF: the torso's ``(m, 1, 4, 4)``, or ``(m, 1 + k, 4, 4)`` with
    the parts that ride rigidly on it, whose part -> torso transforms are ``rel`` ``(k, 4, 4)``
    (``M_q = rel_q^-1 M_torso``)."""
    R, p = torso_frame(torso)
    W = np.zeros((len(R), 4, 4))
    Rt = np.swapaxes(R, 1, 2)
    W[:, :3, :3], W[:, :3, 3], W[:, 3, 3] = Rt, -(Rt @ p[:, :, None])[:, :, 0], 1.0
    if rel is None:
        return W[:, None]
    # M_q = (T_t rel_q)^-1 = rel_q^-1 T_t^-1 for every particle and part
    ctx = np.tensordot(W, rigid_inverse(rel), axes=([1], [2])).transpose(0, 2, 3, 1)
    return np.concatenate([W[:, None], ctx], axis=1)
