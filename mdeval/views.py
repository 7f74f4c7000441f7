"""What the rig saw of the person: each ground-truth sample classed by the cameras that had its
markers in view, so that a run's errors can be split into what a tracker could see and what it
could not.

A marker is in a camera's view when it lies 0.5-8.0 m in front of the camera (the sensor's range,
``mdeval/kinect.py``) and its projection through the true lens (``simulation.yaml``
``cameras_true``: intrinsics, distortion, pose) falls inside the 640x480 image. Occlusion (the
person's own body, furniture, the passer-by) is not taken into account: a marker in view may still
be hidden. Of the cameras a run used, a sample is

* ``all``: every camera has all four markers in view;
* ``some``: at least one camera, not all, has all four in view;
* ``partly``: no camera has all four, some marker is in some camera's view;
* ``none``: no marker is in any camera's view (the person is out of the rig's sight).

The figures of each class are computed like ``mdcad eval``'s (a lost sample counts as >= 0.20 m,
the mean is over the samples with a pose) from its per-sample errors (``--samples``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from mdeval.kinect import HEIGHT, WIDTH, Lens
from mdeval.writer import read_groundtruth

__all__ = ["CLASSES", "marker_views", "view_classes", "class_figures", "read_samples"]

CLASSES = ("all", "some", "partly", "none")
NEAR, FAR = 0.5, 8.0  # the sensor's range, m
#: Undistorted normalised coordinates beyond this are outside any of mdeval's lenses (their field
#: of view is ~57 x 45 degrees: |x| < 0.55, |y| < 0.42); the polynomial distortion of a point far
#: outside would fold it back into the image.
MAX_NORMALISED = 0.8


def marker_views(world: Path, cameras: list[str] | None = None) -> tuple[list[str], np.ndarray]:
    """``(camera names, (samples, cameras, 4) bool)``: whether each camera had each marker of each
    ground-truth sample in view (``cameras``: these only, in this order; default all)."""
    world = Path(world)
    sim = yaml.safe_load((world / "simulation.yaml").read_text())
    _, markers = read_groundtruth(world / "groundtruth.csv")  # (n, 4, 3) world metres
    cams = {c["name"]: c for c in sim["cameras_true"]}
    names = list(cams) if cameras is None else list(cameras)
    out = np.zeros((len(markers), len(names), markers.shape[1]), bool)
    for j, name in enumerate(names):
        c = cams[name]
        T = np.asarray(c["T_world_camera_true"], dtype=np.float64)
        lens = Lens(fx=c["fx"], fy=c["fy"], cx=c["cx"], cy=c["cy"], k1=c.get("k1", 0.0), k2=c.get("k2", 0.0),
                    p1=c.get("p1", 0.0), p2=c.get("p2", 0.0))  # fmt: skip
        local = (markers.reshape(-1, 3) - T[:3, 3]) @ T[:3, :3]  # world -> camera axes
        z = local[:, 2]
        ok = (z >= NEAR) & (z <= FAR) & np.all(np.isfinite(local), axis=1)
        zs = np.where(ok, z, 1.0)
        x, y = local[:, 0] / zs, local[:, 1] / zs
        ok &= (np.abs(x) < MAX_NORMALISED) & (np.abs(y) < MAX_NORMALISED)
        uv = lens.project(np.stack([x, y, np.ones_like(x)], axis=1))
        ok &= (uv[:, 0] >= 0) & (uv[:, 0] < WIDTH) & (uv[:, 1] >= 0) & (uv[:, 1] < HEIGHT)
        out[:, j, :] = ok.reshape(len(markers), -1)
    return names, out


def view_classes(views: np.ndarray) -> np.ndarray:
    """The class (an index into :data:`CLASSES`) of each sample of ``marker_views``' array."""
    whole = views.all(axis=2)  # (samples, cameras): all four markers in that camera's view
    cls = np.full(len(views), 3, np.int8)
    cls[views.any(axis=(1, 2))] = 2
    cls[whole.any(axis=1)] = 1
    cls[whole.all(axis=1)] = 0
    return cls


def read_samples(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``mdcad eval --samples`` CSV: ``(t (n,), errors (n, 4))``, NaN where lost."""
    rows = [line.split(",") for line in Path(path).read_text().splitlines()[1:] if line.strip()]
    t = np.array([float(r[0]) for r in rows])
    e = np.array([[float(v) if v else np.nan for v in r[1:]] for r in rows]).reshape(len(rows), -1)
    return t, e


def class_figures(errors: np.ndarray, classes: np.ndarray) -> dict:
    """Per class: ``samples``, ``mean`` (over the markers with a pose), ``lt_0.10``, ``ge_0.20`` and
    ``lost_pct`` (percent of the class's marker samples)."""
    out = {}
    for i, name in enumerate(CLASSES):
        e = errors[classes == i].reshape(-1)
        n = len(e)
        ok = ~np.isnan(e)
        filled = np.where(ok, e, np.inf)
        out[name] = {
            "samples": int(np.count_nonzero(classes == i)),
            "mean": round(float(e[ok].mean()), 4) if ok.any() else None,
            "lt_0.10": round(100.0 * float(np.mean(filled < 0.10)), 2) if n else None,
            "ge_0.20": round(100.0 * float(np.mean(filled >= 0.20)), 2) if n else None,
            "lost_pct": round(100.0 * float(np.mean(~ok)), 2) if n else None,
        }
    return out
