"""tracker.free_space: where a camera sees through, the body is not (mdcad/tracker/freespace.py)."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.fusion.cloud import DepthView
from mdcad.fusion.fusion import Fusion, FusionConfig
from mdcad.tracker.config import FreeSpaceConfig
from mdcad.tracker.freespace import FreeSpace, _erode, limb_samples
from tests.fusion.test_fusion import render, rig


def _wall_view(depth_m=3.0, w=40, h=30, f=30.0):
    """A camera at the origin looking along +x (camera z = world x, camera x = -world y,
    camera y = -world z) at a wall ``depth_m`` away; the image's left quarter has no reading."""
    D = np.full((h, w), depth_m, np.float32)
    D[:, : w // 4] = 0.0
    R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    return DepthView(D, R, np.zeros(3), f, f, w / 2 - 0.5, h / 2 - 0.5)


def test_a_camera_sees_through_what_lies_in_front_of_its_wall_only():
    fs = FreeSpace([_wall_view()], margin=0.10, erode=0)
    X = np.array([
        [2.0, 0.0, 0.0],    # in front of the wall, in view: free
        [2.95, 0.0, 0.0],   # within the margin of the wall: not free
        [3.5, 0.0, 0.0],    # behind the wall: hidden, not free
        [2.0, 1.5, 0.0],    # in view where there is no reading (the left quarter): nothing said
        [2.0, -5.0, 0.0],   # outside the image
        [-2.0, 0.0, 0.0],   # behind the camera
    ])  # fmt: skip
    assert fs.count(X).tolist() == [1, 0, 0, 0, 0, 0]
    # two cameras: counted per camera that sees through it
    assert FreeSpace([_wall_view(), _wall_view()], 0.10, 0).count(X[:1]).tolist() == [2]
    # a wall nearer than the margin allows: nothing free
    assert FreeSpace([_wall_view(2.05)], 0.10, 0).count(X[:1]).tolist() == [0]


def test_erosion_takes_the_nearest_reading_round_a_pixel_and_respects_holes():
    D = np.full((7, 7), 3.0, np.float32)
    D[3, 3] = 1.0  # a thin near object (a limb's silhouette one pixel wide)
    D[0, 6] = 0.0  # no reading
    E = _erode(D, 1)
    assert E[2:5, 2:5].tolist() == [[1.0] * 3] * 3  # the object widened by one pixel
    assert E[5, 0] == pytest.approx(3.0)
    assert E[0, 5] == 0.0 and E[1, 6] == 0.0  # beside a hole: no reading (says nothing)
    assert np.array_equal(_erode(D, 0), D)


def test_limb_samples_lie_on_the_bones():
    T = np.tile(np.eye(4), (1, 2, 1, 1))
    T[0, 1, :3, 3] = [0.0, 0.0, 0.3]  # the lower part starts where the upper ends (its z axis)
    X = limb_samples(T, (0.3, 0.25), (0.25, 0.5, 0.75))
    assert X.shape == (1, 6, 3)
    np.testing.assert_allclose(X[0, :, 2], [0.075, 0.15, 0.225, 0.3625, 0.425, 0.4875])
    assert limb_samples(T[:, :1], (0.3,), (0.5,)).shape == (1, 1, 3)


def test_the_fusions_views_project_each_point_back_onto_its_own_reading():
    """cloud.extra["views"]: a point of the cloud, projected with its camera's view, lands on
    the strided pixel it came from at the depth read there, so a sample on the person is never
    free and one 0.5 m in front of them (towards the camera) is."""
    cams = rig(2)
    fusion = Fusion(cams, FusionConfig(segment=False))
    cloud = fusion.fuse({c.name: render(c, table=False)[0] for c in cams})
    views = cloud.extra["views"]
    assert len(views) == 2 and views[0].depth.shape == (480 // 4, 640 // 4)
    on = cloud.points[(cloud.points[:, 2] > 0.5) & (cloud.points[:, 2] < 1.5)]
    # not eroded, a point on the side of the body seen by one camera can fall just off the
    # other's silhouette (2 % here); eroded by one strided pixel, none does
    rim = np.mean(FreeSpace(views, margin=0.05, erode=0).count(on) > 0)
    assert 0.0 < rim < 0.05
    fs = FreeSpace(views, margin=0.05, erode=1)
    assert len(on) > 100 and np.all(fs.count(on) == 0)
    # each point moved 0.5 m along its camera's ray towards the camera: free in that camera
    for i, cam in enumerate(cloud.cameras):
        mine = cloud.points[(cloud.camera_ids == i) & (cloud.points[:, 2] > 0.5) & (cloud.points[:, 2] < 1.5)]
        eye = next(c for c in cams if c.name == cam).position
        ray = (mine - eye) / np.linalg.norm(mine - eye, axis=1, keepdims=True)
        nearer = mine - 0.5 * ray
        assert np.mean(fs.count(nearer) >= 1) > 0.95


def test_free_space_config_is_checked():
    assert FreeSpaceConfig().enabled is False
    for key, value in (("enabled", "yes"), ("points", -1.0), ("margin", -0.1), ("erode", 1.5),
                       ("erode", 9), ("fractions", []), ("fractions", [1.5])):  # fmt: skip
        with pytest.raises(ValueError, match="free_space"):
            FreeSpaceConfig(**{key: value})
