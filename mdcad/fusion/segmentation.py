"""Segmentation of the person from a depth cloud (paper V-A, "a simple segmentation").

Three stages, all in NumPy and cheap at the default downsampling:

1. **Background** (optional, :class:`BackgroundModel`): a per-pixel depth background learned
   as the median of N empty-room frames; a pixel is foreground when it is nearer than the
   background by more than ``margin + k * z^2`` (the Kinect's depth step grows with z^2:
   dz = 0.00289 z^2 measured on real frames, so ``k`` is a few such steps).
2. **Floor and working volume** (:func:`crop`): points at height z <= ``floor_height``
   above the floor (world z = 0) and, when a room box is given, points outside it go.
3. **Clusters** (:func:`euclidean_clusters`): connected components of a voxel grid whose
   cell is the cluster tolerance (26-neighbourhood). Two points closer than the tolerance
   always share or touch a cell, so a person is never split by the grid; clusters closer
   than the tolerance may merge and clusters up to ``2*sqrt(3)`` tolerances apart can.
   :func:`select_people` keeps the person-shaped clusters and picks the person: the
   largest near the previous position, or else the largest near the working-volume centre.

:func:`fit_floor_plane` estimates a floor plane (RANSAC) for clouds that are not in a
z-up world frame (e.g. a single camera's frame); :func:`floor_frame` turns it into a
gravity-aligned frame with the floor at z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BackgroundModel",
    "Cluster",
    "crop",
    "euclidean_clusters",
    "select_people",
    "describe_clusters",
    "attach_parts",
    "clusters_above",
    "fit_floor_plane",
    "floor_frame",
    "KINECT_DEPTH_STEP",
]

#: Kinect v1 depth quantisation: neighbouring depth values differ by this * z^2 (z in metres).
KINECT_DEPTH_STEP = 0.00289

#: Grids up to this many cells use a dense lookup table in euclidean_clusters (16 MB of int32).
_DENSE_LIMIT = 4_000_000

# The 13 "forward" neighbour offsets of a 3x3x3 neighbourhood (the other 13 are their negatives).
_OFFSETS = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)
                     if (a, b, c) > (0, 0, 0)], dtype=np.int64)  # fmt: skip


class BackgroundModel:
    """Per-pixel depth background of one camera, on the (possibly strided) pixel grid.

    ``shape``: ``(h, w)`` of the depth images passed to :meth:`add` and :meth:`foreground`.
    ``frames``: how many empty-room frames to learn from. ``margin`` (m) and ``k`` (1/m)
    give the tolerance ``margin + k * z^2`` at background depth z.
    """

    def __init__(self, shape: tuple[int, int], frames: int = 30, margin: float = 0.04,
                 k: float = 4 * KINECT_DEPTH_STEP):  # fmt: skip
        if frames < 1:
            raise ValueError(f"background frames must be >= 1, got {frames}")
        self.shape = tuple(shape)
        self.frames = int(frames)
        self.margin = float(margin)
        self.k = float(k)
        self._stack: list[np.ndarray] = []
        self._threshold: np.ndarray | None = None

    @property
    def ready(self) -> bool:
        return self._threshold is not None

    @property
    def learned(self) -> int:
        return self.frames if self.ready else len(self._stack)

    def add(self, depth_m: np.ndarray) -> bool:
        """Add one empty-room frame ``(h, w)`` metres (0/NaN = no reading); True once learned."""
        d = np.asarray(depth_m, dtype=np.float32)
        if d.shape != self.shape:
            raise ValueError(f"background frame has shape {d.shape}, expected {self.shape}")
        if self.ready:
            return True
        d = np.where((d > 0) & np.isfinite(d), d, np.nan)
        self._stack.append(d)
        if len(self._stack) >= self.frames:
            self._finish()
        return self.ready

    def _finish(self) -> None:
        stack = np.stack(self._stack)
        seen = np.isfinite(stack).any(0)
        bg = np.full(self.shape, np.inf, dtype=np.float32)
        if seen.any():
            bg[seen] = np.nanmedian(stack[:, seen], axis=0)
        # Foreground threshold: nearer than bg - (margin + k bg^2). Never-seen pixels: all is foreground.
        thr = np.full(self.shape, np.inf, dtype=np.float32)
        fin = np.isfinite(bg)
        thr[fin] = bg[fin] - (self.margin + self.k * bg[fin] ** 2)
        self._threshold = thr
        self.background = bg
        self._stack = []

    def foreground(self, depth_m: np.ndarray) -> np.ndarray:
        """``(h, w)`` bool: readings nearer than the background by more than the tolerance."""
        if self._threshold is None:
            raise RuntimeError("background model is not learned yet")
        return np.asarray(depth_m) < self._threshold


def crop(points: np.ndarray, floor_height: float | None = 0.04, box=None) -> np.ndarray:
    """``(n,)`` bool mask of world points above the floor and inside ``box``.

    ``points``: ``(n, 3)`` world metres, z up, floor at z = 0. ``box``: ``None`` or
    ``((xmin, ymin, zmin), (xmax, ymax, zmax))``.
    """
    keep = np.ones(len(points), dtype=bool)
    if floor_height is not None:
        keep &= points[:, 2] > floor_height
    if box is not None:
        lo, hi = np.asarray(box[0], np.float32), np.asarray(box[1], np.float32)
        keep &= np.all((points >= lo) & (points <= hi), axis=1)
    return keep


def _components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Connected-component labels ``(n,)`` (the smallest node index of each component)."""
    lab = np.arange(n)
    if len(a) == 0:
        return lab
    while True:
        la, lb = lab[a], lab[b]
        m = np.minimum(la, lb)
        new = lab.copy()
        np.minimum.at(new, la, m)
        np.minimum.at(new, lb, m)
        while True:  # pointer jumping to the roots
            nxt = new[new]
            if np.array_equal(nxt, new):
                break
            new = nxt
        if np.array_equal(new, lab):
            return lab
        lab = new


def _cell_keys(points: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(key (n,), stride (3,), dims (3,))``: each point's cell of a grid of edge ``cell`` as
    one integer (``cell index @ stride``), the cells counted from 1 with a cell of padding on
    every side, so that adding a neighbour offset (``_OFFSETS @ stride``) never wraps."""
    cells = np.floor(np.asarray(points, np.float64) / cell).astype(np.int64)
    cells -= cells.min(0) - 1  # >= 1 so neighbour offsets never wrap
    dims = cells.max(0) + 2
    stride = np.array([dims[1] * dims[2], dims[2], 1], dtype=np.int64)
    return cells @ stride, stride, dims


def euclidean_clusters(points: np.ndarray, tolerance: float, min_points: int = 1) -> tuple[np.ndarray, int]:
    """Voxel-grid Euclidean clustering of ``(n, 3)`` points (metres).

    Returns ``(labels, count)``: ``labels`` ``(n,)`` int32 in ``0..count-1`` ordered by cluster
    size (0 = largest), -1 for points of clusters with fewer than ``min_points`` points.
    """
    n = len(points)
    if n == 0:
        return np.zeros(0, np.int32), 0
    if not tolerance > 0:
        raise ValueError(f"cluster tolerance must be positive, got {tolerance!r}")
    key, stride, dims = _cell_keys(points, tolerance)
    ukey, inv = np.unique(key, return_inverse=True)
    inv = inv.reshape(-1)
    m = len(ukey)
    # Vertical runs of occupied cells (consecutive keys: z-neighbours; the padding keeps runs
    # inside one column) are connected by construction: label them first, so the graph that
    # the components are computed on has one node per run, not per cell.
    run = np.cumsum(np.r_[True, np.diff(ukey) != 1]) - 1
    runs = int(run[-1]) + 1
    total = int(np.prod(dims))
    src, dst = [], []
    offsets = [int(o) for o in _OFFSETS @ stride if o != 1]  # the z-neighbour (offset 1) is the run itself
    if total <= _DENSE_LIMIT:  # dense lookup table: one gather per neighbour offset
        table = np.full(total, -1, dtype=np.int32)
        table[ukey] = run
        for off in offsets:
            nb = table[ukey + off]
            hit = nb >= 0
            src.append(run[hit])
            dst.append(nb[hit])
    else:  # sparse: binary search in the sorted occupied cells
        for off in offsets:
            q = ukey + off
            idx = np.searchsorted(ukey, q)
            np.minimum(idx, m - 1, out=idx)
            hit = ukey[idx] == q
            src.append(run[hit])
            dst.append(run[idx[hit]])
    a, b = np.concatenate(src), np.concatenate(dst)
    keep = a != b
    comp = _components(runs, a[keep], b[keep])
    point_comp = comp[run[inv]]
    sizes_by_root = np.bincount(point_comp, minlength=runs)
    roots = np.flatnonzero(sizes_by_root)
    sizes = sizes_by_root[roots]
    order = np.argsort(-sizes, kind="stable")
    rank_of_root = np.empty(runs, dtype=np.int64)
    rank_of_root[roots[order]] = np.arange(len(order))
    labels = rank_of_root[point_comp].astype(np.int32)
    count = int(np.sum(sizes >= min_points))
    labels[labels >= count] = -1
    return labels, count


def clusters_above(points: np.ndarray, heights: np.ndarray, tolerance: float, above: float,
                   rings: int = 2) -> tuple[np.ndarray, int]:  # fmt: skip
    """:func:`euclidean_clusters` of the points at least ``above`` over the floor (``heights``
    ``(n,)``, m), the lower ones then given the label of a clustered point in a neighbouring
    cell of the same grid, ring by ring (``rings`` cells at most: the feet below the shins);
    a low point with none (floor noise, a rug) is -1. The band just above the floor crop, where
    the noise of a far floor lies, no longer joins everything that stands on it into one
    cluster. ``above`` <= 0: the points as they are."""
    n = len(points)
    if above <= 0 or n == 0:
        return euclidean_clusters(points, tolerance, 1)
    high = heights >= above
    labels = np.full(n, -1, np.int32)
    if not high.any():
        return labels, 0
    labels[high], count = euclidean_clusters(points[high], tolerance, 1)
    key, stride, _ = _cell_keys(points, tolerance)  # the same cell boundaries as the clustering's
    offsets = np.unique(np.concatenate([_OFFSETS @ stride, -(_OFFSETS @ stride)]))
    for _ in range(max(0, int(rings))):
        todo = np.flatnonzero(labels < 0)
        done = np.flatnonzero(labels >= 0)
        if len(todo) == 0:
            break
        order = np.argsort(key[done], kind="stable")
        known, known_label = key[done][order], labels[done][order]
        got = np.full(len(todo), -1, np.int32)
        for off in offsets:
            q = key[todo] + off
            idx = np.minimum(np.searchsorted(known, q), len(known) - 1)
            hit = (known[idx] == q) & (got < 0)
            got[hit] = known_label[idx[hit]]
        if not (got >= 0).any():
            break
        labels[todo] = got
    return labels, count


@dataclass
class Cluster:
    """One cluster: ``label`` (in the labels array), point count, centroid ``(3,)``,
    axis-aligned ``lo``/``hi`` ``(3,)`` corners (metres), ``person``: person-shaped."""

    label: int
    size: int
    centroid: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    person: bool
    cut: bool = False  # person-shaped because the view, not the body, ends below it (fusion)

    @property
    def height(self) -> float:
        return float(self.hi[2])

    @property
    def width(self) -> float:
        return float(max(self.hi[0] - self.lo[0], self.hi[1] - self.lo[1]))


def describe_clusters(points: np.ndarray, labels: np.ndarray, count: int, *, min_points: int = 1,
                      min_height: float = 0.9, max_height: float = 2.4, max_width: float = 2.2,
                      max_bottom: float = 0.7) -> list[Cluster]:  # fmt: skip
    """Describe clusters ``0..count-1`` (labels from :func:`euclidean_clusters`, sorted by size)
    that have at least ``min_points`` points. A cluster is ``person``-shaped (z up, floor at
    0) when its top is between ``min_height`` and ``max_height``, its lowest point is at most
    ``max_bottom`` (it reaches down towards the floor: a detached arm does not) and its
    horizontal extent is at most ``max_width``."""
    out = []
    if count == 0:
        return out
    sel = labels >= 0
    lab = labels[sel]
    p = points[sel].astype(np.float64)
    sizes = np.bincount(lab, minlength=count)
    big = int(np.sum(sizes >= min_points))  # labels are ordered by size: 0..big-1 qualify
    if big == 0:
        return out
    keep = lab < big
    lab, p, sizes = lab[keep], p[keep], sizes[:big]
    cent = np.stack([np.bincount(lab, p[:, i], minlength=big) for i in range(3)], -1) / sizes[:, None]
    lo = np.full((big, 3), np.inf)
    hi = np.full((big, 3), -np.inf)
    for i in range(3):
        np.minimum.at(lo[:, i], lab, p[:, i])
        np.maximum.at(hi[:, i], lab, p[:, i])
    width = np.maximum(hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1])
    person = (
        (hi[:, 2] >= min_height) & (hi[:, 2] <= max_height) & (lo[:, 2] <= max_bottom) & (width <= max_width)
    )
    for c in range(big):
        out.append(Cluster(c, int(sizes[c]), cent[c], lo[c], hi[c], bool(person[c])))
    return out


def attach_parts(points: np.ndarray, labels: np.ndarray, person: Cluster, clusters: list[Cluster],
                 margin: float = 0.15, max_extent: float = 1.0, others=None) -> np.ndarray:  # fmt: skip
    """``(n,)`` bool mask of the person's points plus the whole of every other cluster that has
    a point inside the person's bounding box grown by ``margin``, is not person-shaped itself
    (another person) and is at most ``max_extent`` long in every axis (a body part, not a
    wall). At coarse downsampling a head, an arm or a lower leg comes apart from the body.
    ``others``: the labels of the clusters taken for other people (default: the person-shaped
    ones)."""
    mask = labels == person.label
    lo, hi = person.lo - margin, person.hi + margin
    cand = ~mask & (labels >= 0)
    if others is None:
        others = [c.label for c in clusters if c.person]
    others = [lab for lab in others if lab != person.label]
    if others:
        cand &= ~np.isin(labels, others)
    inside = cand & np.all((points >= lo) & (points <= hi), axis=1)
    for lab in np.unique(labels[inside]):
        members = labels == lab
        p = points[members]
        if np.all(p.max(0) - p.min(0) <= max_extent):
            mask |= members
    return mask


def segment_distance(p, a, b) -> float:
    """Distance from point ``p`` to the segment from ``a`` to ``b`` (any dimension)."""
    p, a, b = (np.asarray(v, dtype=np.float64) for v in (p, a, b))
    ab = b - a
    den = float(ab @ ab)
    s = 0.0 if den == 0.0 else min(1.0, max(0.0, float((p - a) @ ab) / den))
    return float(np.linalg.norm(p - (a + s * ab)))


def select_people(clusters: list[Cluster], *, previous: np.ndarray | None = None,
                  centre: np.ndarray | None = None, search_radius: float = 1.0,
                  max_people: int = 1, hold: bool = False,
                  ahead: np.ndarray | None = None) -> list[Cluster]:  # fmt: skip
    """Pick the person(s) among described clusters (person-shaped only).

    The first is the person-shaped cluster nearest ``previous`` (the last position; horizontal
    distance) within ``search_radius``, or, with no such cluster, the largest near ``centre``
    (ties of size go to the nearer one); with ``hold`` (and ``previous``) none then: the
    person is hidden or out of the common view, and another cluster is not taken for them
    (``fusion.hold_s``). ``ahead``: where the person's motion since ``previous`` would have taken
    them (``fusion.search_motion``); the distance is then to the nearest point of the segment
    from ``previous`` to it. Up to ``max_people - 1`` further person-shaped clusters follow by size.
    """
    cand = [c for c in clusters if c.person]
    if not cand:
        return []

    def hdist(c: Cluster, p) -> float:
        return float(np.hypot(c.centroid[0] - p[0], c.centroid[1] - p[1]))

    def gate(c: Cluster) -> float:
        return hdist(c, previous) if ahead is None else segment_distance(c.centroid[:2], previous[:2], ahead[:2])

    first = None
    if previous is not None:
        near = [c for c in cand if gate(c) <= search_radius]
        if near:  # the nearest: a larger cluster close by (a shelf, a passer-by) does not take over
            first = min(near, key=lambda c: (gate(c), -c.size))
        elif hold:
            return []
    if first is None:
        ref = centre if centre is not None else np.zeros(3)
        first = max(cand, key=lambda c: (c.size, -hdist(c, ref)))
    rest = [c for c in cand if c is not first]
    return [first] + rest[: max(0, max_people - 1)]


def fit_floor_plane(points: np.ndarray, *, up_hint=(0.0, -1.0, 0.0), max_tilt_deg: float = 35.0,
                    threshold: float = 0.03, iterations: int = 300, below_margin: float = 0.1,
                    max_below: float = 0.1,
                    rng: np.random.Generator | None = None) -> tuple[np.ndarray, float]:  # fmt: skip
    """RANSAC floor plane of ``(n, 3)`` points (metres, any frame).

    Only planes whose normal is within ``max_tilt_deg`` of ``up_hint`` (the camera frame's
    up is -y) and with few points more than ``below_margin`` below them (at most
    ``max_below``, which leaves room for far-range noise) are floors; the one with the
    most inliers (distance < ``threshold``) wins and is refined by least squares on its
    inliers. Returns ``(normal (3,), offset)`` with ``normal . p + offset`` = height above
    the floor, normal pointing up. Raises ValueError when no floor is found.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    p = np.asarray(points, dtype=np.float64)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 3:
        raise ValueError("fit_floor_plane needs at least 3 finite points")
    sample = p if len(p) <= 20000 else p[rng.choice(len(p), 20000, replace=False)]
    up = np.asarray(up_hint, dtype=np.float64)
    up /= np.linalg.norm(up)
    cos_tilt = np.cos(np.radians(max_tilt_deg))
    best = (-1, None, 0.0)
    tri = rng.integers(0, len(sample), size=(iterations, 3))
    for i, j, k in tri:
        n = np.cross(sample[j] - sample[i], sample[k] - sample[i])
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n /= norm
        if n @ up < 0:
            n = -n
        if n @ up < cos_tilt:
            continue
        off = -n @ sample[i]
        h = sample @ n + off
        if np.mean(h < -below_margin) > max_below:
            continue
        inl = int(np.sum(np.abs(h) < threshold))
        if inl > best[0]:
            best = (inl, n, off)
    if best[1] is None:
        raise ValueError("no floor plane found (no candidate plane within the tilt limit with nothing below)")
    n, off = best[1], best[2]
    inl = sample[np.abs(sample @ n + off) < threshold]
    c = inl.mean(0)
    _, _, vt = np.linalg.svd(inl - c, full_matrices=False)
    n2 = vt[2] if vt[2] @ n > 0 else -vt[2]
    return n2, float(-n2 @ c)


def floor_frame(normal: np.ndarray, offset: float, forward=(0.0, 0.0, 1.0)) -> np.ndarray:
    """4x4 transform from the cloud's frame into a gravity-aligned one: z along ``normal``
    (up), the floor at z = 0, x along ``forward`` projected onto the floor."""
    z = np.asarray(normal, dtype=np.float64)
    z = z / np.linalg.norm(z)
    f = np.asarray(forward, dtype=np.float64)
    x = f - (f @ z) * z
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("forward direction is parallel to the floor normal")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z])
    T[:3, 3] = [0.0, 0.0, offset / np.linalg.norm(normal)]
    return T
