"""The static scene, learned online: where the room's things (furniture, walls, a floor that is
not quite at z = 0) stay put while the person moves.

Segmentation keeps the person's cluster and the clusters near it (``attach_parts``: a hand
held apart from the body, a limb one camera sees detached); a table, a chair or a patch of
floor that comes within that margin joins the person's cloud too, and its points then pull
the parts that pass by them (eq. 8 rewards a part for every point it explains). Those things
do not move: every voxel (``voxel`` m) of the points *outside* the person's cloud that stays
occupied for ``after_s`` seconds (with gaps of at most ``gap_s``) is static, and stays so for
``hold_s`` seconds after it was last seen outside the person (while it is part of the
person's cloud it is not seen outside it, and the cameras may not see it behind the person).
:meth:`StaticMap.lookup` marks the person's points that lie in static voxels; the tracker
scores them with the clutter term of its likelihood (``mdcad/likelihood/reference.py``).

The person's own voxels are never learned (only points outside the person's cloud are), so
someone standing still for minutes stays who they are.

Voxels are hashed into a fixed table of ``2**table_bits`` cells (a collision marks a voxel
static that is not; with the defaults' 2**20 cells and the few thousand voxels of a room seen
from two cameras such collisions are rare and cost one clutter term each).
"""

from __future__ import annotations

import numpy as np

__all__ = ["StaticMap"]

_PRIMES = np.array([73856093, 19349663, 83492791], dtype=np.int64)


class StaticMap:
    """Online per-voxel record of what stays put (see the module's doc)."""

    def __init__(self, voxel: float = 0.05, after_s: float = 1.0, gap_s: float = 0.25, hold_s: float = 30.0,
                 table_bits: int = 20, from_start_s: float | None = None):  # fmt: skip
        if voxel <= 0 or min(after_s, gap_s, hold_s) < 0 or (from_start_s is not None and from_start_s < 0):
            raise ValueError("static map: voxel must be positive and the times non-negative")
        self.voxel = float(voxel)
        self.after_s, self.gap_s, self.hold_s = float(after_s), float(gap_s), float(hold_s)
        # with from_start_s, a voxel whose run began within that of the first update is steady
        # at once: what was there from the start has not moved (a map that only began cannot
        # have seen it for after_s yet)
        self.from_start_s = from_start_s
        self.start: float | None = None
        self.size = 1 << int(table_bits)
        self.first = np.full(self.size, np.nan)  # start of the current run of sightings
        self.last = np.full(self.size, -np.inf)  # the last sighting
        self.static_until = np.full(self.size, -np.inf)

    def _voxels(self, points: np.ndarray) -> np.ndarray:
        return np.floor(np.asarray(points, dtype=np.float64)[:, :3] / self.voxel).astype(np.int64)

    def _hash(self, ijk: np.ndarray) -> np.ndarray:
        return np.bitwise_xor.reduce(ijk * _PRIMES, axis=1) & (self.size - 1)

    def _cells(self, points: np.ndarray) -> np.ndarray:
        return self._hash(self._voxels(points))

    def update(self, outside: np.ndarray, t: float) -> None:
        """Learn from the points ``(n, 3)`` outside the person's cloud, seen at time ``t`` (s)."""
        if len(outside) == 0:
            return
        if self.start is None:
            self.start = t
        c = self._cells(outside)  # repeated cells get the same values: no need to make them unique
        fresh = ~(t - self.last[c] <= self.gap_s)  # a new run (never seen, or a gap too long)
        self.first[c[fresh]] = t
        self.last[c] = t
        steady = t - self.first[c] >= self.after_s
        if self.from_start_s is not None:
            steady |= self.first[c] <= self.start + self.from_start_s
        self.static_until[c[steady]] = t + self.hold_s

    def mark(self, points: np.ndarray, t: float, grow: int = 0) -> None:
        """Mark the voxels of ``points`` ``(n, 3)`` static from ``t`` for ``hold_s`` (a cluster
        found to be scene, not the person: ``fusion.still_release``), and with ``grow`` = k the
        voxels up to k cells from them in each axis (the depth noise of a later frame puts the
        same surface's points into the neighbouring voxels)."""
        if not len(points):
            return
        ijk = np.unique(self._voxels(points), axis=0)
        r = np.arange(-int(grow), int(grow) + 1)
        offsets = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
        self.static_until[self._hash((ijk[:, None, :] + offsets[None]).reshape(-1, 3))] = t + self.hold_s

    def lookup(self, points: np.ndarray, t: float) -> np.ndarray:
        """``(n,)`` bool: which of the person's points ``(n, 3)`` lie in a static voxel at ``t``."""
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        return self.static_until[self._cells(points)] >= t

    def reset(self) -> None:
        self.start = None
        self.first[:] = np.nan
        self.last[:] = -np.inf
        self.static_until[:] = -np.inf

    @property
    def static_cells(self) -> int:
        """How many cells are static at the time of the last update (for reports and tests)."""
        return int(np.count_nonzero(np.isfinite(self.static_until)))
