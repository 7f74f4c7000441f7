"""mdeval's Kinect v1 depth sensor model.

* **Lens**: 640x480, fx = fy ~ 585 px (57-58 degrees horizontal field of view; the unit to unit
  spread of a calibrated Kinect is about +-1 %), principal point within a few pixels of the
  centre, Brown-Conrady distortion (k1, k2 radial, p1, p2 tangential) of the small size
  calibrated Kinect IR cameras have (|k1| ~ 0.0-0.15 at the image edge, |p| ~ 1e-3). A pixel
  sees along the ray whose *undistorted* normalised coordinates map to it through
  ``x_d = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2)`` (and likewise for y).
* **Depth**: the z coordinate of the nearest surface; a per-pixel axial noise of
  ``sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2`` m (Nguyen, Izadi, Lovell, *Modeling Kinect
  sensor noise for improved 3D reconstruction and tracking*, 3DIMPVT 2012), then the
  disparity quantisation: 1/z in steps of 0.00289 / m, i.e. neighbouring depth values
  ``dz = 0.00289 z^2`` apart (measured on the real frames, ``../shared/data/README.md``).
* **Invalid readings**: outside 0.5-8.0 m; the projector's shadow (the IR projector sits
  7.5 cm beside the camera, so a background pixel whose projector ray is blocked by a nearer
  surface gets no pattern: the shadow's width in pixels is ``fx * b * (1/z_near - 1/z_far)``);
  half of the pixels at depth edges (> 4 cm jump to a 4-neighbour) and 0.2 % at random.
* **Clock**: 30 Hz free-running, each camera its own phase (0-33 ms), rate error (+-40 ppm)
  and 0.5 ms jitter, on the recording's common clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Lens", "SensorModel", "frame_times", "draw_lens", "QUANT", "BASELINE"]

QUANT = 0.00289  # 1/m per disparity step: dz = QUANT z^2
BASELINE = 0.075  # m, IR projector to IR camera
WIDTH, HEIGHT = 640, 480


@dataclass(frozen=True)
class Lens:
    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    width: int = WIDTH
    height: int = HEIGHT

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r2 = x * x + y * y
        radial = 1 + self.k1 * r2 + self.k2 * r2 * r2
        xd = x * radial + 2 * self.p1 * x * y + self.p2 * (r2 + 2 * x * x)
        yd = y * radial + self.p1 * (r2 + 2 * y * y) + 2 * self.p2 * x * y
        return xd, yd

    def rays(self) -> np.ndarray:
        """``(h, w, 3)`` camera-frame rays (z = 1) of every pixel, distortion undone by
        fixed-point iteration (converges to < 1e-9 for these magnitudes)."""
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        xd = (u - self.cx) / self.fx
        yd = (v - self.cy) / self.fy
        x, y = xd.copy(), yd.copy()
        for _ in range(20):
            ex, ey = self.distort(x, y)
            x, y = x - (ex - xd), y - (ey - yd)
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    def project(self, pts: np.ndarray) -> np.ndarray:
        """Pixels ``(n, 2)`` of camera-frame points through the distorted lens."""
        x, y = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
        xd, yd = self.distort(x, y)
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=1)


def draw_lens(rng: np.random.Generator) -> Lens:
    f = 585.0 * (1 + 0.01 * rng.standard_normal())
    return Lens(fx=f, fy=f * (1 + 0.002 * rng.standard_normal()),
                cx=319.5 + 3.0 * rng.standard_normal(), cy=239.5 + 3.0 * rng.standard_normal(),
                k1=float(rng.uniform(-0.15, 0.02)), k2=float(rng.uniform(-0.05, 0.15)),
                p1=float(0.001 * rng.standard_normal()), p2=float(0.001 * rng.standard_normal()))  # fmt: skip


def frame_times(rng: np.random.Generator, seconds: float, rate: float = 30.0) -> np.ndarray:
    """Capture times (s, common clock) of one free-running camera over ``[0, seconds)``."""
    phase = float(rng.uniform(0.0, 1.0 / rate))
    period = 1.0 / (rate * (1 + 40e-6 * float(rng.uniform(-1, 1))))
    n = int(np.floor((seconds - phase) / period)) + 1
    t = phase + period * np.arange(max(n, 0)) + 0.0005 * rng.standard_normal(max(n, 0))
    t = np.maximum.accumulate(np.clip(t, 0.0, None))
    return t[t < seconds]


@dataclass
class SensorModel:
    min_depth: float = 0.5
    max_depth: float = 8.0
    edge_jump: float = 0.04
    edge_drop: float = 0.5
    speckle: float = 0.002
    max_shadow_px: int = 24
    #: False: no axial noise and no disparity quantisation (a diagnostic world, ``--ideal
    #: noise``); the noise is still drawn, so every other effect is the full world's.
    noise: bool = True

    def structure(self, z: np.ndarray, fx: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(valid, shadowed, at an edge) masks of an ideal depth image."""
        valid = np.isfinite(z) & (z > self.min_depth) & (z < self.max_depth)
        zz = np.where(valid, z, np.float32(1.0))
        # projector shadow: the projector is BASELINE along camera x; a pixel is shadowed when
        # a nearer surface s pixels beside it is nearer by more than the parallax shift s
        shadow = np.zeros_like(valid)
        inv = np.where(valid, 1.0 / zz, 0.0).astype(np.float32)
        for s in range(1, self.max_shadow_px + 1):
            par = fx * BASELINE * (inv[:, s:] - inv[:, :-s])
            shadow[:, :-s] |= valid[:, :-s] & (par > s)
        edge = np.zeros_like(valid)
        zv = np.where(valid, zz, 0.0)
        dv = np.abs(np.diff(zv, axis=0)) > self.edge_jump
        edge[1:] |= dv
        edge[:-1] |= dv
        du = np.abs(np.diff(zv, axis=1)) > self.edge_jump
        edge[:, 1:] |= du
        edge[:, :-1] |= du
        return valid, shadow, edge

    def measure(
        self, z: np.ndarray, rng: np.random.Generator, fx: float, roi=None, static=None
    ) -> np.ndarray:
        """Ideal depth ``z`` (float32 metres, inf = nothing) -> uint16 millimetres, 0 = no
        reading. ``static``: :meth:`structure` of the scene without the moving parts and
        ``roi`` (v0, v1, u0, u1) where they are: the masks are recomputed only there."""
        z = np.asarray(z, dtype=np.float32)
        if static is None or roi is None:
            valid, shadow, edge = self.structure(z, fx)
        else:
            valid, shadow, edge = (m.copy() for m in static)
            v0, v1, u0, u1 = roi
            pad = self.max_shadow_px + 2
            a0, a1 = max(v0 - 2, 0), min(v1 + 2, z.shape[0])
            b0, b1 = max(u0 - 2, 0), min(u1 + pad, z.shape[1])
            sv, ss, se = self.structure(z[a0:a1, b0:b1], fx)
            c0, c1 = (1 if a0 > 0 else 0), (a1 - a0 - (1 if a1 < z.shape[0] else 0))
            d0, d1 = (1 if b0 > 0 else 0), (b1 - b0 - (pad - 1 if b1 < z.shape[1] else 0))
            valid[a0 + c0 : a0 + c1, b0 + d0 : b0 + d1] = sv[c0:c1, d0:d1]
            shadow[a0 + c0 : a0 + c1, b0 + d0 : b0 + d1] = ss[c0:c1, d0:d1]
            edge[a0 + c0 : a0 + c1, b0 + d0 : b0 + d1] = se[c0:c1, d0:d1]
        zz = np.where(valid, z, np.float32(1.0))
        drop = (edge & (rng.random(z.shape, dtype=np.float32) < self.edge_drop)) | (
            rng.random(z.shape, dtype=np.float32) < self.speckle
        )
        sigma = np.float32(0.0012) + np.float32(0.0019) * (zz - np.float32(0.4)) ** 2
        noisy = zz + sigma * rng.standard_normal(z.shape, dtype=np.float32)
        if self.noise:
            q = np.round((1.0 / noisy) / QUANT) * QUANT
        else:
            q = 1.0 / zz
        out = np.where(valid & ~shadow & ~drop & (q > 0), 1000.0 / np.maximum(q, 1e-6), 0.0)
        return np.clip(np.round(out), 0, 65535).astype(np.uint16)
