"""The simulated Kinect v1 sensor: quantisation step, axial noise, projector shadow, range limits."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.geometry import KINECT_V1, Camera
from mdcad.sim.kinect import KinectV1Model
from mdcad.sim.render import Rays, Room, room_depth

FX = KINECT_V1["fx"]


def slanted_wall(z_near: float = 0.8, z_far: float = 5.0) -> np.ndarray:
    """True depth (m) of a flat wall seen obliquely: depth grows across the image columns."""
    cam = Camera("w", **KINECT_V1)
    rays = Rays(cam)
    # plane n . X = 1 in the camera frame, with depth z_near at u = 0 and z_far at u = w-1
    x0, x1 = rays.xn[0], rays.xn[-1]
    # n = (a, 0, c): a x z + c z = 1  ->  z = 1 / (a x + c)
    a = (1 / z_far - 1 / z_near) / (x1 - x0)
    c = 1 / z_near - a * x0
    z = 1.0 / (a * rays.xn[None, :] + c + 0.0 * rays.yn[:, None])
    return z


def measured_steps(depth_m: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Distinct depth levels in [lo, hi] and the gaps between neighbouring levels."""
    d = depth_m[(depth_m >= lo) & (depth_m <= hi)]
    levels = np.unique(np.rint(d * 1000.0)) / 1000.0
    return levels[1:], np.diff(levels)


def test_quantisation_step_on_flat_wall_matches_kinect_over_1_to_4_m():
    model = KinectV1Model()
    z = slanted_wall()
    rng = np.random.default_rng(1)
    frames = [model.corrupt(z, np.zeros(z.shape, bool), FX, rng, np.ones(z.shape))[0] for _ in range(3)]
    depth = np.rint(np.concatenate(frames) * 1000.0) / 1000.0  # the sensor reports millimetres
    for zc in (1.0, 1.5, 2.0, 3.0, 4.0):
        levels, steps = measured_steps(depth, zc * 0.95, zc * 1.05)
        ratio = np.median(steps / (0.00289 * levels**2))
        assert abs(ratio - 1.0) < 0.10, f"depth step at {zc} m is {ratio:.3f} x 0.00289 z^2"


def test_inverse_depth_is_quantised_in_disparity_steps():
    model = KinectV1Model()
    z = slanted_wall(1.0, 4.0)
    depth, _ = model.corrupt(z, np.zeros(z.shape, bool), FX, np.random.default_rng(2), np.ones(z.shape))
    inv = 1.0 / depth[depth > 0].astype(np.float64)
    k = inv / model.quant
    # every reading lies on the disparity grid (float32 rounding only)
    assert np.abs(k - np.rint(k)).max() < 0.01


@pytest.mark.parametrize("z0", [1.0, 2.0, 3.0])
def test_axial_noise_grows_with_depth_as_modelled(z0):
    model = KinectV1Model(jitter_p=0.0, edge_drop=0.0, speckle=0.0)
    z = np.full((240, 320), z0)
    depth, _ = model.corrupt(z, np.zeros(z.shape, bool), FX, np.random.default_rng(3), np.ones(z.shape))
    err = depth[depth > 0] - z0
    step = model.quant * z0**2
    expected = np.sqrt(model.sigma(z0) ** 2 + step**2 / 12)  # noise plus quantisation error
    assert abs(err.mean()) < 0.3 * step
    assert 0.75 * expected < err.std() < 1.3 * expected
    assert model.sigma(1.0) < model.sigma(2.0) < model.sigma(3.0)


def test_projector_shadow_falls_left_of_a_near_object_with_the_stereo_width():
    model = KinectV1Model(jitter_p=0.0, edge_drop=0.0, speckle=0.0)
    z = np.full((60, 200), 3.0)
    z[:, 100:140] = 1.5  # a board at 1.5 m in front of a wall at 3 m
    person = np.zeros(z.shape, bool)
    depth, _ = model.corrupt(z, person, FX, np.random.default_rng(4), np.ones(z.shape))
    row = depth[30]
    missing = np.nonzero(row == 0)[0]
    width = FX * model.baseline * (1 / 1.5 - 1 / 3.0)  # 14.4 px
    assert missing.size and missing.max() == 99  # the band ends at the board's left edge
    assert abs(missing.size - width) <= 1.5
    assert (row[140:] > 0).all()  # nothing is lost right of the board
    assert (row[100:140] > 0).all()


def test_range_limits_and_depth_edges_lose_pixels():
    model = KinectV1Model(speckle=0.0)
    z = np.full((40, 40), 2.0)
    z[:, :10] = 0.3  # too near
    z[:, 30:] = 9.0  # too far
    depth, _ = model.corrupt(z, np.zeros(z.shape, bool), FX, np.random.default_rng(5), np.ones(z.shape))
    assert (depth[:, :9] == 0).all() and (depth[:, 31:] == 0).all()
    assert (depth[:, 14:26] > 0).mean() > 0.99


def test_person_label_follows_its_reading():
    model = KinectV1Model()
    z = np.full((50, 50), 4.0)
    z[10:40, 20:30] = 2.0
    person = z < 3
    depth, lab = model.corrupt(z, person, FX, np.random.default_rng(6), np.ones(z.shape))
    assert lab.any() and not (lab & (depth == 0)).any()
    assert np.all(np.abs(depth[lab] - 2.0) < 0.1)


def test_grazing_room_surfaces_are_dropped_and_room_depth_is_on_the_planes():
    room = Room(half=3.0, height=2.8)
    from mdcad.geometry import look_at

    cam = Camera("c", T_world_camera=look_at((-2.5, -2.5, 1.2), (0, 0, 0.9)), **KINECT_V1)
    z, cos = room_depth(cam, room)
    assert np.isfinite(z).all() and (cos > 0).all()
    pts, _ = cam.depth_to_points(z.astype(np.float32))
    w = cam.to_world(pts.astype(np.float64))
    dist = np.min(np.stack([np.abs(w[:, 2]), np.abs(w[:, 2] - 2.8), np.abs(np.abs(w[:, 0]) - 3),
                            np.abs(np.abs(w[:, 1]) - 3)]), axis=0)  # fmt: skip
    assert dist.max() < 1e-3 * z.max()
    model = KinectV1Model(speckle=0.0, jitter_p=0.0, edge_drop=0.0)
    depth, _ = model.corrupt(z, np.zeros(z.shape, bool), FX, np.random.default_rng(7), cos)
    assert (depth[cos < model.min_cos] == 0).all()
    assert (depth[(cos > 2 * model.min_cos) & (z < 7.0)] > 0).all()  # (beyond ~7.7 m noise crosses 8 m)
