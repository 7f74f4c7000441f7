"""The joint point cloud handed from fusion to the tracker."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["DepthView", "PointCloud"]


@dataclass
class DepthView:
    """One camera's strided depth of a group (``cloud.extra["views"]``, the tracker's free
    space, :mod:`mdcad.tracker.freespace`): ``depth`` ``(h, w)`` metres (0 or NaN: no reading);
    ``R``, ``t``: world -> camera (``X_c = R X + t``); ``fx, fy, cx, cy`` in the strided
    image's pixels (pixel (i, j) of it is (stride j, stride i) of the full image)."""

    depth: np.ndarray
    R: np.ndarray
    t: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float


@dataclass
class PointCloud:
    """One fused, downsampled, segmented cloud of the person in the world frame.

    ``points``: ``(n, 3)`` float32 world metres. ``camera_ids``: ``(n,)`` uint8 index of the
    camera each point came from (into ``cameras``). ``t``: capture time of the group
    (seconds, common clock). ``seq``: group counter. ``cameras``: names of the cameras
    that contributed, in id order; ``missing``: cameras of the rig absent from this group.
    ``static``: ``(n,)`` bool, the points that lie where the static scene is (furniture, walls,
    the floor; :class:`~mdcad.fusion.static.StaticMap`), or None when fusion did not learn it.
    """

    points: np.ndarray
    camera_ids: np.ndarray
    t: float
    seq: int = 0
    cameras: tuple[str, ...] = ()
    missing: tuple[str, ...] = ()
    host_ts: float = 0.0
    extra: dict = field(default_factory=dict)
    static: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, cameras: list[int]) -> PointCloud:
        keep = np.isin(self.camera_ids, cameras)
        return PointCloud(self.points[keep], self.camera_ids[keep], self.t, self.seq, self.cameras,
                          self.missing, self.host_ts, dict(self.extra),
                          None if self.static is None else self.static[keep])  # fmt: skip
