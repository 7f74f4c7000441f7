"""Motions of the simulated person: BVH clips, the chained 360-degree walk and procedural motions.

Every motion is a closed loop of joint positions of a source skeleton, ``(T, 17, 3)`` world
metres in :data:`~mdcad.sim.skeleton.SIM_JOINTS` order, sampled at ``fps``; frame ``T``
equals frame 0, so :meth:`Motion.sample` can play it forever without a jump (the live
source runs for weeks). Body proportions are applied later (:mod:`mdcad.sim.body`).

Named motions (:data:`MOTIONS`):

=================== ===========================================================================
``procedural-walk`` (default, needs no files) a synthetic walk around a circle of radius 0.95 m
                    at 0.7 m/s with arm swing; every side of the body faces every camera
``procedural-wave`` standing, waving both arms overhead while slowly turning on the spot
``stand``           standing, breathing sway, slowly turning on the spot
``circle-walk``     BVH: walk-turn-left clips chained into a closed 360-degree walk
``turn-left``       BVH: the same as ``circle-walk`` (turning clips are always chained)
``turn-right``      BVH: walk-turn-right clips chained into a clockwise 360-degree walk
``walk``, ``run``   BVH clips played on a treadmill (forward drift removed), looped
``wave``            BVH wave-both-hands, played forward then backward (seamless loop)
``raise-hands``     BVH raise-up-both-hands, played forward then backward
``NAME-backwards``  any motion above played in reverse: ``circle-walk-backwards`` walks the
                    circle backwards (facing as before, stepping the other way)
=================== ===========================================================================

BVH clips are looked up in ``$MDCAD_MOCAP_DIR`` or else ``<repo>/../shared/data/mocap``.

Looping a clip (:func:`loop_clip`): the clip is cut at two frames ``s < e`` whose poses match
best (same gait phase); each frame's pose is expressed in its root frame (pelvis position on
the floor and heading); ``n`` copies are chained so that copy ``i+1`` starts where copy ``i``
ended, with a per-copy root transform ``Q`` whose rotation is exactly ``360/n`` degrees, so
``Q^n`` is the identity and the chain closes. The small difference between the clip's own
end transform and ``Q`` is spread linearly over each copy, and the pose difference at each
junction is blended over a few frames. With ``n = 1`` and ``Q`` the identity this removes a
clip's net drift (a treadmill).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mdcad.errors import ConfigError
from mdcad.model.kinematics import DOF, forward_kinematics, rest_pose
from mdcad.model.subject import BodyDimensions
from mdcad.sim.bvh import BvhClip, bvh_world_positions, load_bvh
from mdcad.sim.skeleton import SIM_INDEX, SIM_JOINTS

__all__ = [
    "Motion",
    "MOTIONS",
    "BACKWARDS",
    "reversed_motion",
    "BVH_CLIPS",
    "DEFAULT_MOTION",
    "load_motion",
    "mocap_dir",
    "clip_joints",
    "loop_clip",
    "heading",
    "procedural",
]

DEFAULT_MOTION = "procedural-walk"
#: Named BVH motions -> clip file (in the mocap folder).
BVH_CLIPS = {
    "walk": "dataset-2_walk_normal_001.bvh",
    "turn-left": "dataset-2_walk-turn-left_normal_001.bvh",
    "turn-right": "dataset-2_walk-turn-right_normal_001.bvh",
    "run": "dataset-2_run_normal_001.bvh",
    "wave": "dataset-2_wave-both-hands_normal_001.bvh",
    "raise-hands": "dataset-2_raise-up-both-hands_normal_001.bvh",
    "circle-walk": "dataset-2_walk-turn-left_normal_001.bvh",
}
PROCEDURAL = ("procedural-walk", "procedural-wave", "stand", "procedural-kick", "procedural-squat",
              "procedural-bow", "procedural-punch", "procedural-jacks", "procedural-sidestep")  # fmt: skip
MOTIONS = PROCEDURAL + tuple(BVH_CLIPS)
#: Suffix of a motion name that plays the motion in reverse (:func:`reversed_motion`).
BACKWARDS = "-backwards"

#: Radius of the pelvis path of the circle walks (m).
CIRCLE_RADIUS = 0.95


@dataclass
class Motion:
    """A closed loop of source-skeleton joints.

    ``joints``: ``(T, 17, 3)`` world metres (frame T == frame 0); ``fps``: frames per second.
    """

    name: str
    joints: np.ndarray
    fps: float = 30.0

    @property
    def frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def period(self) -> float:
        """Length of one loop in seconds."""
        return self.frames / self.fps

    def sample(self, t) -> np.ndarray:
        """Joints at time(s) ``t`` (s, any real, wraps around): ``(17, 3)`` or ``(n, 17, 3)``.

        Linear interpolation between frames; bone lengths are restored by re-chaining later.
        """
        ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
        f = np.mod(ts * self.fps, self.frames)
        i0 = np.floor(f).astype(np.int64) % self.frames
        i1 = (i0 + 1) % self.frames
        w = (f - np.floor(f))[:, None, None]
        out = (1.0 - w) * self.joints[i0] + w * self.joints[i1]
        return out[0] if np.ndim(t) == 0 else out

    def total_turn(self) -> float:
        """Net heading change over one loop, radians (2 pi for a circle walk)."""
        yaw = np.unwrap(heading(np.concatenate([self.joints, self.joints[:1]])))
        return float(yaw[-1] - yaw[0])


def heading(joints: np.ndarray) -> np.ndarray:
    """Heading (yaw about world z, radians; 0 = facing +x) of ``(..., 17, 3)`` joints.

    Taken from the subject's right-to-left direction of hips and shoulders together.
    """
    j = np.asarray(joints)
    lat = (j[..., SIM_INDEX["lhip"], :] - j[..., SIM_INDEX["rhip"], :]
           + j[..., SIM_INDEX["lshoulder"], :] - j[..., SIM_INDEX["rshoulder"], :])  # fmt: skip
    return np.arctan2(lat[..., 1], lat[..., 0]) - np.pi / 2


def mocap_dir() -> Path:
    """Where named BVH clips are looked up: ``$MDCAD_MOCAP_DIR`` or ``<repo>/../shared/data/mocap``."""
    env = os.environ.get("MDCAD_MOCAP_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap"


_BVH_MAP = {
    "rshoulder": "UpperArm_R", "relbow": "LowerArm_R", "rwrist": "Hand_R",
    "lshoulder": "UpperArm_L", "lelbow": "LowerArm_L", "lwrist": "Hand_L",
    "rhip": "UpperLeg_R", "rknee": "LowerLeg_R", "rankle": "Foot_R", "rtoe": "Toes_R",
    "lhip": "UpperLeg_L", "lknee": "LowerLeg_L", "lankle": "Foot_L", "ltoe": "Toes_L",
}  # fmt: skip


def clip_joints(clip: BvhClip) -> np.ndarray:
    """Source-skeleton joints of a BVH clip: ``(frames, 17, 3)`` world metres.

    Needs the joints of the project's clips (``Hips``-rooted, ``UpperArm_L``, ``Hand_L`` at the
    wrist, ``Foot_L`` at the ankle, ``Toes_L``, ``Neck``, ``Head``, and the ``_R`` twins).
    """
    P = bvh_world_positions(clip)
    out = np.zeros((clip.frames, len(SIM_JOINTS), 3))
    try:
        for name, bvh in _BVH_MAP.items():
            out[:, SIM_INDEX[name]] = P[:, clip.index(bvh)]
        neck_b, head_b = P[:, clip.index("Neck")], P[:, clip.index("Head")]
    except KeyError as exc:
        raise ConfigError(clip.path, "HIERARCHY", f"not a supported skeleton: {exc.args[0]}") from None
    out[:, SIM_INDEX["pelvis"]] = (out[:, SIM_INDEX["rhip"]] + out[:, SIM_INDEX["lhip"]]) / 2
    out[:, SIM_INDEX["neck"]] = (out[:, SIM_INDEX["rshoulder"]] + out[:, SIM_INDEX["lshoulder"]]) / 2
    up = head_b - neck_b
    up /= np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)
    out[:, SIM_INDEX["head"]] = head_b + 0.09 * up
    return out


# --- planar root frames (theta, x, y) -------------------------------------------------------


def _rot2(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _compose(a, b):
    """SE(2) composition a * b of (theta, x, y) triples."""
    t = a[1:] + _rot2(a[0]) @ b[1:]
    return np.array([a[0] + b[0], t[0], t[1]])


def _inverse(a):
    t = -(_rot2(-a[0]) @ a[1:])
    return np.array([-a[0], t[0], t[1]])


def _apply(g, joints):
    """Apply planar transform g to ``(17, 3)`` joints (rotation about z, then translation)."""
    R = np.eye(3)
    R[:2, :2] = _rot2(g[0])
    return joints @ R.T + np.array([g[1], g[2], 0.0])


def loop_clip(P: np.ndarray, copies: int, turn_sign: float = 1.0, radius: float | None = None,
              blend: int = 4, min_frac: float = 0.5) -> np.ndarray:  # fmt: skip
    """Make a closed loop out of a clip's joints ``P`` ``(T, 17, 3)``; see the module docstring.

    ``copies`` = n chained copies; the per-copy rotation is ``turn_sign * 360/n`` degrees
    (0 when n = 1). ``radius``: if given (n > 1), the root path is scaled so that the loop's
    circle has this radius. Returns ``(n * (e - s), 17, 3)``.
    """
    T = P.shape[0]
    yaw = np.unwrap(heading(P))
    root = np.stack([yaw, P[:, 0, 0], P[:, 0, 1]], axis=1)
    local = np.stack([_apply(_inverse(root[k]), P[k]) for k in range(T)])
    phi = 0.0 if copies == 1 else turn_sign * 2 * np.pi / copies
    best = None
    lo = max(blend, 1)
    for s in range(lo, T // 3 + 1):
        for e in range(max(s + int(min_frac * T), 2 * T // 3), T - 1):
            cost = float(np.sum((local[e] - local[s]) ** 2))
            if copies > 1:
                # prefer cuts whose own turn is close to the per-copy turn
                cost += 0.5 * (yaw[e] - yaw[s] - phi) ** 2
            if best is None or cost < best[0]:
                best = (cost, s, e)
    _, s, e = best
    rel = np.stack([_compose(_inverse(root[s]), root[k]) for k in range(s, e + 1)])  # (L+1, 3)
    L = e - s
    if copies > 1:
        chord = np.hypot(rel[-1, 1], rel[-1, 2])
        natural = chord / (2 * abs(np.sin(phi / 2)))
        if radius is not None and natural > 0:
            rel[:, 1:] *= radius / natural
        q = np.array([phi, rel[-1, 1], rel[-1, 2]])
    else:
        q = np.zeros(3)
    # D(alpha): spread R_e^{-1} Q linearly over the copy so that the copy ends exactly at Q.
    d1 = _compose(_inverse(rel[-1]), q)
    delta = local[e] - local[s]
    frames = []
    for i in range(copies):
        start = np.zeros(3)
        for _ in range(i):
            start = _compose(start, q)
        for k in range(L):
            a = k / L
            g = _compose(start, _compose(rel[k], a * d1))
            pose = local[s + k].copy()
            if k < blend:
                pose += delta * 0.5 * (1 - k / blend)
            if k >= L - blend:
                pose -= delta * 0.5 * (1 - (L - k) / blend)
            frames.append(_apply(g, pose))
    return np.stack(frames)


def _recentre(joints: np.ndarray) -> np.ndarray:
    """Move the pelvis path's bounding-box centre to the room centre (0, 0)."""
    p = joints[:, 0, :2]
    c = (p.min(axis=0) + p.max(axis=0)) / 2
    out = joints.copy()
    out[..., 0] -= c[0]
    out[..., 1] -= c[1]
    return out


def _from_clip(name: str, path: Path) -> Motion:
    clip = load_bvh(path)
    P = clip_joints(clip)
    fps = 1.0 / clip.frame_time
    if name in ("circle-walk", "turn-left", "turn-right") or _turns(P):
        yaw = np.unwrap(heading(P))
        turn = yaw[-1] - yaw[0]
        copies = max(2, int(round(2 * np.pi / max(abs(turn), 0.3))))
        J = loop_clip(P, copies, np.sign(turn) or 1.0, radius=0.85 * CIRCLE_RADIUS)
    elif np.ptp(P[:, 0, :2], axis=0).max() < 0.6:
        # a clip on the spot (wave, raise hands): forward then backward, seamless
        J = np.concatenate([P, P[-2:0:-1]])
    else:
        J = loop_clip(P, 1)
    return Motion(name=name, joints=_recentre(J), fps=fps)


def _turns(P: np.ndarray) -> bool:
    """Whether a clip turns by more than 45 degrees (it is then chained into a circle)."""
    yaw = np.unwrap(heading(P))
    return bool(abs(yaw[-1] - yaw[0]) > np.pi / 4)


def load_motion(spec: str | None = None) -> Motion:
    """A named motion (:data:`MOTIONS`) or a path to a ``.bvh`` file; None = the default.

    A named BVH motion whose clip is missing raises :class:`ConfigError` saying where it looked.
    """
    spec = spec or DEFAULT_MOTION
    if spec.endswith(BACKWARDS) and spec[: -len(BACKWARDS)] in MOTIONS:
        return reversed_motion(load_motion(spec[: -len(BACKWARDS)]))
    if spec in PROCEDURAL:
        return procedural(spec)
    if spec in BVH_CLIPS:
        folder = mocap_dir()
        path = folder / BVH_CLIPS[spec]
        if not path.is_file():
            raise ConfigError(
                str(path),
                "motion",
                f"motion {spec!r} needs the BVH clip {BVH_CLIPS[spec]} but it is not in {folder} "
                "(set MDCAD_MOCAP_DIR to the folder holding the clips)",
            )
        return _from_clip(spec, path)
    if spec.lower().endswith(".bvh"):
        path = Path(spec)
        if not path.is_file():
            raise ConfigError(spec, "motion", "BVH file not found")
        return _from_clip(path.stem, path)
    raise ConfigError(
        None, "motion",
        f"unknown motion {spec!r} (known: {', '.join(MOTIONS)}, each also NAME{BACKWARDS}, or a .bvh file)"
    )


def reversed_motion(motion: Motion) -> Motion:
    """``motion`` played backwards in time (a walk becomes walking backwards: the same poses
    facing the same way, the feet stepping the other way). Still a closed loop."""
    return Motion(name=motion.name + BACKWARDS, joints=motion.joints[::-1].copy(), fps=motion.fps)


# --- procedural motions -----------------------------------------------------------------------


def _fk_joints(poses: np.ndarray) -> np.ndarray:
    """Source-skeleton joints of tracker-model poses ``(T, 22)`` on a standard adult -> ``(T, 17, 3)``.

    The tracker's forward kinematics gives the 14 joint centres; the head centre and the balls
    of the feet are added from the part frames. Only the skeleton is taken from the tracker's
    model; the surface is the simulator's own.
    """
    dims = BodyDimensions.standard()
    fk = forward_kinematics(poses, dims)
    out = np.zeros((poses.shape[0], len(SIM_JOINTS), 3))
    names = ("pelvis", "neck", "rshoulder", "relbow", "rwrist", "lshoulder", "lelbow", "lwrist",
             "rhip", "rknee", "rankle", "lhip", "lknee", "lankle")  # fmt: skip
    for k, n in enumerate(names):
        out[:, SIM_INDEX[n]] = fk.joints[:, k]
    Rt = fk.transforms[:, 0, :3, :3]
    out[:, SIM_INDEX["head"]] = out[:, SIM_INDEX["neck"]] + Rt @ np.array([0.01, 0.0, 0.2])
    for side, part in (("r", 7), ("l", 8)):
        R = fk.transforms[:, part, :3, :3]  # lower leg: z down the shank, x forward
        out[:, SIM_INDEX[side + "toe"]] = out[:, SIM_INDEX[side + "ankle"]] + R @ np.array([0.13, 0.0, 0.02])
    return out


def procedural(name: str, fps: float = 30.0) -> Motion:
    """The built-in motions (no files): ``procedural-walk``, ``procedural-wave``, ``stand`` and
    the motions on the spot of ``_ON_THE_SPOT``."""
    d = np.deg2rad
    if name == "procedural-walk":
        speed, stride_time = 0.7, 1.1
        lap = 2 * np.pi * CIRCLE_RADIUS / speed
        strides = max(1, int(round(lap / stride_time)))
        n = int(round(lap * fps))
        t = np.arange(n) / fps
        theta = 2 * np.pi * t / (n / fps)
        ph = 2 * np.pi * strides * t / (n / fps)
        x = np.zeros((n, DOF))
        x[:, 0] = CIRCLE_RADIUS * np.cos(theta)
        x[:, 1] = CIRCLE_RADIUS * np.sin(theta)
        x[:, 2] = 0.93 + 0.015 * np.cos(2 * ph)
        x[:, 3] = theta + np.pi / 2 + d(3) * np.sin(ph)  # walking counter-clockwise
        x[:, 4] = d(4)
        x[:, 5] = d(2) * np.sin(ph)
        x[:, 6] = d(18) * np.sin(ph + np.pi)  # right arm swings against the right leg
        x[:, 10] = d(18) * np.sin(ph)
        x[:, 7] = x[:, 11] = d(8)
        x[:, 9] = d(20) + d(10) * (1 + np.sin(ph + np.pi))
        x[:, 13] = d(20) + d(10) * (1 + np.sin(ph))
        x[:, 14] = d(5) + d(22) * np.sin(ph)
        x[:, 18] = d(5) + d(22) * np.sin(ph + np.pi)
        x[:, 17] = (
            d(5) + d(30) * np.clip(np.sin(ph - 1.2), 0, None) ** 1.5 + d(5) * np.clip(np.sin(ph), 0, None)
        )
        x[:, 21] = d(5) + d(30) * np.clip(np.sin(ph + np.pi - 1.2), 0, None) ** 1.5 + d(5) * np.clip(
            np.sin(ph + np.pi), 0, None)  # fmt: skip
        return Motion(name, _fk_joints(x), fps)
    if name in ("procedural-wave", "stand"):
        period = 12.0
        n = int(round(period * fps))
        t = np.arange(n) / fps
        x = np.tile(rest_pose((0.0, 0.0, 0.95)), (n, 1))
        x[:, 3] = 2 * np.pi * t / period  # one slow turn on the spot per loop
        x[:, 2] += 0.003 * np.sin(2 * np.pi * t / 4.0)
        x[:, 5] = d(1.5) * np.sin(2 * np.pi * t / 6.0)
        if name == "procedural-wave":
            w = 2 * np.pi * t / 1.5
            lift = np.clip(2.5 * np.sin(2 * np.pi * t / 6.0) + 1.5, 0, 1)  # arms up most of the time
            x[:, 7] = x[:, 11] = d(10) + lift * d(115)
            x[:, 6] = x[:, 10] = lift * d(15)
            x[:, 9] = d(15) + lift * (d(30) + d(25) * np.sin(w))
            x[:, 13] = d(15) + lift * (d(30) + d(25) * np.sin(w + np.pi))
        return Motion(name, _fk_joints(x), fps)
    if name in _ON_THE_SPOT:
        return Motion(name, _fk_joints(_on_the_spot(name, fps)), fps)
    raise ConfigError(None, "motion", f"unknown procedural motion {name!r} (known: {', '.join(PROCEDURAL)})")


#: Motions on the spot that none of the named clips shows (each turns once per 12 s loop, so
#: that both cameras see every side): a front kick of each leg in turn, squats with the feet
#: planted, bows from the hips, punches of each arm in turn from a guard, jumping jacks, side
#: steps to the left and right.
_ON_THE_SPOT = ("procedural-kick", "procedural-squat", "procedural-bow", "procedural-punch",
                "procedural-jacks", "procedural-sidestep")  # fmt: skip


def _bump(u):
    """0 -> 1 -> 0 smoothly as ``u`` goes over [0, 1] (0 outside)."""
    return 0.5 - 0.5 * np.cos(2 * np.pi * np.clip(u, 0.0, 1.0))


def _on_the_spot(name: str, fps: float) -> np.ndarray:
    """Tracker-model poses ``(T, 22)`` of the ``_ON_THE_SPOT`` motions (every cycle divides
    the 12 s loop, so the loop is seamless)."""
    d = np.deg2rad
    period = 12.0
    n = int(round(period * fps))
    t = np.arange(n) / fps
    x = np.tile(rest_pose((0.0, 0.0, 0.95)), (n, 1))
    x[:, 3] = 2 * np.pi * t / period
    if name == "procedural-kick":  # 1.5 s per kick, legs in turn; the arms go out for balance
        u = (t % 1.5) / 1.5
        b = _bump(u / 0.5)
        right = (np.floor(t / 1.5) % 2) == 0
        x[:, 14] += right * b * d(75)
        x[:, 18] += ~right * b * d(75)
        knee = b * d(40) * (1 - np.sin(np.pi * np.clip(u / 0.5, 0, 1)))  # chambered, then straight
        x[:, 17] += right * knee
        x[:, 21] += ~right * knee
        x[:, 7] += b * d(25)
        x[:, 11] += b * d(25)
        x[:, 4] -= b * d(8)
    elif name == "procedural-squat":  # 3 s per squat, feet planted, arms forward
        b = _bump((t % 3.0) / 3.0)
        hip, knee = d(85) * b, d(115) * b
        dims = BodyDimensions.standard()
        # the ankle stays where it is: the pelvis drops and moves back by what the bent leg
        # takes in (thigh at ``hip`` from the vertical, shank at ``knee - hip`` behind it)
        drop = dims.upper_leg * (1 - np.cos(hip)) + dims.lower_leg * (1 - np.cos(knee - hip))
        back = dims.upper_leg * np.sin(hip) - dims.lower_leg * np.sin(knee - hip)
        x[:, 0] -= back * np.cos(x[:, 3])
        x[:, 1] -= back * np.sin(x[:, 3])
        x[:, 2] -= drop
        x[:, 4] = d(40) * b
        x[:, 14] = x[:, 18] = hip + x[:, 4]  # hip flexion is measured from the bent trunk
        x[:, 17] = x[:, 21] = knee
        x[:, 6] = x[:, 10] = d(85) * b
    elif name == "procedural-bow":  # 2.4 s per bow from the hips
        b = _bump((t % 2.4) / 2.4)
        x[:, 4] = d(60) * b
        x[:, 14] = x[:, 18] = d(55) * b  # hip flexion from the trunk: the legs stay nearly upright
        x[:, 6] = x[:, 10] = d(40) * b
    elif name == "procedural-punch":  # guard; a straight punch every 0.6 s, arms in turn
        b = _bump((t % 0.6) / 0.6)
        right = (np.floor(t / 0.6) % 2) == 0
        for on, sh in ((right, 6), (~right, 10)):
            x[:, sh] = d(30) + on * b * d(60)
            x[:, sh + 1] = d(15)
            x[:, sh + 3] = d(110) - on * b * d(100)
        x[:, 14] = x[:, 18] = d(10)
        x[:, 17] = x[:, 21] = d(20)
        x[:, 2] = 0.93
    elif name == "procedural-sidestep":  # side steps: 0.6 m to the left and back every 3 s
        side = 0.3 * np.sin(2 * np.pi * t / 3.0)  # along the subject's left
        x[:, 0] -= side * np.sin(x[:, 3])
        x[:, 1] += side * np.cos(x[:, 3])
        # four steps each way: the leading leg opens, the other closes to it
        u = (t % 0.75) / 0.75
        lead_left = np.cos(2 * np.pi * t / 3.0) > 0  # moving to the left
        open_ = _bump(u / 0.5) * d(18)
        close = _bump((u - 0.5) / 0.5) * d(10)
        x[:, 19] = np.where(lead_left, open_, close)  # left hip abduction
        x[:, 15] = np.where(lead_left, close, open_)  # right hip abduction
        x[:, 17] = x[:, 21] = d(15)
        x[:, 2] = 0.94 - 0.02 * _bump(u)
        x[:, 7] = x[:, 11] = d(20)
    elif name == "procedural-jacks":  # 1.2 s per jumping jack
        b = _bump((t % 1.2) / 1.2)
        x[:, 7] = x[:, 11] = d(10) + d(150) * b
        x[:, 15] = x[:, 19] = d(22) * b
        x[:, 2] += 0.04 * np.clip(np.sin(2 * np.pi * t / 0.6), 0, None) ** 2 - 0.05 * b
    return x
