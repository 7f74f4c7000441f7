"""The simulated person: random body proportions and the rendered surface.

The surface is deliberately *not* the tracker's extended-cylinder model (``mdcad.model.shape``):
limbs, neck, hands and feet are tapered capsules (the convex hull of two spheres of different
radii: a truncated cone tangent to both end spheres, ray-cast exactly), the pelvis, abdomen,
chest and head are ellipsoids, and the shoulders and ankles carry extra spheres. Proportions (height
1.55-1.95 m, each segment ratio, girths, head size) are drawn from the seed; the height and the
girths can be given instead (``mdcad simulate --height``, ``--girth``).

:class:`Actor` puts a :class:`Body` on a :class:`~mdcad.sim.motion.Motion`: at any time it
re-chains the motion's source joints to the body's bone lengths and lifts them so the soles
stand on the floor; the same joints give the ground truth and carry the surface.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mdcad.model.subject import RATIOS, STANDARD_HEIGHT, BodyDimensions
from mdcad.sim.motion import Motion
from mdcad.sim.skeleton import SIM_INDEX, SIM_JOINTS, rechain

__all__ = ["Body", "Actor", "Surface"]

J = SIM_INDEX


#: Accepted overrides of :meth:`Body.random` (standing height in metres; girth factors of a
#: standard adult's radii): a small child to a very tall adult, a thin to a heavy build.
HEIGHT_RANGE = (0.9, 2.3)
GIRTH_RANGE = (0.6, 1.8)
_SIZE_RANGES = {"height": HEIGHT_RANGE, "girth": GIRTH_RANGE, "limb_girth": GIRTH_RANGE}


def size_problem(name: str, value: float) -> str | None:
    """Why ``value`` cannot be the ``name`` size (``height``, ``girth``, ``limb_girth``) of
    :meth:`Body.random`, or None when it can."""
    lo, hi = _SIZE_RANGES[name]
    return None if lo <= value <= hi else f"{name} {value!r} is outside [{lo}, {hi}]"


def _given(value: float | None, drawn: float) -> float:
    return drawn if value is None else float(value)


@dataclass(frozen=True)
class Surface:
    """The body surface at one instant, world metres.

    ``spheres``: ``(n, 4)`` centre xyz and radius; ellipsoids: ``ell_centres`` ``(k, 3)``,
    ``ell_axes`` ``(k, 3, 3)`` (columns = unit semi-axis directions) and ``ell_radii`` ``(k, 3)``
    semi-axis lengths; ``capsules``: ``(c, 8)`` tapered capsules, end a xyz, end b xyz, radius
    at a, radius at b.
    """

    spheres: np.ndarray
    ell_centres: np.ndarray
    ell_axes: np.ndarray
    ell_radii: np.ndarray
    capsules: np.ndarray = field(default_factory=lambda: np.zeros((0, 8)))


@dataclass(frozen=True)
class Body:
    """One simulated person's proportions (metres).

    ``dims``: the true joint-centre dimensions (what ``subject.yaml`` holds).
    """

    dims: BodyDimensions
    ankle_height: float
    foot_length: float
    head_offset: float  # mid-shoulder (neck) joint to head centre
    head_radii: tuple[float, float, float]  # forward, lateral, vertical
    girth: float
    belly: float
    limb_girth: float

    @classmethod
    def random(cls, rng: np.random.Generator, height: float | None = None, girth: float | None = None,
               limb_girth: float | None = None) -> Body:
        """Draw proportions from ``rng``: height U(1.55, 1.95) m, each segment ratio +-8 %,
        girths 0.85-1.2 of a standard adult's.

        ``height``, ``girth`` (trunk, neck, shoulders and thigh roots) and ``limb_girth`` (the
        limbs), when given, replace the drawn values; everything else is drawn as without them
        (the same numbers are taken from ``rng``), so a seed keeps its proportions, timing and
        noise and only the overridden sizes change.
        """
        for name, value in (("height", height), ("girth", girth), ("limb_girth", limb_girth)):
            problem = None if value is None else size_problem(name, value)
            if problem:
                raise ValueError(problem)
        h = float(rng.uniform(1.55, 1.95))
        h = h if height is None else float(height)
        ratios = {k: r * float(np.clip(1 + rng.normal(0, 0.04), 0.92, 1.08)) for k, r in RATIOS.items()}
        dims = {k: r * h for k, r in ratios.items()}
        s = h / STANDARD_HEIGHT
        ankle_h = 0.039 * h
        head_vert = 0.118 * s * float(rng.uniform(0.93, 1.07))
        top = h - ankle_h - dims["lower_leg"] - dims["upper_leg"] - dims["torso"]
        off = top - head_vert
        lo, hi = 0.15 * s, 0.24 * s
        if not lo <= off <= hi:  # keep the neck plausible: move the difference into the torso
            want = float(np.clip(off, lo, hi))
            dims["torso"] += off - want
            off = want
        head = (
            0.102 * s * float(rng.uniform(0.94, 1.06)),
            0.079 * s * float(rng.uniform(0.94, 1.06)),
            head_vert,
        )
        return cls(
            dims=BodyDimensions(height=h, **dims),
            ankle_height=ankle_h,
            foot_length=0.075 * h,
            head_offset=off,
            head_radii=head,
            girth=_given(girth, float(rng.uniform(0.85, 1.2))),
            belly=float(rng.uniform(0.9, 1.25)),
            limb_girth=_given(limb_girth, float(rng.uniform(0.9, 1.12))),
        )

    @property
    def scale(self) -> float:
        return self.dims.height / STANDARD_HEIGHT

    def bone_lengths(self) -> np.ndarray:
        """``(17,)`` length of the bone ending at each joint of SIM_JOINTS (0 at the pelvis)."""
        d = self.dims
        L = np.zeros(len(SIM_JOINTS))
        L[J["neck"]] = d.torso
        L[J["head"]] = self.head_offset
        L[J["rshoulder"]] = L[J["lshoulder"]] = d.shoulder_width / 2
        L[J["relbow"]] = L[J["lelbow"]] = d.upper_arm
        L[J["rwrist"]] = L[J["lwrist"]] = d.lower_arm
        L[J["rhip"]] = L[J["lhip"]] = d.hip_width / 2
        L[J["rknee"]] = L[J["lknee"]] = d.upper_leg
        L[J["rankle"]] = L[J["lankle"]] = d.lower_leg
        L[J["rtoe"]] = L[J["ltoe"]] = self.foot_length
        return L

    # --- surface ------------------------------------------------------------------------------

    def _chains(self):
        """Tapered capsules: (start, end, r0, r1, kind); start/end are joint names or
        derived points ('rheel', 'rtip', 'rhand', 'headbase')."""
        s, g, lg = self.scale, self.girth, self.limb_girth
        out = [("neck", "headbase", 0.052 * s * g, 0.048 * s * g)]
        for side in "rl":
            out += [
                (side + "shoulder", side + "elbow", 0.047 * s * lg * g, 0.037 * s * lg),
                (side + "elbow", side + "wrist", 0.036 * s * lg, 0.026 * s * lg),
                (side + "wrist", side + "hand", 0.029 * s, 0.025 * s),
                (side + "hip", side + "knee", 0.083 * s * lg * g, 0.054 * s * lg),
                (side + "knee", side + "ankle", 0.052 * s * lg, 0.036 * s),
                (side + "heel", side + "toe", 0.035 * s, 0.028 * s),
                (side + "toe", side + "tip", 0.028 * s, 0.021 * s),
            ]
        return out

    def _points(self, j: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Named points (joints and derived) of one skeleton ``(17, 3)``, and the torso frame."""
        p = {n: j[i] for n, i in J.items()}
        z = p["neck"] - p["pelvis"]
        z /= np.linalg.norm(z)
        y = p["lhip"] - p["rhip"] + p["lshoulder"] - p["rshoulder"]
        y = y - z * (y @ z)
        y /= max(np.linalg.norm(y), 1e-9)
        x = np.cross(y, z)
        torso = np.stack([x, y, z], axis=1)
        s = self.scale
        hdir = p["head"] - p["neck"]
        hdir /= max(np.linalg.norm(hdir), 1e-9)
        p["headbase"] = p["head"] - hdir * 0.7 * self.head_radii[2]
        for side in "rl":
            fore = p[side + "wrist"] - p[side + "elbow"]
            fore /= max(np.linalg.norm(fore), 1e-9)
            p[side + "hand"] = p[side + "wrist"] + fore * 0.12 * s
            shank = p[side + "ankle"] - p[side + "knee"]
            shank /= max(np.linalg.norm(shank), 1e-9)
            foot = p[side + "toe"] - p[side + "ankle"]
            foot /= max(np.linalg.norm(foot), 1e-9)
            p[side + "heel"] = p[side + "ankle"] + shank * (self.ankle_height - 0.035 * s) - foot * 0.02 * s
            p[side + "tip"] = p[side + "toe"] + foot * 0.05 * s
        return p, torso

    def surface(self, skeleton: np.ndarray) -> Surface:
        """The surface of one skeleton ``(17, 3)`` (world metres)."""
        p, torso = self._points(np.asarray(skeleton, dtype=np.float64))
        caps = np.array([np.concatenate([p[a], p[b], [r0, r1]]) for a, b, r0, r1 in self._chains()])
        spheres = []
        s, g, d = self.scale, self.girth, self.dims
        for side in "rl":
            spheres.append(np.concatenate([p[side + "shoulder"], [0.052 * s * g]])[None])
            spheres.append(np.concatenate([p[side + "ankle"], [0.040 * s]])[None])
        x, z = torso[:, 0], torso[:, 2]
        pel, T = p["pelvis"], d.torso
        centres = [pel + z * 0.03 * s, pel + z * 0.42 * T + x * 0.005 * self.belly, pel + z * 0.72 * T]
        radii = [
            (0.105 * s * g, d.hip_width / 2 + 0.075 * s * g, 0.115 * s),
            (0.10 * s * g * self.belly, 0.14 * s * g, 0.16 * s),
            (0.115 * s * g, d.shoulder_width / 2 * 0.92 + 0.02 * s * g, 0.185 * s),
        ]
        axes = [torso, torso, torso]
        hz = p["head"] - p["neck"]
        hz /= np.linalg.norm(hz)
        hx = x - hz * (x @ hz)
        hx /= max(np.linalg.norm(hx), 1e-9)
        centres.append(p["head"])
        axes.append(np.stack([hx, np.cross(hz, hx), hz], axis=1))
        radii.append(self.head_radii)
        return Surface(
            spheres=np.concatenate(spheres, axis=0),
            capsules=caps,
            ell_centres=np.asarray(centres),
            ell_axes=np.asarray(axes),
            ell_radii=np.asarray(radii, dtype=np.float64),
        )

    def sole_height(self, skeleton: np.ndarray) -> np.ndarray:
        """Height of the lowest point of the feet of ``(..., 17, 3)`` skeletons -> ``(...)``."""
        sk = np.asarray(skeleton)
        s = self.scale
        lows = []
        for side in "rl":
            knee, ankle, toe = (sk[..., J[side + n], :] for n in ("knee", "ankle", "toe"))
            shank = ankle - knee
            shank /= np.maximum(np.linalg.norm(shank, axis=-1, keepdims=True), 1e-9)
            foot = toe - ankle
            foot /= np.maximum(np.linalg.norm(foot, axis=-1, keepdims=True), 1e-9)
            heel = ankle + shank * (self.ankle_height - 0.035 * s) - foot * 0.02 * s
            tip = toe + foot * 0.05 * s
            lows += [heel[..., 2] - 0.035 * s, toe[..., 2] - 0.028 * s, tip[..., 2] - 0.021 * s,
                     ankle[..., 2] - 0.040 * s]  # fmt: skip
        return np.min(np.stack(lows), axis=0)


class Actor:
    """A body performing a motion: :meth:`skeleton` ``(t) -> (17, 3)`` world metres.

    The vertical offset that puts the soles on the floor is fixed once per actor (the 10th
    percentile of the lowest sole over one loop is placed at z = 0), so jumps stay jumps.
    """

    def __init__(self, body: Body, motion: Motion):
        self.body = body
        self.motion = motion
        self._lengths = body.bone_lengths()
        sk = rechain(motion.joints, self._lengths)
        self._lift = -float(np.percentile(body.sole_height(sk), 10))

    def skeleton(self, t) -> np.ndarray:
        """Skeleton at time(s) ``t`` (s): ``(17, 3)`` or ``(n, 17, 3)`` world metres."""
        sk = rechain(self.motion.sample(t), self._lengths)
        sk[..., 2] += self._lift
        return sk

    def markers(self, t) -> np.ndarray:
        """Ground-truth markers RW, LW, RA, LA at time(s) ``t``: ``(4, 3)`` or ``(n, 4, 3)``."""
        sk = self.skeleton(t)
        return sk[..., [J["rwrist"], J["lwrist"], J["rankle"], J["lankle"]], :]

    def surface(self, t: float) -> Surface:
        return self.body.surface(self.skeleton(float(t)))
