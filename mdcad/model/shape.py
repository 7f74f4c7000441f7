"""Extended-cylinder shape model of the paper's section III-B, and eq. (7) in NumPy.

Each body part is an extended cylinder along its local z-axis: its cross-section at
height z is four quarter ellipses with half-radii ``a_j f_j(z)`` along x and
``b_j g_j(z)`` along y (eq. 2), quadrant j = 1 (x>0, y>0), 2 (x<0, y>0), 3 (x<0, y<0),
4 (x>0, y<0). Because x points to the front of every part, the four half-radii reduce to
``a_front`` (j = 1, 4), ``a_back`` (j = 2, 3), ``b_left`` (j = 1, 2; y > 0) and
``b_right`` (j = 3, 4).

Profiles (g_j = 1 everywhere, eq. 5):

* torso: f_1 = f_4 = 1 below c and sqrt((l-z)/(l-c)) above (eq. 3), f_2 = f_3 the same
  with d (eq. 4);
* upper legs: f_1 = f_4 = 1, f_2 = f_3 linear, 1 - k z / l (the paper's Fig. 4);
* arms and lower legs: perfect cylinders.

A part's shape frame may sit ``z0`` along the axis from its joint (the torso starts below
the hip joint centres); shape heights z below are in that frame, ``0 <= z <= l``.

Areas of interest (Fig. 5): the likelihood only uses points whose shape height lies in
``[aoi_lo, aoi_hi]`` and, on the torso, not in the shoulder regions
(``z > shoulder_z`` and ``|y| > shoulder_y``). Points outside a part's area of interest
are not associated with that part.

The head (not one of the paper's nine parts): an upright elliptic cylinder riding on the
torso, in the torso's own frame (``z0`` puts it above the neck), covering the band of the
head around its widest part; it is scored with the torso (index ``HEAD`` after the nine
``PARTS``) so that the head's points pin down where the neck is. It uses the same
eq. (7) as the other parts (no taper).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mdcad.model.kinematics import PARTS
from mdcad.model.subject import BodyDimensions

__all__ = ["PartShape", "ShapeModel", "signed_distance", "PACKED_FIELDS", "HEAD", "HEAD_BAND", "HEAD_RADII"]

#: Column order of :meth:`ShapeModel.packed` (the layout the OpenCL kernels read).
PACKED_FIELDS = (
    "a_front", "a_back", "b_left", "b_right",
    "length", "z0", "c_front", "c_back", "k_front", "k_back",
    "aoi_lo", "aoi_hi", "shoulder_z", "shoulder_y", "pad0", "pad1",
)  # fmt: skip

_NO_TAPER = 1e9
_F_FLOOR = 1e-3

#: Part index of the head in likelihood calls (after the nine ``PARTS``).
HEAD = 9
#: The head's scored band: from and to this height above the neck joint (metres for a
#: 1.75 m subject, scaled with height), around the head's widest part (centre ~0.20).
HEAD_BAND = (0.14, 0.26)
#: The head's half-depth (front and back) and half-width, metres at 1.75 m (standard adult
#: head length ~0.20 m, breadth ~0.155 m).
HEAD_RADII = (0.100, 0.078)


@dataclass(frozen=True)
class PartShape:
    """Shape parameters theta_shape of one body part (metres)."""

    a_front: float
    a_back: float
    b_left: float
    b_right: float
    length: float
    z0: float = 0.0
    c_front: float = _NO_TAPER  # eq. (3): square-root taper above c, front half
    c_back: float = _NO_TAPER  # eq. (4): the same with d, back half
    k_front: float = 0.0  # linear taper 1 - k z / l (upper legs)
    k_back: float = 0.0
    aoi_lo: float = 0.0
    aoi_hi: float = _NO_TAPER
    shoulder_z: float = _NO_TAPER
    shoulder_y: float = _NO_TAPER

    @classmethod
    def cylinder(cls, radius: float, length: float, aoi=(0.0, 1.0), **kw) -> PartShape:
        return cls(radius, radius, radius, radius, length,
                   aoi_lo=aoi[0] * length, aoi_hi=aoi[1] * length, **kw)  # fmt: skip


@dataclass(frozen=True)
class ShapeModel:
    """The 9 parts' shapes, in ``PARTS`` order, and the head's (``None``: no head).

    The head's shape frame is the torso's (its ``z0`` is its height above the pelvis), so
    a likelihood scores it with the torso's world-to-part transform.
    """

    parts: tuple[PartShape, ...]
    head: PartShape | None = None

    @classmethod
    def from_dimensions(cls, dims: BodyDimensions) -> ShapeModel:
        """Shape parameters for a subject: lengths from ``dims``, radii scaled with height."""
        s = dims.scale
        w = dims.shoulder_width
        z0 = -0.10 * s  # the trunk reaches 10 cm below the hip joint centres (1.75 m subject)
        top = dims.torso + 0.05 * s
        lt = top - z0
        # trunk depth 0.23 m at 1.75 m (0.13 H: an adult's chest ~0.14 H, waist ~0.12 H deep);
        # a trunk thinner than the person's makes the fit turn it towards the cameras' diagonal
        torso = PartShape(
            a_front=0.12 * s, a_back=0.11 * s, b_left=0.46 * w, b_right=0.46 * w,
            length=lt, z0=z0, c_front=0.72 * lt, c_back=0.80 * lt,
            aoi_lo=0.06 * s, aoi_hi=lt,
            shoulder_z=(dims.torso - z0) - 0.10 * s, shoulder_y=0.55 * w,
        )  # fmt: skip
        upper_arm = PartShape.cylinder(0.048 * s, dims.upper_arm, aoi=(0.2, 0.92))
        lower_arm = PartShape.cylinder(0.038 * s, dims.lower_arm + 0.09 * s, aoi=(0.1, 1.0))
        lu = dims.upper_leg
        upper_leg = PartShape(
            a_front=0.080 * s, a_back=0.090 * s, b_left=0.078 * s, b_right=0.078 * s,
            length=lu, k_back=0.40, aoi_lo=0.15 * lu, aoi_hi=0.92 * lu,
        )  # fmt: skip
        lower_leg = PartShape.cylinder(0.052 * s, dims.lower_leg, aoi=(0.1, 0.95))
        lo, hi = HEAD_BAND
        head = PartShape(a_front=HEAD_RADII[0] * s, a_back=HEAD_RADII[0] * s, b_left=HEAD_RADII[1] * s,
                         b_right=HEAD_RADII[1] * s, length=(hi - lo) * s, z0=dims.torso + lo * s)  # fmt: skip
        return cls((torso, upper_arm, lower_arm, upper_arm, lower_arm,
                    upper_leg, upper_leg, lower_leg, lower_leg), head)  # fmt: skip

    def part(self, q: int) -> PartShape:
        """The shape of part index ``q``: ``0..8`` (``PARTS``) or ``HEAD``."""
        if q == HEAD and self.head is not None:
            return self.head
        if not 0 <= q < len(self.parts):
            raise IndexError(f"no part {q} in the shape model (0..{len(self.parts) - 1}"
                             f"{', HEAD = 9' if self.head is not None else ''})")  # fmt: skip
        return self.parts[q]

    def packed(self, head: bool = False) -> np.ndarray:
        """``(9, 16)`` float32 table, columns ``PACKED_FIELDS`` (taper heights converted to
        absolute heights; no taper = 1e9); with ``head`` and a head, ``(10, 16)``: the
        head's row last (index ``HEAD``)."""
        rows = []
        for p in self.parts + ((self.head,) if head and self.head is not None else ()):
            rows.append([p.a_front, p.a_back, p.b_left, p.b_right, p.length, p.z0,
                         p.c_front, p.c_back, p.k_front, p.k_back, p.aoi_lo, p.aoi_hi,
                         p.shoulder_z, p.shoulder_y, 0.0, 0.0])  # fmt: skip
        return np.asarray(rows, dtype=np.float32)

    def scaled(self, radius_scale: float) -> ShapeModel:
        """All half-radii times ``radius_scale`` (body-dimension estimation uses it)."""
        def grow(p: PartShape) -> PartShape:
            return replace(p, a_front=p.a_front * radius_scale, a_back=p.a_back * radius_scale,
                           b_left=p.b_left * radius_scale, b_right=p.b_right * radius_scale)  # fmt: skip

        return ShapeModel(tuple(grow(p) for p in self.parts), None if self.head is None else grow(self.head))

    def __len__(self) -> int:
        return len(self.parts)


def _profile(z: np.ndarray, length, c, k) -> np.ndarray:
    """f(z) = (1 - k z / l) * (1 if z < c else sqrt((l - z) / (l - c)))  -- eq. (3), (4)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        taper = np.where(z < c, 1.0, np.sqrt(np.clip((length - z) / (length - c), 0.0, None)))
    return np.maximum(taper * (1.0 - k * z / length), _F_FLOOR)


def signed_distance(local: np.ndarray, part: PartShape) -> tuple[np.ndarray, np.ndarray]:
    """Scaled signed distance of eq. (7) and the area-of-interest mask.

    ``local``: ``(..., 3)`` points in the part's frame (M_q(x) y, i.e. relative to the
    part's joint; the shape frame's offset ``z0`` is applied here).
    Returns ``d`` (``(...)``, in [-1, inf), 0 on the surface, < 0 inside) and ``valid``
    (``(...)`` bool: 0 <= z <= l and inside the area of interest).
    """
    local = np.asarray(local, dtype=np.float64)
    x, y, z = local[..., 0], local[..., 1] if local.shape[-1] > 1 else None, local[..., 2]
    z = z - part.z0
    front = x >= 0
    a = np.where(front, part.a_front, part.a_back)
    c = np.where(front, part.c_front, part.c_back)
    k = np.where(front, part.k_front, part.k_back)
    b = np.where(y >= 0, part.b_left, part.b_right)
    zc = np.clip(z, 0.0, part.length)
    f = _profile(zc, part.length, c, k)
    # eq. (7): d = sqrt(x^2 / (a f(z))^2 + y^2 / (b g(z))^2) - 1, with g = 1 (eq. 5)
    d = np.sqrt((x / (a * f)) ** 2 + (y / b) ** 2) - 1.0
    valid = (z >= 0.0) & (z <= part.length) & (z >= part.aoi_lo) & (z <= part.aoi_hi)
    valid &= ~((z > part.shoulder_z) & (np.abs(y) > part.shoulder_y))
    return d, valid


def part_names() -> tuple[str, ...]:
    return PARTS
