"""What the live view shows: the newest frames, fused cloud and pose, handed over by reference.

The pipeline calls :meth:`Scene.offer_group` (fuse thread) and :meth:`Scene.offer_pose` (track
thread). With no viewer asking (none in the last :data:`ACTIVE_S` seconds) both return after one
comparison, so the view costs the tracker nothing. With a viewer they store references only;
everything a page needs (depth images, the cloud's bytes, the model's capsules) is computed in the
HTTP threads, once per frame however many viewers there are (cached by frame), and only for what
is asked: a slow browser asks less often, it never makes the pipeline wait.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import cv2
import numpy as np

__all__ = ["Scene", "model_capsules", "depth_image", "ACTIVE_S", "MAX_CLOUD_POINTS"]

#: A viewer that asked within this many seconds is "watching".
ACTIVE_S = 3.0
#: Points of the fused cloud sent to a page at most (an even subsample beyond that).
MAX_CLOUD_POINTS = 4000
#: Depth shown from NEAR_M (white) to FAR_M (dark); no reading is black.
NEAR_M, FAR_M = 0.5, 5.0


def model_capsules(dof: np.ndarray, dims, shape) -> list[list[float]]:
    """The fitted extended cylinders as capsules: one ``[x0, y0, z0, x1, y1, z1, r]`` per part
    (``PARTS`` order, then the head when the shape has one), world metres.

    Each part's axis runs along its local z from ``z0`` to ``z0 + length`` (section III); ``r``
    is the mean of its four half-radii (the view draws round capsules)."""
    from mdcad.model.kinematics import forward_kinematics

    T = forward_kinematics(np.asarray(dof, dtype=np.float64), dims).transforms[0]  # (9, 4, 4)
    parts = list(enumerate(shape.parts))
    if shape.head is not None:
        parts.append((0, shape.head))  # the head is in the torso's frame
    out = []
    for q, p in parts:
        a = T[q] @ np.array([0.0, 0.0, p.z0, 1.0])
        b = T[q] @ np.array([0.0, 0.0, p.z0 + p.length, 1.0])
        r = (p.a_front + p.a_back + p.b_left + p.b_right) / 4.0
        out.append([round(float(v), 4) for v in (*a[:3], *b[:3], r)])
    return out


def depth_image(depth_m: np.ndarray, max_width: int = 320) -> bytes:
    """A JPEG of one depth frame: near white, far dark, no reading black; at most ``max_width`` wide."""
    d = np.asarray(depth_m, dtype=np.float32)
    step = max(1, int(np.ceil(d.shape[1] / max_width)))
    d = d[::step, ::step]
    v = np.clip((FAR_M - d) / (FAR_M - NEAR_M), 0.0, 1.0)
    img = cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_BONE)
    img[d <= 0] = 0
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 70])
    if not ok:  # pragma: no cover - OpenCV's JPEG encoder does not fail on a uint8 image
        raise RuntimeError("cannot encode a depth image")
    return buf.tobytes()


class Scene:
    """The newest frame group, cloud and pose, and the tracker that fitted it.

    ``tracker``: read for ``dims`` and ``shape`` (the model drawn); ``status_fn() -> dict``: the
    daemon's STATUS object (cameras, latency, likelihood device, work per frame); ``clock``:
    monotonic seconds; ``always``: take every frame even with no viewer (the player, whose
    paused frame must be there when a page opens).
    """

    def __init__(
        self,
        status_fn: Callable[[], dict] | None = None,
        tracker=None,
        clock: Callable[[], float] = time.monotonic,
        always: bool = False,
    ):
        self.status_fn = status_fn or (lambda: {})
        self.tracker = tracker
        self.clock = clock
        self._asked = float("inf") if always else -1e9
        self._lock = threading.Lock()
        self._frames: dict = {}  # camera -> Frame
        self._cloud = None
        self._pose = None
        self._model = None  # (dims, shape) of the pose
        self.seq = 0  # poses taken since start
        self.offered = 0  # poses offered while nobody watched (not taken)
        self._cache: dict = {}

    # ------------------------------------------------------------------ the pipeline's side
    def watching(self) -> bool:
        return self.clock() - self._asked < ACTIVE_S

    def offer_group(self, group) -> None:
        """A frame group was fused (``group.frames``: camera -> Frame)."""
        if self.clock() - self._asked >= ACTIVE_S:
            return
        with self._lock:
            self._frames = dict(group.frames)

    def offer_pose(self, cloud, pose) -> None:
        """A pose was estimated from ``cloud``."""
        if self.clock() - self._asked >= ACTIVE_S:
            self.offered += 1
            return
        tr = self.tracker
        model = (getattr(tr, "dims", None), getattr(tr, "shape", None)) if tr is not None else (None, None)
        with self._lock:
            self._cloud, self._pose, self._model = cloud, pose, model
            self.seq += 1
            self._cache.clear()

    # ------------------------------------------------------------------ the pages' side
    def touch(self) -> None:
        """A viewer asked: start (or keep) taking frames."""
        self._asked = self.clock()

    def _cached(self, key, make):
        with self._lock:
            if key in self._cache:
                return self._cache[key]
        value = make()
        with self._lock:
            self._cache[key] = value
        return value

    def cameras(self) -> list[str]:
        with self._lock:
            return sorted(self._frames)

    def state(self) -> dict:
        """The JSON object of ``/api/state``."""
        self.touch()
        with self._lock:
            seq, cloud, pose, (dims, shape) = self.seq, self._cloud, self._pose, self._model or (None, None)
            frames = dict(self._frames)
        out: dict = {"seq": seq, "cameras": {}, "status": self.status_fn()}
        for name, f in sorted(frames.items()):
            h, w = f.depth_m.shape
            out["cameras"][name] = {"seq": int(f.seq), "t": round(float(f.t), 4), "width": w, "height": h}
        if cloud is not None:
            out["points"] = int(len(cloud.points))
        if pose is not None:
            msg = pose.to_message(lost_positions=True)  # where a lost track was, shown as lost
            out["pose"] = {k: msg[k] for k in ("seq", "t", "lost", "score", "markers", "joints") if k in msg}
            if "markers" in msg and dims is not None and shape is not None:
                out["model"] = self._cached(("model", seq), lambda: model_capsules(pose.dof, dims, shape))
        return out

    def cloud_bytes(self) -> bytes:
        """The fused cloud as little-endian float32 ``x, y, z`` triples (at most MAX_CLOUD_POINTS)."""
        self.touch()
        with self._lock:
            seq, cloud = self.seq, self._cloud
        if cloud is None:
            return b""

        def make() -> bytes:
            pts = np.asarray(cloud.points, dtype="<f4")
            if len(pts) > MAX_CLOUD_POINTS:
                pts = pts[np.linspace(0, len(pts) - 1, MAX_CLOUD_POINTS).astype(int)]
            return np.ascontiguousarray(pts).tobytes()

        return self._cached(("cloud", seq), make)

    def depth_jpeg(self, camera: str) -> bytes | None:
        """One camera's newest depth frame as a JPEG (None: no such camera)."""
        self.touch()
        with self._lock:
            f = self._frames.get(camera)
        if f is None:
            return None
        return self._cached(("depth", camera, f.seq), lambda: depth_image(f.depth_m))
