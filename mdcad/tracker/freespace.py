"""Free space: where a camera sees through, the body is not (``tracker.free_space``).

Eq. (8) scores a pose only by the points it explains; a part that explains none costs nothing
wherever it is. So a limb that has lost its points (a leg whose shin the other shank explains, an
arm beside a coat) may hang anywhere: raised in front of the body, folded into a skirt's front,
held out where the room behind is in plain view. Each camera's depth image says more than its
points: along every ray, nothing lies nearer the camera than the surface it measured. A part's
axis seen by a camera at depth ``z`` where that camera measured ``d > z + margin`` (the wall, the
floor, the room behind) is in free space; the part cannot be there.

For each pose the axes of the scored parts are sampled at ``fractions`` of the bone between
its joints and projected into every camera of the group (pinhole, the fusion's own
rays: the same intrinsics that made the points). A sample costs ``points`` unexplained points
(``points * alpha^2 / (2 sigma^2)`` nats, eq. 8's value at the threshold) for each camera that
sees through it. The depth images are the fusion's strided ones, eroded (the nearest reading in
a ``(2 erode + 1)^2`` window) so that a part near the edge of a limb's silhouette is not
charged; a pixel without a reading (0: none, too far, the sensor's shadow) says nothing, and
neither does a sample outside the image or behind the camera. Nothing is charged inside a
garment, behind the body or outside every view: the term can only say where the body is not.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["FreeSpace", "limb_samples"]


def _erode(depth: np.ndarray, k: int) -> np.ndarray:
    """The nearest valid reading in a ``(2k + 1)^2`` window; 0 where the window holds a pixel
    without one (a shadow's edge says nothing either)."""
    d = np.nan_to_num(np.asarray(depth, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    d[d < 0] = 0.0
    if k <= 0:
        return d
    kernel = np.ones((2 * k + 1, 2 * k + 1), np.uint8)
    big = np.where(d > 0, d, np.float32(np.inf))
    out = cv2.erode(big, kernel, borderType=cv2.BORDER_REPLICATE)  # the window's minimum
    hole = cv2.dilate((d <= 0).astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    out[(hole > 0) | ~np.isfinite(out)] = 0.0
    return out


class FreeSpace:
    """The cameras of one group as free-space evidence. ``views``:
    :class:`~mdcad.fusion.cloud.DepthView` (``cloud.extra["views"]``);
    ``margin``: how much further (m) a camera must see than a sample for it to be free;
    ``erode``: the window's half-width (strided pixels)."""

    def __init__(self, views, margin: float, erode: int):
        self.margin = float(margin)
        self.views = []
        for v in views:
            D = _erode(v.depth, erode)
            if D.size and np.any(D > 0):
                self.views.append((D, np.asarray(v.R, np.float64), np.asarray(v.t, np.float64),
                                   float(v.fx), float(v.fy), float(v.cx), float(v.cy)))  # fmt: skip

    def __bool__(self) -> bool:
        return bool(self.views)

    def count(self, X: np.ndarray) -> np.ndarray:
        """``(...)`` how many cameras see through each of the world points ``X`` ``(..., 3)``."""
        X = np.asarray(X, dtype=np.float64)
        out = np.zeros(X.shape[:-1], np.int32)
        for D, R, t, fx, fy, cx, cy in self.views:
            h, w = D.shape
            Xc = X @ R.T + t
            z = Xc[..., 2]
            ok = z > 0.1
            zs = np.where(ok, z, 1.0)
            u = np.rint(fx * Xc[..., 0] / zs + cx)
            v = np.rint(fy * Xc[..., 1] / zs + cy)
            ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
            ui = np.where(ok, u, 0).astype(np.intp)
            vi = np.where(ok, v, 0).astype(np.intp)
            d = D[vi, ui]
            out += ok & (d > z + self.margin)
        return out


def limb_samples(T: np.ndarray, lengths, fractions) -> np.ndarray:
    """``(m, k * len(fractions), 3)`` points on the axes of a limb's first ``k`` parts:
    ``T`` ``(m, k, 4, 4)`` part -> world (the axis is the part's z from its joint),
    ``lengths`` the parts' bone lengths."""
    f = np.asarray(fractions, dtype=np.float64)
    out = []
    for j, L in enumerate(lengths):
        o = T[:, j, :3, 3]
        a = T[:, j, :3, 2]
        out.append(o[:, None, :] + (f * L)[None, :, None] * a[:, None, :])
    return np.concatenate(out, axis=1)
