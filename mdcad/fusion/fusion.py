"""Fusion of one frame group into the person's point cloud in the world frame (paper V-A).

The paper "down-sample[s] the depth images by a factor of 16 and then appl[ies] a simple
segmentation to obtain the human point cloud. The segmented depth images were then
converted to point cloud and transformed into the global coordinate system". Per group:

1. per camera: validate the depth image (a wrong shape or an image without a single valid
   reading is skipped and counted; 0, NaN, inf and readings outside
   ``[min_depth, max_depth]`` are invalid pixels);
2. downsample: ``method="stride"`` keeps every ``sqrt(factor)``-th pixel in both
   directions (factor 16 = stride 4, the default); ``method="voxel"`` back-projects every
   ``voxel_stride``-th pixel and keeps one point (the centroid) per world voxel of
   ``voxel_size`` per camera;
3. background (if learned); the working volume the rig sees (a pixel stays when its depth
   lies inside the view of ``min_views`` cameras: a per-pixel depth interval per camera
   pair, precomputed); back-projection with precomputed world-rotated rays
   ``p_world = R (z * ray) + t``; the floor, ceiling and optional room-box crop;
4. Euclidean clustering of the joint cloud and the choice of the person
   (:mod:`mdcad.fusion.segmentation`); each point keeps the id of its camera.

``docs/fusion.md`` has the measured cost and the accuracy of the downsampling choices.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mdcad.errors import ConfigError
from mdcad.fusion.cloud import DepthView, PointCloud
from mdcad.fusion.segmentation import (
    KINECT_DEPTH_STEP,
    BackgroundModel,
    attach_parts,
    clusters_above,
    crop,
    describe_clusters,
    euclidean_clusters,
    fit_floor_plane,
    segment_distance,
    select_people,
)
from mdcad.fusion.static import StaticMap
from mdcad.geometry import Camera

__all__ = ["FusionConfig", "Fusion", "intrinsics_from_zpd", "camera_from_zpd", "view_interval"]

log = logging.getLogger("mdcad.fusion")

#: ``fusion.still_release``: a cluster that moved (more than ``still_max``) in at most this
#: share of the groups since it was taken is still (the groups are counted once the map has had
#: ``still_after_s`` + ``still_settle_s`` to settle).
STILL_MOVED_SHARE = 0.2


@dataclass
class _Watched:
    """The cluster sent first, watched by ``fusion.still_release``: when it was taken, where it
    was last, the groups counted and those it moved in."""

    since: float
    centroid: np.ndarray
    groups: int = 0
    moved: int = 0


def intrinsics_from_zpd(zpd_mm: float, zpps_mm: float, width: int, height: int) -> dict[str, float]:
    """Pinhole intrinsics from a PrimeSense device's ZPD / ZPPS properties.

    ``zpd_mm``: zero-plane distance (mm); ``zpps_mm``: zero-plane pixel size (mm) at SXGA
    (1280 x 1024). At VGA the focal length is ``f = ZPD / (2 ZPPS)`` px (120 / (2 * 0.1042) =
    575.8 px on a Kinect v1) and it scales with the width: ``f = ZPD / (2 ZPPS) * width / 640``.
    The principal point is the image centre. Returns ``{fx, fy, cx, cy}`` in pixels.
    """
    vals = {"zpd_mm": zpd_mm, "zpps_mm": zpps_mm, "width": width, "height": height}
    for k, v in vals.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"intrinsics_from_zpd: {k} must be a positive finite number, got {v!r}")
    f = zpd_mm / (2.0 * zpps_mm) * (width / 640.0)
    return {"fx": f, "fy": f, "cx": (width - 1) / 2.0, "cy": (height - 1) / 2.0}


def camera_from_zpd(name: str, zpd_mm: float, zpps_mm: float, width: int, height: int,
                    T_world_camera=None, depth_scale: float = 0.001) -> Camera:  # fmt: skip
    """A :class:`Camera` whose intrinsics come from the device's ZPD / ZPPS (see above)."""
    k = intrinsics_from_zpd(zpd_mm, zpps_mm, width, height)
    T = np.eye(4) if T_world_camera is None else T_world_camera
    return Camera(name, int(width), int(height), depth_scale=depth_scale, T_world_camera=T, **k)


def view_interval(origin: np.ndarray, rays: np.ndarray, other: Camera, min_depth: float, max_depth: float,
                  margin: float = 0.05) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Depth interval along each ray that lies inside ``other``'s view frustum.

    ``origin`` ``(3,)`` and ``rays`` ``(..., 3)`` (world direction per metre of depth) describe
    the points ``origin + z * rays``. The frustum is the image widened by ``margin`` of its
    size on every side, between ``min_depth`` and ``max_depth`` of ``other``. Being convex, it
    meets each ray in one interval: returns ``(lo, hi)`` ``(...)`` float32 depths (lo > hi when empty).
    """
    R = other.T_world_camera[:3, :3]
    a = R.T @ (np.asarray(origin, np.float64) - other.T_world_camera[:3, 3])  # (3,)
    b = np.asarray(rays, np.float64) @ R  # (..., 3): R^T ray
    mu, mv = margin * other.width, margin * other.height
    kx0, kx1 = (-mu - other.cx) / other.fx, (other.width - 1 + mu - other.cx) / other.fx
    ky0, ky1 = (-mv - other.cy) / other.fy, (other.height - 1 + mv - other.cy) / other.fy
    # Each side is alpha + beta z >= 0, linear in the depth z along the ray.
    sides = [
        (a[2] - min_depth, b[..., 2]), (max_depth - a[2], -b[..., 2]),
        (a[0] - kx0 * a[2], b[..., 0] - kx0 * b[..., 2]), (kx1 * a[2] - a[0], kx1 * b[..., 2] - b[..., 0]),
        (a[1] - ky0 * a[2], b[..., 1] - ky0 * b[..., 2]), (ky1 * a[2] - a[1], ky1 * b[..., 2] - b[..., 1]),
    ]  # fmt: skip
    lo = np.full(b.shape[:-1], -np.inf)
    hi = np.full(b.shape[:-1], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for alpha, beta in sides:
            bound = -alpha / beta
            lo = np.where(beta > 0, np.maximum(lo, bound), lo)
            hi = np.where(beta < 0, np.minimum(hi, bound), hi)
            if np.ndim(alpha) == 0:
                never = (beta == 0) & (alpha < 0)
                lo = np.where(never, np.inf, lo)
    return lo.astype(np.float32), hi.astype(np.float32)


@dataclass
class FusionConfig:
    """Fusion and segmentation settings (the daemon config's ``fusion:`` section).

    Lengths in metres. ``room_box``: ``None`` or ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``
    in world coordinates (the working volume). Independent of the room, the rig itself gives
    one: the space that ``min_views`` cameras see (default: all of them; the cameras look
    inward at the person, and the walls behind a camera and beside the rig are outside the
    others' view), cut at
    ``ceiling``; see :func:`view_interval`. ``background_frames`` > 0 learns a
    per-pixel background from that many empty-room frames (see :meth:`Fusion.learn_background`).
    """

    method: Literal["stride", "voxel"] = "stride"
    factor: int = 16  # stride: pixels per kept pixel (a square: 16 -> stride 4 in u and v)
    voxel_size: float = 0.04  # voxel: world cell edge
    voxel_stride: int = 2  # voxel: pixel stride before the voxel grid
    min_depth: float = 0.4
    max_depth: float = 8.0
    floor_height: float | None = 0.04  # drop points at z <= this (None: keep the floor)
    room_box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    min_views: int = 0  # keep points inside the view of >= this many cameras (0: all; 1: no view test)
    view_margin: float = 0.05  # the views are widened by this fraction of the image on each side
    ceiling: float | None = 2.5  # drop points above this height (None: no limit); walls end here
    background_frames: int = 0
    background_margin: float = 0.04  # background tolerance = margin + k z^2
    background_k: float = 4 * KINECT_DEPTH_STEP
    segment: bool = True  # False: no clustering, every cropped point is kept
    cluster_tolerance: float = 0.05  # voxel-grid cell of the Euclidean clustering
    min_cluster_points: int = 30
    # cluster the points at least this high over the floor, then give the lower ones (the feet)
    # the label of a neighbouring clustered cell: the noise of a far floor just above the crop
    # no longer joins a person to everything else that stands on it (0 = cluster all points)
    cluster_above: float = 0.10
    max_people: int = 1  # clusters reported in extra["people"]; the cloud is the first
    search_radius: float = 0.5  # keep following a cluster within this of the last position (the search segment)
    # with none within search_radius, take no other cluster for the person this long after the
    # last group that had them (hidden, or out of the common view: the rescue follows them); 0 = off
    hold_s: float = 2.0
    # the search follows the person's motion: a cluster within search_radius of the segment from
    # the last position to where the person's speed (at most search_max_speed) has taken them since
    search_motion: bool = True
    search_max_speed: float = 4.0  # m/s
    # other person-shaped clusters sent with the cloud (extra["candidates"]) for the tracker to
    # compare at (re-)initialisation and to follow (0 = off: the cloud alone)
    candidates: int = 2
    person_min_height: float = 0.9  # a person cluster's top is this high above the floor...
    person_max_height: float = 2.4  # ...and no higher
    person_max_width: float = 2.2  # horizontal extent at most (arms spread)
    person_max_bottom: float = 0.7  # its lowest point at most this high (reaches towards the floor)
    person_cut_view: bool = True  # ...unless the view ends there: image edge or a nearer object below it
    person_cut_min_extent: float = 0.30  # such a cut-off person is at least this tall (m)
    attach_margin: float = 0.30  # non-person clusters within the person's box grown by this join it
    view_rescue: float = 0.30  # points outside a view within this of the person's box, joined to it, stay
    view_follow_s: float = 0.5  # the rescue follows the person out of the common view: this long after a
    #                             cloud, the readings outside within its box (grown by view_rescue) stay
    # ...and with no person left in the common view, the cluster there nearest the last cloud's
    # centre is the person (False: the largest, which took a shelf the person walked past)
    follow_nearest: bool = True
    floor_fit: bool = True  # fit the floor plane to the cloud and crop floor_height above it, not above z = 0
    floor_fit_every: int = 15  # groups between two fits (the first group is fitted)
    floor_fit_band: float = 0.12  # the fit uses the points within this of the current floor plane
    floor_fit_max_tilt_deg: float = 5.0  # a fitted floor tilts at most this much from the world's z = 0
    floor_fit_max_shift: float = 0.10  # ...and lies at most this far from z = 0 under the rig's centre
    static_map: bool = True  # learn the static scene outside the person's cloud and mark its points in it
    static_voxel: float = 0.05  # the static map's voxel edge
    static_after_s: float = 1.0  # a voxel occupied outside the person this long is static...
    static_hold_s: float = 30.0  # ...and stays static this long after it was last seen outside the person
    # a person-shaped cluster with this fraction of static points is not a person (1 = off)
    static_person_max: float = 0.8
    # a person moves, a shelf does not: the cluster sent first that has not moved since it was
    # taken (its moving share, the points in voxels not steadily occupied for still_after_s,
    # at most still_max over still_window_s) is let go for a person-shaped cluster that moves
    # (a moving share of at least moving_min) and becomes static scene (False: off)
    still_release: bool = True
    still_window_s: float = 0.3
    still_max: float = 0.06
    moving_min: float = 0.5
    still_gap_s: float = 1.0  # a voxel unseen this long (a passer-by hid it) is new when seen again
    still_after_s: float = 0.5  # a voxel occupied this long (with gaps of at most still_gap_s) is settled
    still_settle_s: float = 0.2  # the groups are watched once the map has had still_after_s + this to settle
    still_grow: int = 1  # a cluster let go marks its voxels static and those this many voxels round them
    # a person moves: the cluster sent first is confirmed once it has moved (a moving share above
    # still_max) in this many groups since it was first seen; until then, while something else
    # moves (at least confirm_motion_px strided readings of the cameras, away from it, changed by
    # more than the background tolerance within confirm_motion_s), the group carries
    # extra["unconfirmed"] and the tracker reports its pose lost (reason "still"); a scene in
    # which nothing else moves (a frame shown again and again) is never held back (0 = off)
    confirm_moves: int = 2
    confirm_motion_px: int = 50
    confirm_motion_s: float = 0.5
    # the still watch's voxels occupied since its first this long count as settled at once (what
    # was there from the start has not moved), so a cluster's moving share reads from then on
    still_from_start_s: float = 0.1

    @property
    def stride(self) -> int:
        """Pixel stride applied to the depth image."""
        if self.method == "voxel":
            return int(self.voxel_stride)
        return int(round(math.sqrt(self.factor)))

    def __post_init__(self):
        """Check every field; a bad one raises ``ValueError("fusion.<key>: <problem>")``."""

        def bad(key, problem):
            raise ValueError(f"fusion.{key}: {problem}")

        if self.method not in ("stride", "voxel"):
            bad("method", f"must be 'stride' or 'voxel', got {self.method!r}")
        for key in ("factor", "voxel_stride", "background_frames", "min_cluster_points", "max_people",
                    "min_views", "floor_fit_every", "candidates", "still_grow", "confirm_moves",
                    "confirm_motion_px"):  # fmt: skip
            v = getattr(self, key)
            low = 0 if key in ("background_frames", "min_views", "candidates", "still_grow", "confirm_moves",
                               "confirm_motion_px") else 1
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                bad(key, f"must be an integer >= {low}, got {v!r}")
        if math.isqrt(self.factor) ** 2 != self.factor:
            bad("factor", f"must be a perfect square (1, 4, 9, 16, 25, ...), got {self.factor!r}")
        for key in ("voxel_size", "cluster_tolerance", "max_depth", "search_radius", "person_max_height",
                    "person_max_width", "background_margin", "background_k", "min_depth",
                    "person_min_height", "view_margin", "person_max_bottom", "attach_margin",
                    "view_rescue", "view_follow_s", "person_cut_min_extent", "static_voxel", "static_after_s",
                    "static_hold_s",
                    "floor_fit_band", "floor_fit_max_tilt_deg", "floor_fit_max_shift",
                    "static_person_max", "still_window_s", "still_max", "moving_min", "still_gap_s",
                    "still_after_s", "still_settle_s", "cluster_above", "hold_s", "search_max_speed",
                    "confirm_motion_s", "still_from_start_s"):  # fmt: skip
            v = getattr(self, key)
            positive = key not in (
                "min_depth",
                "person_min_height",
                "background_margin",
                "background_k",
                "view_margin",
                "attach_margin",
                "view_rescue",
                "view_follow_s",
                "person_cut_min_extent",
                "static_after_s",
                "static_hold_s",
                "floor_fit_max_shift",
                "static_person_max",
                "still_window_s",
                "still_max",
                "still_gap_s",
                "still_settle_s",
                "cluster_above",
                "hold_s",
                "still_from_start_s",
            )
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 \
                    or (positive and v == 0):  # fmt: skip
                bad(key, f"must be a {'positive' if positive else 'non-negative'} number, got {v!r}")
        for key in ("person_cut_view", "still_release", "search_motion", "follow_nearest"):
            if not isinstance(getattr(self, key), bool):
                bad(key, f"must be true or false, got {getattr(self, key)!r}")
        for key in ("still_max", "moving_min"):
            if getattr(self, key) > 1.0:
                bad(key, f"must be a share in [0, 1], got {getattr(self, key)!r}")
        if self.static_person_max > 1.0:
            bad("static_person_max", f"must be at most 1 (1 = off), got {self.static_person_max!r}")
        if self.min_depth >= self.max_depth:
            bad("min_depth", f"must be below max_depth {self.max_depth}, got {self.min_depth!r}")
        for key in ("floor_height", "ceiling"):
            v = getattr(self, key)
            if v is not None and (
                isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
            ):
                bad(key, f"must be a number or null, got {v!r}")
        if self.room_box is not None:
            try:
                box = np.asarray(self.room_box, dtype=np.float64)
            except (TypeError, ValueError):
                box = np.zeros(0)
            if box.shape != (2, 3) or not np.all(np.isfinite(box)) or np.any(box[0] >= box[1]):
                bad("room_box", f"must be [[xmin, ymin, zmin], [xmax, ymax, zmax]] with min < max, "
                                f"got {self.room_box!r}")  # fmt: skip
            self.room_box = (tuple(float(v) for v in box[0]), tuple(float(v) for v in box[1]))

    @classmethod
    def from_dict(cls, doc: Mapping, path: str = "<config>", section: str = "fusion") -> FusionConfig:
        """Build from a config mapping; unknown keys and bad values raise :class:`ConfigError`."""
        if not isinstance(doc, Mapping):
            raise ConfigError(path, section, f"expected a mapping, got {type(doc).__name__}")
        known = cls.__dataclass_fields__
        for k in doc:
            if k not in known:
                raise ConfigError(path, f"{section}.{k}", f"unknown field (known: {', '.join(known)})")
        try:
            return cls(**dict(doc))
        except ValueError as exc:
            key, _, problem = str(exc).partition(": ")
            raise ConfigError(path, key.replace("fusion", section, 1), problem) from exc


@dataclass
class _CamTable:
    camera: Camera
    rays_world: np.ndarray  # (h_s, w_s, 3) float32: R @ ray, ray = ((u-cx)/fx, (v-cy)/fy, 1)
    origin: np.ndarray  # (3,) float32 camera centre in the world
    pixels: np.ndarray  # (h_s, w_s, 2) int32 full-resolution (u, v) of the grid
    background: BackgroundModel | None = None
    frames: int = 0
    views: list = field(default_factory=list)  # [(lo, hi) (h_s, w_s)] per other camera
    skipped: int = 0
    skip_run: int = 0  # garbage frames in a row (0 after a good one)
    last_skip: str = ""
    points: int = 0  # points contributed to the last cloud
    recent: list = field(default_factory=list)  # the last strided depths (confirm_moves)


class Fusion:
    """Fuse frame groups of one rig into the person's world point cloud.

    ``cameras``: the rig (:class:`Camera`, intrinsics and ``T_world_camera``). Per-camera ray
    tables for the configured stride are precomputed here, so the per-frame cost is a mask,
    a gather, a multiply-add and the clustering.
    """

    def __init__(self, cameras: Sequence[Camera], config: FusionConfig | None = None):
        if not cameras:
            raise ValueError("Fusion needs at least one camera")
        self.config = config or FusionConfig()
        self._tables: dict[str, _CamTable] = {}
        self._box = None
        if self.config.room_box is not None:
            self._box = np.asarray(self.config.room_box, dtype=np.float32)
        for cam in cameras:
            self.set_camera(cam)
        self.previous: np.ndarray | None = None  # (3,) last person centroid
        # the last cloud's (lo, hi, t, centroid)
        self._last_box: tuple[np.ndarray, np.ndarray, float, np.ndarray] | None = None
        self._follow: np.ndarray | None = None  # set by follow(): the cluster the tracker took instead
        self._had_t: float | None = None  # the last group with a person sent first (hold_s)
        self._forget = False  # reset() during a hold: forget the position once it has run out
        self._velocity = np.zeros(2)  # the person's horizontal velocity (search_motion)
        self._seen_t: float | None = None  # when ``previous`` was last set from the person's points
        self.held = 0  # groups in which hold_s kept another cluster from being taken
        self.groups = 0
        cfg = self.config
        # the floor plane: height above it = floor_n . p + floor_d (world z = 0 until fitted)
        self.floor_n = np.array([0.0, 0.0, 1.0])
        self.floor_d = 0.0
        self.floor_fits = 0
        self._floor_low: list[np.ndarray] = []
        self._collect_floor = False
        self.static = StaticMap(cfg.static_voxel, cfg.static_after_s, hold_s=cfg.static_hold_s) \
            if cfg.static_map and cfg.segment else None  # fmt: skip
        # the person-shaped clusters' voxels, person or not: which of them stay put (still_release)
        self.still = StaticMap(cfg.static_voxel, cfg.still_after_s, gap_s=cfg.still_gap_s, hold_s=0.0,
                               from_start_s=cfg.still_from_start_s if cfg.confirm_moves else None) \
            if cfg.still_release and self.static is not None else None  # fmt: skip
        self._watched: _Watched | None = None
        self._moved_t: float | None = None  # the last group in which something else moved (confirm_moves)
        self._moves: list = []  # [centroid (2,), groups moved, last seen] per person-shaped cluster
        self._first_moves = 0  # ...of the cluster sent first in the last group
        self._changed: np.ndarray | None = None  # this group's changed readings (confirm_moves)
        self.unconfirmed = 0  # groups sent with extra["unconfirmed"]
        self._still_start: float | None = None
        self.released = 0  # clusters let go as still (still_release)
        self._depths: dict[str, np.ndarray] = {}  # this group's strided depth per camera read here

    @property
    def needed_views(self) -> int:
        """How many cameras must see a point for it to stay (1 = no view test)."""
        n = len(self._tables)
        return n if self.config.min_views == 0 else max(1, min(self.config.min_views, n))

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(self._tables)

    def set_camera(self, cam: Camera) -> None:
        """Add a camera or replace its intrinsics/extrinsics (e.g. from ZPD/ZPPS once live).
        Replacing a camera restarts its background model (the pixel grid may change)."""
        s = self.config.stride
        u = np.arange(0, cam.width, s)
        v = np.arange(0, cam.height, s)
        uu, vv = np.meshgrid(u, v)
        rays = np.stack([(uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy, np.ones(uu.shape)], -1)
        R = cam.T_world_camera[:3, :3]
        old = self._tables.get(cam.name)
        bg = None
        if self.config.background_frames > 0:
            bg = BackgroundModel(uu.shape, self.config.background_frames, self.config.background_margin,
                                 self.config.background_k)  # fmt: skip
        self._tables[cam.name] = _CamTable(
            cam, (rays @ R.T).astype(np.float32), cam.T_world_camera[:3, 3].astype(np.float32),
            np.stack([uu, vv], -1).astype(np.int32), bg,
            old.frames if old else 0, old.skipped if old else 0,
        )  # fmt: skip
        self._prepare_views()

    def _prepare_views(self) -> None:
        """Per camera pair, the depth interval of each strided ray inside the other's view."""
        cfg = self.config
        tabs = list(self._tables.values())
        if self._box is not None:
            self._centre = self._box.mean(0).astype(np.float64)
        elif len(tabs) >= 2:
            self._centre = np.mean([t.camera.position for t in tabs], axis=0)
        else:  # one camera: 2.5 m in front of it
            self._centre = tabs[0].camera.position + 2.5 * tabs[0].camera.T_world_camera[:3, 2]
        for name, tab in self._tables.items():
            tab.views = []
            if self.needed_views < 2:
                continue
            for other_name, other in self._tables.items():
                if other_name != name:
                    tab.views.append(view_interval(tab.origin, tab.rays_world, other.camera, cfg.min_depth,
                                                   cfg.max_depth, cfg.view_margin))  # fmt: skip

    # ----------------------------------------------------------------- background
    @property
    def background_ready(self) -> bool:
        """True when no background is configured or every camera's model is learned."""
        return all(t.background is None or t.background.ready for t in self._tables.values())

    def learn_background(self, camera: str, depth) -> bool:
        """Feed one empty-room depth frame (metres) of ``camera``; True once that camera's model is
        learned. A garbage frame (wrong shape) is ignored and returns False."""
        tab = self._tables[camera]
        if tab.background is None:
            return True
        d = self._valid_depth(tab, depth)
        if d is None:
            return False
        return tab.background.add(d)

    # ----------------------------------------------------------------- per frame
    def _valid_depth(self, tab: _CamTable, depth) -> np.ndarray | None:
        """The strided depth (metres) of a frame, or None (counted) when it is garbage."""
        cam = tab.camera
        if isinstance(depth, np.ndarray) and depth.shape == (cam.height, cam.width):
            if depth.dtype.kind in "ui":
                return depth[:: self.config.stride, :: self.config.stride] * np.float32(cam.depth_scale)
            if depth.dtype.kind == "f":
                return depth[:: self.config.stride, :: self.config.stride]
            reason = f"depth dtype {depth.dtype} is not numeric"
        elif isinstance(depth, np.ndarray):
            reason = f"depth shape {depth.shape} != {(cam.height, cam.width)} of rig.yaml"
        else:
            reason = f"depth is {type(depth).__name__}, not an array"
        self._skip(tab, reason)
        return None

    def _skip(self, tab: _CamTable, reason: str) -> None:
        tab.skipped += 1
        tab.skip_run += 1
        if reason != tab.last_skip:
            log.warning("camera %s: frame skipped: %s", tab.camera.name, reason)
        tab.last_skip = reason

    def camera_points(self, camera: str, depth,
                      outside: list | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """World points of one camera's frame after the validity, background and crop stages.

        Returns ``(points (n, 3) float32 world m, pixels (n, 2) int32 full-resolution (u, v))``,
        or ``None`` when the frame is garbage (skipped and counted). ``outside``: a list to
        which ``(table, strided depth, mask)`` of the readings that only the working-volume test
        removed (outside another camera's view) is appended (see :meth:`_rescue`).
        """
        cfg = self.config
        tab = self._tables[camera]
        tab.frames += 1
        d = self._valid_depth(tab, depth)
        if d is None:
            return None
        self._depths[camera] = d  # the group's free-space view (cloud.extra["views"])
        valid = (d > cfg.min_depth) & (d < cfg.max_depth)  # 0, NaN, inf and out of range all fail
        if not valid.any():
            self._skip(tab, "no valid depth reading (all zero, NaN or out of range)")
            return None
        if tab.background is not None and tab.background.ready:
            valid &= tab.background.foreground(d)
        if tab.views:  # the working volume the rig sees: inside >= needed_views cameras' views
            seen = np.ones(d.shape, np.uint8)
            for lo, hi in tab.views:
                seen += (d >= lo) & (d <= hi)
            inside = seen >= self.needed_views
            if outside is not None:  # kept for a rescue near the person (world points made then)
                outside.append((tab, d, valid & ~inside))
            valid &= inside
        tab.skip_run = 0
        return self._world(tab, d, valid)

    def _world(self, tab: _CamTable, d: np.ndarray, mask: np.ndarray,
               win: tuple[slice, slice] = (slice(None), slice(None))) -> tuple[np.ndarray, np.ndarray]:
        """World points and pixels of the strided depth ``d`` under ``mask`` that pass the
        crops; with ``win``, of that window of the image (``d`` and ``mask`` are the window's)."""
        cfg = self.config
        z = d[mask].astype(np.float32)
        pts = tab.rays_world[win][mask] * z[:, None] + tab.origin
        pix = tab.pixels[win][mask]
        if cfg.floor_fit and cfg.floor_height is not None:
            h = pts @ self.floor_n.astype(np.float32) + np.float32(self.floor_d)  # height above the floor
            if self._collect_floor:
                self._floor_low.append(pts[np.abs(h) < cfg.floor_fit_band][::4])
            keep = crop(pts, None, self._box) & (h > cfg.floor_height)
        else:
            keep = crop(pts, cfg.floor_height, self._box)
        if cfg.ceiling is not None:
            keep &= pts[:, 2] <= cfg.ceiling
        return pts[keep], pix[keep]

    def fuse(self, frames: Mapping[str, object], t: float = 0.0, seq: int = 0, host_ts: float = 0.0,
             missing: Sequence[str] = (), return_pixels: bool = False) -> PointCloud:  # fmt: skip
        """Fuse ``frames`` camera -> :class:`~mdcad.sensors.base.Frame` (or a depth array in
        metres) into a :class:`PointCloud`.

        ``cloud.cameras`` lists the cameras that contributed points' ids (``camera_ids``
        index into it); ``cloud.missing`` the rig cameras absent or skipped. ``cloud.extra``:
        ``skipped`` {camera: reason}, ``people`` [{centroid, size, lo, hi}], ``person``
        centroid or None, ``cropped`` points before clustering, ``learning_background``
        cameras whose frame went into their background model instead (with
        ``background_frames`` > 0 the first that many frames of each camera are taken as the
        empty room, unless :meth:`learn_background` was fed before), ``ms`` time spent; with
        ``return_pixels`` (stride method) also ``pixels`` ``(n, 2)`` full-resolution (u, v).

        A frame with ``points`` (a sensor node's cloud: :meth:`camera_points` done on the node,
        ``mdcad.distributed``) joins the clustering as it is (its pixels are zero, and it has no
        readings outside the working volume for the rescue); one with ``skip`` counts as skipped.
        """
        t0 = time.perf_counter()
        cfg = self.config
        unknown = [c for c in frames if c not in self._tables]
        if unknown:
            raise KeyError(f"frames of cameras not in the rig: {unknown} (rig: {list(self._tables)})")
        names, parts, pixs, ids, skipped, learning = [], [], [], [], {}, []
        self._depths = {}
        strided: list[np.ndarray] = []  # per contributing camera: its strided depth (the cut-view test)
        self._collect_floor = cfg.floor_fit and self.groups % cfg.floor_fit_every == 0
        self._floor_low = []
        rescue = cfg.segment and cfg.view_rescue > 0
        outside: list = []  # (camera index, table, strided depth, mask) for the rescue
        for cam in self._tables:
            if cam not in frames:
                continue
            f = frames[cam]
            remote, note = getattr(f, "points", None), getattr(f, "skip", "")
            if note or remote is not None:  # a sensor node ran camera_points already (or skipped it)
                tab = self._tables[cam]
                tab.frames += 1
                if note:
                    self._skip(tab, note)
                    skipped[cam] = note
                    continue
                tab.skip_run = 0
                pts, pix = remote, np.zeros((len(remote), 2), np.int32)
                if cfg.method == "voxel":
                    pts = _voxel_centroids(pts, cfg.voxel_size)
                    pix = np.zeros((len(pts), 2), np.int32)
                ids.append(np.full(len(pts), len(names), np.uint8))
                names.append(cam)
                parts.append(pts)
                pixs.append(pix)
                continue
            depth = getattr(f, "depth_m", f)
            bg = self._tables[cam].background
            if bg is not None and not bg.ready:  # the first frames of a configured background teach it
                self.learn_background(cam, depth)
                learning.append(cam)
                continue
            out: list | None = [] if rescue else None
            res = self.camera_points(cam, depth, out)
            if res is None:
                skipped[cam] = self._tables[cam].last_skip
                continue
            if out:
                outside.append((len(names), *out[0]))
            pts, pix = res
            if cfg.method == "voxel":
                pts = _voxel_centroids(pts, cfg.voxel_size)
                pix = np.zeros((len(pts), 2), np.int32)
            ids.append(np.full(len(pts), len(names), np.uint8))
            if cfg.person_cut_view and cfg.method == "stride":
                strided.append(self._valid_depth(self._tables[cam], depth))
            names.append(cam)
            parts.append(pts)
            pixs.append(pix)
        if self._collect_floor:
            self._fit_floor()
        if self._confirming:
            self._motion()
        if parts:
            points = np.concatenate(parts)
            cam_ids = np.concatenate(ids)
            pixels = np.concatenate(pixs)
        else:
            points = np.zeros((0, 3), np.float32)
            cam_ids = np.zeros(0, np.uint8)
            pixels = np.zeros((0, 2), np.int32)
        extra: dict = {"skipped": skipped, "cropped": int(len(points)), "people": [], "person": None,
                       "learning_background": learning}  # fmt: skip
        if cfg.segment and len(points):
            labels, clusters = self._clusters(points)
            full = [c.label for c in clusters if c.person]
            if strided:
                self._mark_cut_people(points, labels, cam_ids, pixels, clusters, strided)
                extra["cut_people"] = sum(c.person for c in clusters) - len(full)
            if self.static is not None and cfg.static_person_max < 1.0:
                # a person-shaped cluster that is mostly static scene (a shelf, a coat stand) is
                # not the person: the static map learned it while the person was elsewhere
                cell_static = self.static.lookup(points, t)
                for c in clusters:
                    if c.person and np.mean(cell_static[labels == c.label]) >= cfg.static_person_max:
                        c.person = False
            centre = self._centre
            follow, self._follow = self._follow, None
            if follow is not None and cfg.hold_s > 0 and not any(
                    c.person and np.hypot(*(c.centroid[:2] - follow[:2])) <= cfg.search_radius for c in clusters):
                follow = None  # the hint came after its cluster was gone (let go as still): not held there
            if follow is not None:  # the tracker follows another cluster than the last one sent first
                self.previous = follow
                self._watched = None
                self._velocity = np.zeros(2)
            hold = cfg.hold_s > 0 and self._had_t is not None and 0 <= t - self._had_t <= cfg.hold_s
            if self._forget and not hold:  # reset() during a hold takes effect once it has run out
                self.previous, self._forget = None, False
            before = self.previous
            ahead = None
            if cfg.search_motion and before is not None and self._seen_t is not None:
                ahead = before[:2] + self._velocity * max(0.0, t - self._seen_t)
            people = select_people(clusters, previous=before, centre=centre,
                                   search_radius=cfg.search_radius, max_people=max(cfg.max_people,
                                                                                   1 + cfg.candidates),
                                   hold=hold, ahead=ahead)  # fmt: skip
            # the cluster sent before went on (within the search's reach), or was taken afresh
            went_on = bool(people) and before is not None and segment_distance(
                people[0].centroid[:2], before[:2], (ahead if ahead is not None else before)[:2]) <= cfg.search_radius
            if cfg.search_motion and people:
                self._track_motion(people[0], went_on, t)
            if people:
                self._had_t = self._seen_t = t
            elif hold and any(c.person for c in clusters):
                self.held += 1
                extra["held"] = True
            fresh = bool(people) and before is not None and not went_on  # tracker.new_person
            if self.still is not None:
                released = self.released
                people = self._release_still(points, labels, clusters, people, t)
                fresh = (fresh or self.released != released) and bool(people)
            if fresh:
                extra["new_person"] = True
            if people and self._unconfirmed(people[0], t):
                extra["unconfirmed"] = True
                self.unconfirmed += 1
            extra["people"] = [{"centroid": c.centroid.tolist(), "size": c.size, "lo": c.lo.tolist(),
                                "hi": c.hi.tolist()} for c in people[: cfg.max_people]]  # fmt: skip
            if people:
                keep = attach_parts(points, labels, people[0], clusters, cfg.attach_margin, others=full)
                self.previous = people[0].centroid.copy()
                extra["person"] = self.previous.tolist()
                cands = []
                for c in people[1 : 1 + cfg.candidates]:
                    m = attach_parts(points, labels, c, clusters, cfg.attach_margin, others=full)
                    cp = points[m].astype(np.float32)
                    cands.append({"centroid": c.centroid.copy(), "points": cp,
                                  "camera_ids": cam_ids[m], "cameras": tuple(names),  # ids index these names
                                  "static": None if self.static is None else self.static.lookup(cp, t)})  # fmt: skip
                if cands:
                    extra["candidates"] = cands
            else:
                keep = np.zeros(len(points), bool)
            if self.static is not None:
                self.static.update(points[~keep], t)  # the static map learns what is not sent
            points, cam_ids, pixels = points[keep], cam_ids[keep], pixels[keep]
        last = self._last_box if self._follows(t) else None
        if cfg.segment and outside and (len(points) or last is not None):
            more = self._rescue(points, outside, last, t)
            if more is not None:
                extra["rescued"] = int(len(more[0]))
                if not len(points):
                    extra["followed"] = True  # the person left the common view: one camera's points
                    if cfg.hold_s > 0:  # where they are now: back in the common view, they are near it
                        self.previous = more[0].mean(axis=0).astype(np.float64)
                        self._seen_t = t
                points = np.concatenate([points, more[0]])
                cam_ids = np.concatenate([cam_ids, more[1]])
                pixels = np.concatenate([pixels, more[2]])
        if cfg.segment and cfg.view_follow_s > 0 and len(points) >= cfg.min_cluster_points:
            cols = points.T
            self._last_box = (cols.min(axis=1).astype(np.float64), cols.max(axis=1).astype(np.float64), t,
                              cols.mean(axis=1).astype(np.float64))
        clutter = None if self.static is None else self.static.lookup(points, t)
        # Ids index the contributing cameras; drop cameras left without a point after segmentation.
        present = np.unique(cam_ids)
        if len(present) != len(names):
            remap = np.zeros(max(len(names), 1), np.uint8)
            remap[present] = np.arange(len(present), dtype=np.uint8)
            cam_ids = remap[cam_ids]
            names = [names[i] for i in present]
        for cam, tab in self._tables.items():
            tab.points = int(np.sum(cam_ids == names.index(cam))) if cam in names else 0
        miss = tuple(dict.fromkeys([*missing, *(c for c in self._tables if c not in names)]))
        if return_pixels:
            extra["pixels"] = pixels
        extra["views"] = [self._view(cam, d) for cam, d in self._depths.items()]
        self.groups += 1
        extra["ms"] = (time.perf_counter() - t0) * 1e3
        if clutter is not None:
            extra["static_points"] = int(np.count_nonzero(clutter))
        return PointCloud(points.astype(np.float32, copy=False), cam_ids.astype(np.uint8), float(t), int(seq),
                          tuple(names), miss, float(host_ts), extra, static=clutter)  # fmt: skip

    def _clusters(self, points):
        """The clusters of ``points`` above the floor's noise band, the feet attached after
        (``cluster_above``), each described and judged person-shaped: (labels, clusters)."""
        cfg = self.config
        heights = points @ self.floor_n.astype(np.float32) + np.float32(self.floor_d)
        labels, count = clusters_above(points, heights, cfg.cluster_tolerance, cfg.cluster_above)
        clusters = describe_clusters(points, labels, count, min_points=cfg.min_cluster_points,
                                     min_height=cfg.person_min_height, max_height=cfg.person_max_height,
                                     max_width=cfg.person_max_width,
                                     max_bottom=cfg.person_max_bottom)  # fmt: skip
        return labels, clusters

    def _view(self, camera: str, d: np.ndarray) -> DepthView:
        """The strided depth ``d`` of ``camera`` with its projection (the rays of the points)."""
        cam, s = self._tables[camera].camera, self.config.stride
        T = cam.T_camera_world
        return DepthView(d, T[:3, :3].copy(), T[:3, 3].copy(), cam.fx / s, cam.fy / s, cam.cx / s, cam.cy / s)

    def _track_motion(self, first, went_on: bool, t) -> None:
        """``fusion.search_motion``: the horizontal velocity of the person sent first, from the
        centroids of the groups in which the same cluster went on (``went_on``: within
        ``search_radius`` of the search segment from ``self.previous``), smoothed over about two
        groups and capped at ``search_max_speed``; zero for a cluster newly taken. Call before
        ``self.previous`` moves to ``first``."""
        cfg = self.config
        if not went_on or self._seen_t is None or t <= self._seen_t:
            self._velocity = np.zeros(2)
            return
        v = 0.5 * self._velocity + 0.5 * (first.centroid[:2] - self.previous[:2]) / (t - self._seen_t)
        speed = float(np.hypot(*v))
        self._velocity = v if speed <= cfg.search_max_speed else v * (cfg.search_max_speed / speed)

    def _release_still(self, points, labels, clusters, people, t):
        """``fusion.still_release``: a person moves, a shelf or a chair does not. Each group the
        points of the person-shaped clusters teach ``self.still`` which voxels stay occupied;
        a cluster's moving share is the part of its points in voxels not steadily occupied for
        ``still_after_s``. When the cluster sent first has moved (more than ``still_max``) in
        at most ``STILL_MOVED_SHARE`` of the groups since it was taken (counted once the map
        has had ``still_after_s`` + ``still_settle_s`` to settle, over at least
        ``still_window_s``), and another person-shaped cluster moves (``moving_min``), the first
        is let go: its voxels become static scene (so it is no longer person-shaped,
        ``static_person_max``) and the moving cluster is sent first. Returns the people, first
        the one to send."""
        cfg = self.config
        persons = [c for c in clusters if c.person]
        mask = np.isin(labels, [c.label for c in persons])
        if not mask.any():
            return people
        self.still.update(points[mask], t)
        if not people:
            return people
        if self._still_start is None:
            self._still_start = t
        # each person-shaped cluster's moving share: its points in voxels not settled
        lab = labels[mask]
        unsettled = np.bincount(lab, weights=(~self.still.lookup(points[mask], t)).astype(np.float64))
        size = np.bincount(lab, minlength=len(unsettled))
        moving = {c.label: float(unsettled[c.label] / size[c.label]) for c in persons}

        first = people[0]
        if self._confirming:
            self._count_moves(persons, moving, first, t)
        w = self._watched
        if w is None or np.hypot(*(first.centroid[:2] - w.centroid[:2])) > cfg.search_radius:
            self._watched = _Watched(t, first.centroid.copy())  # a new cluster sent first
            return people
        w.centroid = first.centroid.copy()
        begin = max(w.since, self._still_start + cfg.still_after_s + cfg.still_settle_s)
        if t < begin:
            return people
        w.groups += 1
        w.moved += moving[first.label] > cfg.still_max
        # still: it moved in at most STILL_MOVED_SHARE of the groups (someone passing close by
        # joins its cluster or hides part of it for a moment)
        if t - begin < cfg.still_window_s or w.moved > STILL_MOVED_SHARE * w.groups:
            return people
        movers = [c for c in persons if c is not first and moving[c.label] >= cfg.moving_min]
        if not movers:
            return people
        other = max(movers, key=lambda c: c.size)
        self._let_go(points, labels, first, t)
        log.info("let go of a still cluster at (%.2f, %.2f) (moved in %d of %d groups over %.1f s) for one "
                 "that moves at (%.2f, %.2f)", first.centroid[0], first.centroid[1], w.moved, w.groups,
                 t - begin, other.centroid[0], other.centroid[1])  # fmt: skip
        self.previous = other.centroid.copy()
        self._watched = _Watched(t, other.centroid.copy())
        return [other] + [c for c in people if c is not first and c is not other]

    @property
    def _confirming(self) -> bool:
        """``fusion.confirm_moves`` is on and has the still watch it reads (``still_release``)."""
        return bool(self.config.confirm_moves) and self.still is not None

    def _motion(self) -> None:
        """``fusion.confirm_moves``: what moves in the cameras' views. Each camera's strided depth
        of this group is compared with its depth of three groups before; ``self._changed`` holds
        the world points of the readings valid in both that changed by more than the background
        tolerance (``background_margin`` + ``background_k`` z^2: four depth steps and 4 cm), each
        at the nearer of its two depths (what moved in front, not the wall it uncovered), or
        None; :meth:`_unconfirmed` counts those away from the cluster sent first."""
        cfg = self.config
        changed = []
        for cam, d in self._depths.items():
            tab = self._tables[cam]
            if len(tab.recent) >= 3:
                before = tab.recent[-3]
                if before.shape == d.shape:
                    ok = (d > cfg.min_depth) & (d < cfg.max_depth)
                    ok &= (before > cfg.min_depth) & (before < cfg.max_depth)
                    ok &= np.abs(d - before) > cfg.background_margin + cfg.background_k * d * d
                    if ok.any():
                        near = np.minimum(d[ok], before[ok])
                        changed.append(tab.rays_world[ok] * near[:, None] + tab.origin)
            tab.recent.append(d)
            del tab.recent[:-3]
        self._changed = np.concatenate(changed) if changed else None

    def _count_moves(self, persons, moving, first, t) -> None:
        """``fusion.confirm_moves``: every person-shaped cluster's groups with a moving share above
        ``still_max``, counted from its first sight on (each matched to the nearest one counted
        before within ``search_radius``; one unseen for ``still_gap_s`` is forgotten). Sets
        ``self._first_moves``, the count of the cluster sent first."""
        cfg = self.config
        kept = [e for e in self._moves if t - e[2] <= cfg.still_gap_s]
        fresh = []
        for c in sorted(persons, key=lambda c: -c.size):
            xy = c.centroid[:2]
            dist = [float(np.hypot(*(e[0] - xy))) for e in kept]
            if dist and min(dist) <= cfg.search_radius:
                e = kept.pop(int(np.argmin(dist)))
            else:
                e = [xy.copy(), 0, t]
            e[0], e[2] = xy.copy(), t
            e[1] += moving[c.label] > cfg.still_max
            fresh.append(e)
            if c is first:
                self._first_moves = e[1]
        self._moves = fresh + kept

    def _unconfirmed(self, first, t: float) -> bool:
        """``fusion.confirm_moves``: the cluster sent first (``first``) has moved in fewer than
        ``confirm_moves`` groups since it was first seen, while something else moved within
        ``confirm_motion_s``: at least ``confirm_motion_px`` changed readings (:meth:`_motion`)
        farther than ``search_radius`` (horizontally) from the first's box (its own limbs move
        with it, and uncover what is behind them). A cluster's moving share does not serve here:
        a far wall's readings make fragments whose voxels are new while they come and go."""
        cfg = self.config
        if not self._confirming:
            return False
        ch, self._changed = self._changed, None
        if ch is not None and len(ch) >= cfg.confirm_motion_px:
            lo, hi = first.lo[:2] - cfg.search_radius, first.hi[:2] + cfg.search_radius
            away = np.any((ch[:, :2] < lo) | (ch[:, :2] > hi), axis=1)
            if np.count_nonzero(away) >= cfg.confirm_motion_px:
                self._moved_t = t
        if self._moved_t is None:
            return False
        return self._first_moves < cfg.confirm_moves and t - self._moved_t <= cfg.confirm_motion_s

    def _fit_floor(self) -> None:
        """Refit the floor plane to the points near the current one (``fusion.floor_fit``): a
        floor that is only roughly at z = 0 (a room whose floor tilts by a degree, or lies a few
        centimetres off the calibration's) otherwise leaves a band of floor points above
        ``floor_height`` that joins every cluster standing on it, the person's too. The fit is
        RANSAC (``fit_floor_plane``) on this group's points, taken for the next groups' crop if
        it tilts at most ``floor_fit_max_tilt_deg`` and lies within ``floor_fit_max_shift`` of
        z = 0 under the rig's centre (else the last plane stays). The points of this group
        were cropped with the previous plane."""
        cfg = self.config
        low = [p for p in self._floor_low if len(p)]
        self._floor_low = []
        if not low:
            return
        pts = np.concatenate(low).astype(np.float64)
        if len(pts) < 200:
            return
        try:
            n, d = fit_floor_plane(pts, up_hint=(0.0, 0.0, 1.0), max_tilt_deg=cfg.floor_fit_max_tilt_deg,
                                   threshold=0.015, iterations=60,
                                   rng=np.random.default_rng(self.groups))  # fmt: skip
        except ValueError:
            return
        centre = np.mean([t.origin for t in self._tables.values()], axis=0)
        shift = -(n[0] * centre[0] + n[1] * centre[1] + d) / n[2]  # the plane's z under the centre
        if abs(shift) <= cfg.floor_fit_max_shift:
            self.floor_n, self.floor_d = n, float(d)
            self.floor_fits += 1

    def _let_go(self, points, labels, first, t) -> None:
        """A still cluster let go (``still_release``): its voxels and those
        ``still_grow`` round them become static scene, so it is no longer person-shaped."""
        self.static.mark(points[labels == first.label], t, grow=self.config.still_grow)
        first.person = False
        self.released += 1

    def _mark_cut_people(self, points, labels, cam_ids, pixels, clusters, strided) -> None:
        """Mark as person-shaped the clusters that fail only ``person_max_bottom`` because the
        view ends below them (``person_cut_view``): someone seated behind a desk, or standing
        so close to a camera that only the upper body is in view. A cluster at least
        ``person_cut_min_extent`` tall is cut off when, of the lowest pixel of each image column
        it covers (per camera), those within 0.15 m of its lowest point lie, at least half of them,
        in the bottom row of the strided image or just above (one strided row up from) a reading
        more than 0.05 m nearer to that camera: an object in front hides what is below. A body
        part that only came apart from the body is not cut this way (below it is the room, or
        the body at about its own depth)."""
        cfg = self.config
        s = cfg.stride
        for c in clusters:
            if c.person or not (cfg.person_min_height <= c.hi[2] <= cfg.person_max_height) \
                    or c.width > cfg.person_max_width \
                    or c.hi[2] - c.lo[2] < cfg.person_cut_min_extent:  # fmt: skip
                continue
            idx = np.flatnonzero(labels == c.label)
            cut = bottoms = 0
            for k, d in enumerate(strided):
                mine = idx[cam_ids[idx] == k]
                if not len(mine):
                    continue
                r, col = pixels[mine, 1] // s, pixels[mine, 0] // s
                low = np.full(d.shape[1], -1)
                np.maximum.at(low, col, r)  # the lowest cluster pixel of each column
                which = np.full(d.shape[1], -1)
                which[col[r == low[col]]] = mine[r == low[col]]
                cols = np.flatnonzero(which >= 0)
                cols = cols[points[which[cols], 2] <= c.lo[2] + 0.15]
                rb = low[cols]
                edge = rb + 1 >= d.shape[0]
                below = d[np.minimum(rb + 1, d.shape[0] - 1), cols]
                nearer = (below > cfg.min_depth) & (below < d[rb, cols] - 0.05)
                cut += int(np.sum(edge | nearer))
                bottoms += len(cols)
            if bottoms and cut >= 0.5 * bottoms:
                c.person = True
                c.cut = True

    def _follows(self, t: float) -> bool:
        """Whether the last cloud is recent enough for the rescue to follow it (``view_follow_s``)."""
        c = self.config
        return c.view_follow_s > 0 and self._last_box is not None and 0 <= t - self._last_box[2] <= c.view_follow_s

    def _rescue(self, person: np.ndarray, outside: list, last: tuple | None = None,
                t: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The readings outside another camera's view that belong to the person: within
        ``view_rescue`` (horizontally; at any height) of the box of the person's points
        ``person`` and connected to them (Euclidean clusters of ``cluster_tolerance``).

        ``last``: the last cloud's box and centroid ``(lo, hi, t, centroid)`` (``view_follow_s``),
        joined to the person's box: someone walking out of the common view keeps the part of the
        body that only one camera still sees. With no person's points (all of them left it), a
        person-sized cluster of the readings within the last box is the person
        (:meth:`_followed_cluster`; ``t``: this group's time); each such cloud renews the box,
        and the size keeps a wall beside the exit from growing the box by ``view_rescue`` a frame.

        The working-volume test removes the room, but also what of the person one camera
        sees and another cannot: the feet and head of someone near a camera, whose view cuts
        them, or a limb beside the body that only one camera of a rig on one side sees. Returns
        ``(points, camera ids, pixels)`` or None. The depth range of the box in each camera is
        checked on the image before any point is made, so a room far from the person costs
        one comparison per pixel.
        """
        cfg = self.config
        m = cfg.view_rescue
        if len(person):
            cols = person.T.copy()  # reductions along the rows of an (n, 3) array are ~8x slower
            lo, hi = cols.min(axis=1), cols.max(axis=1)
            if last is not None:
                lo, hi = np.minimum(lo, last[0]), np.maximum(hi, last[1])
        elif last is not None:
            lo, hi = last[0].copy(), last[1].copy()
        else:
            return None
        lo, hi = lo - m, hi + m
        bottom = -1.0 if cfg.floor_height is None else cfg.floor_height
        top = hi[2] + 1.0 if cfg.ceiling is None else cfg.ceiling
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (bottom, top)])
        got_p, got_i, got_x = [], [], []
        stride = cfg.stride
        for index, tab, d, mask in outside:
            cam = tab.camera
            local = (corners - tab.origin) @ cam.T_world_camera[:3, :3]  # the box in camera axes
            depth = local[:, 2]  # depth = distance along the optical axis
            if depth.min() > 0.05:  # the box in front of the camera: only the image rectangle it spans
                u = cam.fx * local[:, 0] / depth + cam.cx
                v = cam.fy * local[:, 1] / depth + cam.cy
                r0, r1 = max(int(v.min()) // stride, 0), int(np.ceil(v.max() / stride)) + 1
                c0, c1 = max(int(u.min()) // stride, 0), int(np.ceil(u.max() / stride)) + 1
            else:
                r0, r1, c0, c1 = 0, mask.shape[0], 0, mask.shape[1]
            win = (slice(r0, r1), slice(c0, c1))
            dw = d[win]
            zw = tab.rays_world[win][..., 2] * dw + tab.origin[2]  # height, so the floor goes first
            near = mask[win] & (dw >= depth.min()) & (dw <= depth.max()) & (zw > bottom) & (zw <= top)
            if not near.any():
                continue
            pts, pix = self._world(tab, dw, near, win)
            box = np.all((pts[:, :2] >= lo[:2]) & (pts[:, :2] <= hi[:2]), axis=1)
            if box.any():
                pts, pix = pts[box], pix[box]
                if cfg.method == "voxel":
                    pts = _voxel_centroids(pts, cfg.voxel_size)
                    pix = np.zeros((len(pts), 2), np.int32)
                got_p.append(pts)
                got_x.append(pix)
                got_i.append(np.full(len(pts), index, np.uint8))
        if not got_p:
            return None
        cand = np.concatenate(got_p)
        if len(person):
            labels, _ = euclidean_clusters(np.concatenate([person, cand]), cfg.cluster_tolerance, 1)
            joined = np.isin(labels[len(person):], np.unique(labels[: len(person)]))
        else:
            labels, count = euclidean_clusters(cand, cfg.cluster_tolerance, 1)
            joined = self._followed_cluster(cand, labels, count, last, t)
            if joined is None:
                return None
        if not joined.any():
            return None
        return cand[joined], np.concatenate(got_i)[joined], np.concatenate(got_x)[joined]

    def _followed_cluster(self, cand: np.ndarray, labels: np.ndarray, count: int, last: tuple,
                          t: float | None = None) -> np.ndarray | None:
        """The person's points among the rescue's clusters ``labels`` (of ``cand``, ``count``
        clusters, largest first) once no point of them is left in the common view: with
        ``follow_nearest``, of the clusters of at least ``min_cluster_points``, at most
        ``person_max_width`` across and ``person_max_height`` tall (a wall's strip within the
        box is neither) whose top reaches ``person_min_height`` (a leg cut off is not the
        person), the one whose centroid lies nearest (horizontally) the last cloud's, if within
        ``search_radius`` plus ``search_max_speed`` times the time since it (``t``; a passer-by
        further off is not the person who walked out of the view);
        else the largest, unless it is wider (a wall beside the exit: the follow ends). A mask
        of ``cand``, or None."""
        cfg = self.config
        clusters = describe_clusters(cand, labels, count, min_points=cfg.min_cluster_points)  # largest first
        if not cfg.follow_nearest:
            if not clusters or float(np.hypot(*(clusters[0].hi - clusters[0].lo)[:2])) > cfg.person_max_width:
                return None
            return labels == clusters[0].label
        age = 0.0 if t is None else max(0.0, t - last[2])
        reach = cfg.search_radius + cfg.search_max_speed * age
        best, best_d = None, np.inf
        for c in clusters:
            extent = c.hi - c.lo
            wide = float(np.hypot(*extent[:2])) > cfg.person_max_width
            if wide or float(extent[2]) > cfg.person_max_height or float(c.hi[2]) < cfg.person_min_height:
                continue
            d = float(np.hypot(*(c.centroid[:2] - last[3][:2])))
            if d < best_d and d <= reach:
                best, best_d = c, d
        return None if best is None else labels == best.label

    def fuse_group(self, group, return_pixels: bool = False) -> PointCloud:
        """Fuse a :class:`~mdcad.fusion.grouping.FrameGroup` (its ``t``, ``seq``, ``missing``)."""
        host = min((getattr(f, "host_ts", 0.0) for f in group.frames.values()), default=0.0)
        return self.fuse(group.frames, group.t, group.seq, host, group.missing, return_pixels)

    def reset(self) -> None:
        """Forget the last person position (after the track is lost); the static map stays.
        With ``hold_s``, once the hold has run out: the track is lost when the person leaves
        the common view, and another cluster is not taken for them before then."""
        if self.config.hold_s > 0 and self.previous is not None:
            self._forget = True
        else:
            self.previous = None
        self._follow = None

    def follow(self, centroid) -> None:
        """From the next group on, send first the person-shaped cluster nearest ``centroid``
        (``(3,)`` world metres): the tracker took that candidate of ``extra["candidates"]``
        instead of the cluster sent first (a chair or a shelf it could not fit a body to). The
        cluster sent first is the one the static map does not learn. Safe to call from another
        thread (one reference is swapped)."""
        self._follow = np.array(centroid, dtype=np.float64).reshape(3)

    def stats(self) -> dict[str, dict]:
        """Per camera: frames, skipped (garbage frames), skip_run (garbage frames in a row),
        last_skip, points (in the last cloud),
        background ("off", "learning k/N", "ready")."""
        out = {}
        for cam, tab in self._tables.items():
            bg = tab.background
            state = "off" if bg is None else ("ready" if bg.ready else f"learning {bg.learned}/{bg.frames}")
            out[cam] = {"frames": tab.frames, "skipped": tab.skipped, "skip_run": tab.skip_run,
                        "last_skip": tab.last_skip, "points": tab.points, "background": state}  # fmt: skip
        return out


def _voxel_centroids(points: np.ndarray, size: float) -> np.ndarray:
    """One point per occupied voxel of edge ``size``: the centroid of its points. ``(n, 3)`` -> ``(k, 3)``."""
    if len(points) == 0:
        return points
    cells = np.floor(points / size).astype(np.int64)
    cells -= cells.min(0)
    dims = cells.max(0) + 1
    key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    out = np.stack([np.bincount(inv, points[:, i], len(counts)) for i in range(3)], -1) / counts[:, None]
    return out.astype(np.float32)
