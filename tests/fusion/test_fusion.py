"""Fusion: depth -> world points, downsampling, garbage frames, segmentation quality.

The synthetic scene here is ray-cast analytically (floor, walls, a table, a person made of
cylinders and a sphere) so every pixel's true label is known; the simulated-recording test
uses the project's simulator when it is available.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mdcad.errors import ConfigError
from mdcad.fusion.cloud import PointCloud
from mdcad.fusion.fusion import (
    Fusion,
    FusionConfig,
    _voxel_centroids,
    camera_from_zpd,
    intrinsics_from_zpd,
    view_interval,
)
from mdcad.fusion.segmentation import (
    BackgroundModel,
    attach_parts,
    clusters_above,
    crop,
    describe_clusters,
    euclidean_clusters,
    select_people,
)
from mdcad.geometry import KINECT_V1, Camera, look_at
from mdcad.sensors.base import Frame

# ----------------------------------------------------------------------------- synthetic scene
ROOM = 3.0  # walls at x, y = +-ROOM, ceiling at 3 m


def rig(n: int = 2, radius: float = 2.6, height: float = 1.3) -> list[Camera]:
    """``n`` Kinect-v1 cameras on a circle around the origin looking at (0, 0, 1)."""
    cams = []
    for i in range(n):
        a = 2 * math.pi * i / n
        eye = (radius * math.cos(a), radius * math.sin(a), height)
        cams.append(Camera(f"cam{i}", T_world_camera=look_at(eye, (0.0, 0.0, 1.0)), **KINECT_V1))
    return cams


def person_parts(x0: float = 0.0, y0: float = 0.0):
    """Vertical cylinders (cx, cy, r, z0, z1) and spheres (cx, cy, cz, r) of a standing person."""
    cyl = [
        (x0, y0 - 0.10, 0.075, 0.0, 0.88), (x0, y0 + 0.10, 0.075, 0.0, 0.88),  # legs
        (x0, y0, 0.17, 0.85, 1.45),  # torso
        (x0, y0 - 0.26, 0.045, 0.80, 1.42), (x0, y0 + 0.26, 0.045, 0.80, 1.42),  # arms
        (x0, y0, 0.05, 1.42, 1.55),  # neck
    ]  # fmt: skip
    sph = [(x0, y0, 1.63, 0.11)]
    return cyl, sph


def render(cam: Camera, people=((0.0, 0.0),), table: bool = True, noise: float = 0.0, rng=None):
    """Ray-cast depth ``(h, w)`` float32 metres and person labels ``(h, w)`` uint8 of the scene."""
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    ray_c = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(u.shape)], -1)
    R, o = cam.T_world_camera[:3, :3], cam.T_world_camera[:3, 3]
    d = ray_c @ R.T  # world direction per unit camera depth: depth = t
    best = np.full(u.shape, np.inf)
    label = np.zeros(u.shape, np.uint8)

    def take(t, is_person):
        nonlocal best
        t = np.where(t > 1e-6, t, np.inf)
        closer = t < best
        best = np.where(closer, t, best)
        label[closer] = 1 if is_person else 0

    with np.errstate(divide="ignore", invalid="ignore"):
        take((0.0 - o[2]) / d[..., 2], False)  # floor
        take((3.0 - o[2]) / d[..., 2], False)  # ceiling
        for axis in (0, 1):
            for wall in (-ROOM, ROOM):
                take((wall - o[axis]) / d[..., axis], False)
        if table:  # a box table at (1.5, 1.5): top face only and one side
            t = (0.75 - o[2]) / d[..., 2]
            p = o + t[..., None] * d
            inside = (np.abs(p[..., 0] - 0.0) < 0.4) & (np.abs(p[..., 1] - 1.9) < 0.3)
            take(np.where(inside, t, np.inf), False)
        for x0, y0 in people:
            cyl, sph = person_parts(x0, y0)
            for cx, cy, r, z0, z1 in cyl:
                ox, oy = o[0] - cx, o[1] - cy
                a = d[..., 0] ** 2 + d[..., 1] ** 2
                b = 2 * (ox * d[..., 0] + oy * d[..., 1])
                c = ox * ox + oy * oy - r * r
                disc = b * b - 4 * a * c
                t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
                z = o[2] + t * d[..., 2]
                take(np.where((disc > 0) & (z >= z0) & (z <= z1), t, np.inf), True)
            for cx, cy, cz, r in sph:
                oc = o - np.array([cx, cy, cz])
                a = np.sum(d * d, -1)
                b = 2 * d @ oc
                c = oc @ oc - r * r
                disc = b * b - 4 * a * c
                t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
                take(np.where(disc > 0, t, np.inf), True)
    depth = np.where(np.isfinite(best), best, 0.0)
    if noise:
        depth = depth + rng.normal(0, noise, depth.shape) * depth**2
    depth[depth > 8.0] = 0.0
    return depth.astype(np.float32), label


def precision_recall(cloud: PointCloud, labels: dict[str, np.ndarray], depths: dict[str, np.ndarray],
                     stride: int) -> tuple[float, float]:  # fmt: skip
    """Per labelled pixel of the stride grid (with a depth reading): kept-as-person vs label."""
    tp = fp = fn = 0
    for cam, lab in labels.items():
        kept = np.zeros(lab.shape, bool)
        if cam in cloud.cameras:
            pix = cloud.extra["pixels"][cloud.camera_ids == cloud.cameras.index(cam)]
            kept[pix[:, 1], pix[:, 0]] = True
        grid = np.zeros(lab.shape, bool)
        grid[::stride, ::stride] = depths[cam][::stride, ::stride] > 0
        truth = grid & (lab == 1)
        tp += int(np.sum(kept & truth))
        fp += int(np.sum(kept & ~truth))
        fn += int(np.sum(~kept & truth))
    return tp / max(tp + fp, 1), tp / max(tp + fn, 1)


@pytest.fixture(scope="module")
def scene2():
    rng = np.random.default_rng(3)
    cams = rig(2)
    rendered = {c.name: render(c, noise=0.0015, rng=rng) for c in cams}
    return cams, {k: v[0] for k, v in rendered.items()}, {k: v[1] for k, v in rendered.items()}


# ----------------------------------------------------------------------------- intrinsics
def test_intrinsics_from_zpd_kinect_v1():
    k = intrinsics_from_zpd(120.0, 0.1042, 640, 480)
    assert k["fx"] == pytest.approx(575.816, abs=1e-3) and k["fy"] == k["fx"]
    assert (k["cx"], k["cy"]) == (319.5, 239.5)
    q = intrinsics_from_zpd(120.0, 0.1042, 320, 240)  # QVGA: half the focal length
    assert q["fx"] == pytest.approx(k["fx"] / 2) and (q["cx"], q["cy"]) == (159.5, 119.5)
    cam = camera_from_zpd("k", 120.0, 0.1042, 640, 480)
    assert cam.fx == pytest.approx(KINECT_V1["fx"], abs=0.05)
    for bad in ((0.0, 0.1), (120.0, -1.0), (float("nan"), 0.1)):
        with pytest.raises(ValueError, match="zpd_mm|zpps_mm"):
            intrinsics_from_zpd(*bad, 640, 480)


# ----------------------------------------------------------------------------- geometry
def test_points_reproject_to_their_pixels_and_depth(scene2):
    cams, depths, _ = scene2
    fusion = Fusion(cams, FusionConfig(segment=False, floor_height=None, min_views=1, ceiling=None))
    cloud = fusion.fuse(depths, t=1.5, seq=7, return_pixels=True)
    assert cloud.t == 1.5 and cloud.seq == 7 and cloud.cameras == ("cam0", "cam1")
    assert cloud.points.dtype == np.float32 and cloud.camera_ids.dtype == np.uint8
    for i, cam in enumerate(cams):
        sel = cloud.camera_ids == i
        pc = cam.to_camera(cloud.points[sel].astype(np.float64))
        uv = cam.project(pc)
        pix = cloud.extra["pixels"][sel]
        np.testing.assert_allclose(uv, pix, atol=2e-3)
        np.testing.assert_allclose(pc[:, 2], depths[cam.name][pix[:, 1], pix[:, 0]], rtol=1e-5)
        assert np.all(pix % 4 == 0)  # factor 16 = every 4th pixel in u and v
        assert sel.sum() == np.count_nonzero(depths[cam.name][::4, ::4] > 0.4)


def test_stride_follows_factor_and_config_errors():
    assert FusionConfig().stride == 4
    assert FusionConfig(factor=4).stride == 2 and FusionConfig(factor=1).stride == 1
    assert FusionConfig(method="voxel", voxel_stride=3).stride == 3
    with pytest.raises(ValueError, match="fusion.factor: .*perfect square"):
        FusionConfig(factor=8)
    with pytest.raises(ValueError, match="fusion.method"):
        FusionConfig(method="median")
    with pytest.raises(ValueError, match="fusion.room_box"):
        FusionConfig(room_box=((1, 0, 0), (0, 1, 1)))
    with pytest.raises(ConfigError) as e:
        FusionConfig.from_dict({"cluster_tolerance": -1}, "x.yaml")
    assert e.value.key == "fusion.cluster_tolerance" and "x.yaml" in str(e.value)
    with pytest.raises(ConfigError, match="fusion.voxel"):
        FusionConfig.from_dict({"voxel": 1}, "x.yaml")
    cfg = FusionConfig.from_dict({"room_box": [[-2, -2, 0], [2, 2, 2.5]]})
    assert cfg.room_box == ((-2.0, -2.0, 0.0), (2.0, 2.0, 2.5))


def test_view_interval_matches_projection(scene2):
    cams, _, _ = scene2
    a, b = cams
    rng = np.random.default_rng(7)
    rays = a.pixel_rays()[::40, ::40] @ a.T_world_camera[:3, :3].T
    lo, hi = view_interval(a.position, rays, b, 0.4, 8.0, margin=0.0)
    z = rng.uniform(0.1, 9.0, (200,) + rays.shape[:2])
    pts = a.position + z[..., None] * rays
    pc = b.to_camera(pts.reshape(-1, 3))
    uv = b.project(pc)
    inside = ((pc[:, 2] >= 0.4) & (pc[:, 2] <= 8.0) & (uv[:, 0] >= 0) & (uv[:, 0] <= b.width - 1)
              & (uv[:, 1] >= 0) & (uv[:, 1] <= b.height - 1)).reshape(z.shape)  # fmt: skip
    predicted = (z >= lo) & (z <= hi)
    assert inside.any() and (~inside).any()
    assert np.mean(predicted == inside) > 0.999  # only float rounding at the exact borders differs


def test_covisible_volume_drops_walls_and_ceiling(scene2):
    cams, depths, _ = scene2
    all_pts = Fusion(cams, FusionConfig(segment=False, min_views=1, ceiling=None)).fuse(depths)
    seen = Fusion(cams, FusionConfig(segment=False)).fuse(depths)
    assert all_pts.points[:, 2].max() > 2.9 and np.abs(all_pts.points[:, :2]).max() > 2.95
    assert seen.points[:, 2].max() <= 2.4
    # The wall behind each camera is outside the other camera's view: gone.
    for i, cam in enumerate(cams):
        behind_other = -np.sign(cam.position[0]) * ROOM  # the wall behind the camera opposite
        before = all_pts.points[all_pts.camera_ids == i]
        assert np.sum(np.abs(before[:, 0] - behind_other) < 0.05) > 1000
        mine = seen.points[seen.camera_ids == i]
        assert not np.any(np.abs(mine[:, 0] - behind_other) < 0.05)
    # The person and the table (seen by both) stay.
    assert np.sum(np.linalg.norm(seen.points[:, :2], axis=1) < 0.35) == np.sum(
        np.linalg.norm(all_pts.points[:, :2], axis=1) < 0.35) - np.sum(
        (np.linalg.norm(all_pts.points[:, :2], axis=1) < 0.35) & (all_pts.points[:, 2] > 2.4))  # fmt: skip
    assert np.any(np.abs(seen.points[:, 2] - 0.75) < 0.02)
    assert len(seen) < 0.4 * len(all_pts)
    cfg = FusionConfig(room_box=((-1, -1, 0), (1, 1, 2)), segment=False)
    assert np.all(np.abs(Fusion(cams, cfg).fuse(depths).points[:, :2]) <= 1 + 1e-6)


def test_crop_floor_and_box():
    p = np.array([[0, 0, 0.01], [0, 0, 0.5], [3, 0, 0.5], [0, 0, 2.9]], np.float32)
    assert crop(p, 0.04).tolist() == [False, True, True, True]
    assert crop(p, 0.04, ((-2, -2, 0), (2, 2, 2.5))).tolist() == [False, True, False, False]
    assert crop(p, None).all()


# ----------------------------------------------------------------------------- garbage frames
@pytest.mark.parametrize("garbage", ["zeros", "nan", "inf", "shape", "none", "strings"])
def test_garbage_frame_is_skipped_and_counted(scene2, garbage):
    cams, depths, _ = scene2
    fusion = Fusion(cams)
    good = fusion.fuse(depths)
    h, w = depths["cam1"].shape
    bad = {"zeros": np.zeros((h, w), np.float32), "nan": np.full((h, w), np.nan, np.float32),
           "inf": np.full((h, w), np.inf, np.float32), "shape": np.ones((240, 320), np.float32),
           "none": None, "strings": np.full((h, w), "x")}[garbage]  # fmt: skip
    frame = Frame("cam1", 0, 0.0, 0.0, 0.0, bad)
    cloud = fusion.fuse({"cam0": depths["cam0"], "cam1": frame})
    assert cloud.cameras == ("cam0",) and cloud.missing == ("cam1",)
    assert "cam1" in cloud.extra["skipped"]
    assert fusion.stats()["cam1"]["skipped"] == 1 and fusion.stats()["cam0"]["skipped"] == 0
    # The rest of the cloud is cam0's person, exactly as in the good group.
    np.testing.assert_array_equal(cloud.points, good.points[good.camera_ids == 0])
    assert np.all(cloud.camera_ids == 0)


def test_partial_invalid_pixels_are_dropped(scene2):
    cams, depths, _ = scene2
    d = depths["cam0"].copy()
    d[::8, ::8] = np.nan
    d[4::8, ::8] = np.inf
    d[::8, 4::8] = 20.0  # beyond max_depth
    cloud = Fusion(cams[:1], FusionConfig(segment=False)).fuse({"cam0": d})
    assert np.all(np.isfinite(cloud.points)) and len(cloud) > 1000
    assert np.all(np.linalg.norm(cloud.points - cams[0].position, axis=1) < 8.0 * 1.5)


def test_uint16_millimetres_accepted(scene2):
    cams, depths, _ = scene2
    mm = np.round(depths["cam0"] * 1000).astype(np.uint16)
    a = Fusion(cams[:1]).fuse({"cam0": mm})
    b = Fusion(cams[:1]).fuse({"cam0": mm.astype(np.float32) / 1000})
    np.testing.assert_allclose(a.points, b.points, atol=1e-6)


def test_unknown_camera_raises(scene2):
    cams, depths, _ = scene2
    with pytest.raises(KeyError, match="not in the rig"):
        Fusion(cams[:1]).fuse({"cam0": depths["cam0"], "nope": depths["cam1"]})


# ----------------------------------------------------------------------------- clustering
def test_euclidean_clusters_separates_by_gap():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 0.5, (300, 3))
    b = rng.uniform(0, 0.5, (200, 3)) + [1.0, 0, 0]  # 0.5 m gap
    c = rng.uniform(0, 0.05, (5, 3)) + [3.0, 0, 0]  # too small
    pts = np.concatenate([a, b, c]).astype(np.float32)
    labels, count = euclidean_clusters(pts, 0.1, min_points=10)
    assert count == 2
    assert np.all(labels[:300] == 0) and np.all(labels[300:500] == 1) and np.all(labels[500:] == -1)
    # A chain of points 0.05 m apart stays one cluster at tolerance 0.06 and breaks at a 0.5 m gap.
    chain = np.stack([np.arange(0, 2, 0.05), np.zeros(40), np.zeros(40)], -1)
    chain[20:, 0] += 0.5
    labels, count = euclidean_clusters(chain, 0.06)
    assert count == 2 and len(set(labels[:20])) == 1 and len(set(labels[20:])) == 1
    assert labels[0] != labels[-1]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_euclidean_clusters_equal_brute_force_cell_graph(seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 1.0, (400, 3)) * [1.0, 1.0, 0.6]
    tol = 0.07
    labels, count = euclidean_clusters(pts, tol, 1)
    # Reference: points whose grid cells touch (26-neighbourhood) are connected; flood fill.
    cells = np.floor(pts / tol).astype(int)
    adj = np.all(np.abs(cells[:, None, :] - cells[None, :, :]) <= 1, axis=-1)
    ref = -np.ones(len(pts), int)
    k = 0
    for i in range(len(pts)):
        if ref[i] >= 0:
            continue
        stack, ref[i] = [i], k
        while stack:
            j = stack.pop()
            for nb in np.flatnonzero(adj[j] & (ref < 0)):
                ref[nb] = k
                stack.append(nb)
        k += 1
    assert count == k > 5
    # Same partition, labels ordered by size.
    pairs = set(zip(labels.tolist(), ref.tolist(), strict=True))
    assert len(pairs) == k
    sizes = np.bincount(labels)
    assert np.all(np.diff(sizes) <= 0)


def test_select_people_prefers_previous_position():
    rng = np.random.default_rng(1)
    big = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 1.8], (400, 3))
    small = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 1.7], (250, 3)) + [1.5, 0, 0]
    wall = rng.uniform([-3, 2.9, 0], [3, 3, 2.5], (2000, 3))  # largest but not person-shaped
    pts = np.concatenate([big, small, wall])
    labels, count = euclidean_clusters(pts, 0.1, 20)
    cl = describe_clusters(pts, labels, count)
    assert [c.person for c in cl] == [False, True, True]
    assert select_people(cl)[0].size == 400
    assert select_people(cl, previous=np.array([1.4, 0.1, 1.0]))[0].size == 250
    assert [c.size for c in select_people(cl, max_people=3)] == [400, 250]


def test_detached_arm_is_attached_to_the_person():
    rng = np.random.default_rng(2)
    body = rng.uniform([-0.15, -0.15, 0.05], [0.15, 0.15, 1.7], (1500, 3))
    arm = rng.uniform([-0.04, 0.25, 0.8], [0.04, 0.30, 1.4], (120, 3))  # 10 cm from the torso
    other = rng.uniform([-0.15, -0.15, 0.05], [0.15, 0.15, 1.6], (1200, 3)) + [0, 0.6, 0]  # a second person
    pts = np.concatenate([body, arm, other])
    labels, count = euclidean_clusters(pts, 0.05, 1)
    cl = describe_clusters(pts, labels, count, min_points=30)
    assert [c.person for c in cl[:3]] == [True, True, False]  # the arm does not reach the floor
    person = select_people(cl)[0]
    assert person.size == 1500
    mask = attach_parts(pts, labels, person, cl, margin=0.15)
    assert mask[:1620].all() and not mask[1620:].any()
    assert attach_parts(pts, labels, person, cl, margin=0.05)[:1620].sum() == 1500
    # A wall next to the person is too large to be a body part: never attached.
    wall = np.stack(np.meshgrid([0.3], np.linspace(-1.5, 1.5, 80), np.linspace(0.05, 2.0, 60)), -1)
    pts2 = np.concatenate([body, wall.reshape(-1, 3)])
    labels2, count2 = euclidean_clusters(pts2, 0.05, 1)
    cl2 = describe_clusters(pts2, labels2, count2, min_points=30)
    person2 = next(c for c in cl2 if c.size == 1500)
    assert attach_parts(pts2, labels2, person2, cl2, margin=0.2).sum() == 1500


def test_voxel_centroids():
    p = np.array([[0.01, 0.01, 0.01], [0.03, 0.03, 0.03], [0.11, 0.0, 0.0]], np.float32)
    out = _voxel_centroids(p, 0.05)
    assert len(out) == 2
    assert sorted(map(tuple, np.round(out, 3))) == [(0.02, 0.02, 0.02), (0.11, 0.0, 0.0)]


# ----------------------------------------------------------------------------- segmentation quality
def test_person_between_two_cameras_precision_recall(scene2):
    cams, depths, labels = scene2
    fusion = Fusion(cams)
    cloud = fusion.fuse(depths, return_pixels=True)
    prec, rec = precision_recall(cloud, labels, depths, 4)
    assert prec >= 0.95 and rec >= 0.95, (prec, rec)
    assert set(cloud.camera_ids.tolist()) == {0, 1}
    assert np.linalg.norm(np.asarray(cloud.extra["person"])[:2]) < 0.1
    # Without the floor crop the person stands on (is connected to) the floor: far worse
    # precision, unless the clustering starts above the floor band (fusion.cluster_above)
    worse = Fusion(cams, FusionConfig(floor_height=None, cluster_above=0.0)).fuse(depths, return_pixels=True)
    assert precision_recall(worse, labels, depths, 4)[0] < 0.5
    above = Fusion(cams, FusionConfig(floor_height=None)).fuse(depths, return_pixels=True)
    prec, rec = precision_recall(above, labels, depths, 4)
    assert prec >= 0.95 and rec >= 0.95, (prec, rec)


def test_background_model_segments_without_floor_crop(scene2):
    cams, depths, labels = scene2
    cfg = FusionConfig(background_frames=3, floor_height=None)
    fusion = Fusion(cams, cfg)
    rng = np.random.default_rng(5)
    assert not fusion.background_ready
    for _ in range(3):
        for c in cams:
            fusion.learn_background(c.name, render(c, people=(), noise=0.0015, rng=rng)[0])
    assert fusion.background_ready and fusion.stats()["cam0"]["background"] == "ready"
    cloud = fusion.fuse(depths, return_pixels=True)
    prec, rec = precision_recall(cloud, labels, depths, 4)
    assert prec >= 0.95 and rec >= 0.95, (prec, rec)


def test_background_learned_from_the_first_frames(scene2):
    cams, depths, labels = scene2
    fusion = Fusion(cams, FusionConfig(background_frames=2, floor_height=None))
    rng = np.random.default_rng(6)
    for _ in range(2):  # the room is empty while the daemon starts
        empty = {c.name: render(c, people=(), noise=0.0015, rng=rng)[0] for c in cams}
        cloud = fusion.fuse(empty)
        assert len(cloud) == 0 and cloud.extra["learning_background"] == ["cam0", "cam1"]
    assert fusion.background_ready
    cloud = fusion.fuse(depths, return_pixels=True)
    assert cloud.extra["learning_background"] == []
    prec, rec = precision_recall(cloud, labels, depths, 4)
    assert prec >= 0.95 and rec >= 0.95, (prec, rec)


def test_background_model_threshold():
    bg = BackgroundModel((2, 2), frames=3, margin=0.05, k=0.01)
    for d in ([[1.0, 2.0], [0.0, 3.0]], [[1.1, 2.0], [0.0, 3.0]], [[0.9, 0.0], [0.0, 3.0]]):
        bg.add(np.array(d, np.float32))
    assert bg.ready
    np.testing.assert_allclose(bg.background, [[1.0, 2.0], [np.inf, 3.0]])
    # nearer than bg - (0.05 + 0.01 z^2): 1.0 -> 0.94, 3.0 -> 2.86
    fg = bg.foreground(np.array([[0.93, 1.96], [5.0, 2.80]], np.float32))
    assert fg.tolist() == [[True, False], [True, True]]
    with pytest.raises(ValueError, match="shape"):
        bg.add(np.zeros((3, 3)))


def test_follows_the_tracked_person_of_two(scene2):
    cams = rig(2)
    depths = {c.name: render(c, people=((0.0, -0.8), (0.2, 0.9)))[0] for c in cams}
    fusion = Fusion(cams, FusionConfig(max_people=2))
    fusion.previous = np.array([0.2, 0.9, 1.0])
    cloud = fusion.fuse(depths)
    assert len(cloud.extra["people"]) == 2
    assert abs(cloud.points[:, 1].mean() - 0.9) < 0.15
    fusion.previous = np.array([0.0, -0.8, 1.0])
    assert abs(fusion.fuse(depths).points[:, 1].mean() + 0.8) < 0.15


def test_other_people_go_with_the_cloud_as_candidates_and_follow_switches(scene2):
    cams = rig(2)
    depths = {c.name: render(c, people=((0.0, -0.8), (0.2, 0.9)))[0] for c in cams}
    fusion = Fusion(cams, FusionConfig(candidates=2))
    fusion.previous = np.array([0.0, -0.8, 1.0])
    cloud = fusion.fuse(depths)
    assert abs(cloud.points[:, 1].mean() + 0.8) < 0.15
    (cand,) = cloud.extra["candidates"]
    assert abs(cand["centroid"][1] - 0.9) < 0.15 and abs(cand["points"][:, 1].mean() - 0.9) < 0.15
    assert cand["static"] is not None and len(cand["static"]) == len(cand["points"])
    # its points' cameras: ids into its own list of names (tracker.thin_by_area)
    assert len(cand["camera_ids"]) == len(cand["points"]) and set(cand["cameras"]) == {c.name for c in cams}
    assert int(cand["camera_ids"].max()) < len(cand["cameras"])
    fusion.follow(cand["centroid"])  # the tracker took the other person
    cloud = fusion.fuse(depths)
    assert abs(cloud.points[:, 1].mean() - 0.9) < 0.15
    assert abs(cloud.extra["candidates"][0]["centroid"][1] + 0.8) < 0.15
    assert "candidates" not in Fusion(cams, FusionConfig(candidates=0)).fuse(depths).extra
    with pytest.raises(ValueError, match="candidates"):
        FusionConfig(candidates=-1)


def test_select_people_keeps_the_nearest_not_the_largest_near_the_last_position():
    rng = np.random.default_rng(4)
    person = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 1.8], (300, 3))
    shelf = rng.uniform([-0.5, -0.3, 0.0], [0.5, 0.3, 1.9], (3000, 3)) + [0.9, 0, 0]  # 0.9 m away
    pts = np.concatenate([person, shelf])
    labels, count = euclidean_clusters(pts, 0.1, 20)
    cl = describe_clusters(pts, labels, count)
    assert [c.size for c in cl] == [3000, 300] and all(c.person for c in cl)
    assert select_people(cl, previous=np.array([0.05, 0.0, 1.0]))[0].size == 300
    assert select_people(cl)[0].size == 3000  # with no last position the largest


def test_voxel_method_keeps_camera_ids(scene2):
    cams, depths, _ = scene2
    cloud = Fusion(cams, FusionConfig(method="voxel", voxel_size=0.04)).fuse(depths)
    assert set(cloud.camera_ids.tolist()) == {0, 1}
    # one point per (camera, voxel): no two points of a camera share a voxel
    for i in (0, 1):
        keys = np.floor(cloud.points[cloud.camera_ids == i] / 0.04).astype(np.int64)
        assert len(np.unique(keys, axis=0)) >= 0.95 * len(keys)
    assert np.linalg.norm(np.asarray(cloud.extra["person"])[:2]) < 0.1


# ----------------------------------------------------------------------------- the simulator
@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory):
    sim = pytest.importorskip("mdcad.sim.rig", reason="the simulator (mdcad.sim) is not available")
    from mdcad.formats.v1 import Recording

    path = sim.simulate(tmp_path_factory.mktemp("sim") / "rec", seconds=0.3, seed=1)
    return Recording(path)


def test_simulated_recording_precision_recall(sim_recording):
    from mdcad.fusion.grouping import group_recording

    rec = sim_recording
    groups = group_recording(rec)
    assert len(groups) >= 8 and all(g.missing == () for g in groups)
    fusion = Fusion(rec.cameras)
    for g in groups:
        depths = {c: rec.read_depth_m(c, i) for c, i in g.indices.items()}
        labels = {c: rec.read_labels(c, i) for c, i in g.indices.items()}
        assert all(lab is not None and lab.any() for lab in labels.values())
        cloud = fusion.fuse(depths, g.t, g.seq, return_pixels=True)
        prec, rec_ = precision_recall(cloud, labels, depths, fusion.config.stride)
        assert prec >= 0.95 and rec_ >= 0.95, (g.seq, prec, rec_)
        assert cloud.cameras == tuple(c.name for c in rec.cameras) and cloud.t == g.t
        assert 300 < len(cloud) < 5000


def test_single_camera_picks_the_person_not_a_wall(scene2):
    cams, depths, labels = scene2
    fusion = Fusion(cams[:1])
    assert fusion.needed_views == 1  # one camera: no view test, only floor and ceiling crops
    cloud = fusion.fuse({"cam0": depths["cam0"]}, return_pixels=True)
    assert cloud.extra["cropped"] > 5 * len(cloud)  # walls were there
    prec, rec = precision_recall(cloud, {"cam0": labels["cam0"]}, depths, 4)
    assert prec >= 0.95 and rec >= 0.9, (prec, rec)
    # A wall cut by the ceiling crop reaches the crop height; a person does not.
    wall = describe_clusters(*_wall_cluster(), 1)[0]
    assert wall.hi[2] == pytest.approx(2.5) and not wall.person


def _wall_cluster():
    g = np.stack(np.meshgrid(np.linspace(-0.8, 0.8, 30), [2.9], np.linspace(0.05, 2.5, 40)), -1)
    g = g.reshape(-1, 3)
    return g, np.zeros(len(g), np.int32)


def test_a_person_near_a_camera_keeps_what_only_the_other_camera_sees():
    """1.0 m in front of cam0 the person's legs and head are outside cam0's view, so the
    working-volume test removes cam1's points of them too; the rescue takes back the points
    outside a view that are near the person and joined to them, and nothing of the room."""
    cams = rig(2)
    people = ((1.6, 0.0),)  # cam0 stands at (2.6, 0, 1.3)
    rendered = {c.name: render(c, people=people) for c in cams}
    depths = {k: v[0] for k, v in rendered.items()}
    labels = {k: v[1] for k, v in rendered.items()}
    clouds = {}
    for rescue in (0.0, 0.3):
        fusion = Fusion(cams, FusionConfig(view_rescue=rescue))
        clouds[rescue] = fusion.fuse(depths, return_pixels=True)
    cut, full = clouds[0.0], clouds[0.3]
    assert cut.points[:, 2].min() > 0.5  # the legs below cam0's view are gone
    assert full.points[:, 2].min() < 0.1 and full.points[:, 2].max() > 1.65  # feet and head back
    assert full.extra["rescued"] > 100 and "rescued" not in cut.extra
    p_cut, r_cut = precision_recall(cut, labels, depths, FusionConfig().stride)
    p_full, r_full = precision_recall(full, labels, depths, FusionConfig().stride)
    assert p_full >= 0.99 and p_cut >= 0.99  # no wall, floor or table point joins the person
    assert r_full > 0.99 and r_cut < 0.98  # the legs are a few per cent of both views' person pixels
    assert np.sum(full.points[:, 2] < 0.6) > 50 and not np.any(cut.points[:, 2] < 0.6)
    assert np.all(np.isin(full.camera_ids, [0, 1]))


def test_the_rescue_follows_a_person_out_of_the_common_view():
    """Someone walking sideways out of cam0's view while cam1 still sees them whole: the working
    volume (both views) holds nothing of them at the end; following the last cloud's box
    (``view_follow_s``) keeps cam1's points of the person, and only them."""
    cams = rig(2)
    path = [(1.2 + 0.04 * i, 0.6 + 0.06 * i) for i in range(11)]  # to (1.6, 1.2): 50 deg off cam0's axis
    last = {}
    for follow in (0.0, 0.5):
        fusion = Fusion(cams, FusionConfig(view_follow_s=follow))
        for i, xy in enumerate(path):
            rendered = {c.name: render(c, people=(xy,), table=False) for c in cams}
            depths = {k: v[0] for k, v in rendered.items()}
            labels = {k: v[1] for k, v in rendered.items()}
            cloud = fusion.fuse(depths, t=i / 30, seq=i, return_pixels=True)
            if i == 0:
                assert len(cloud) > 300  # in both views at the start
        last[follow] = (cloud, labels, depths)
    off, (on, labels, depths) = last[0.0][0], last[0.5]
    assert len(off) < 30  # without following: nothing (a few of cam0's edge pixels at most)
    assert len(on) > 300 and on.extra.get("followed") and np.all(on.camera_ids == on.cameras.index("cam1"))
    prec, _ = precision_recall(on, labels, depths, FusionConfig().stride)
    assert prec >= 0.99
    assert np.linalg.norm(np.median(on.points[:, :2], axis=0) - path[-1]) < 0.2


def test_the_follow_takes_no_wall_wider_or_taller_than_a_person():
    """With no person left in the common view the follow takes a cluster within the last box; a
    wall there is no person once it is wider than ``person_max_width`` or taller than
    ``person_max_height``, so the box, which each followed cloud renews, cannot creep along a wall
    frame after frame."""
    cams = rig(2)
    fusion = Fusion(cams, FusionConfig(follow_nearest=False))
    outside = []
    for i, c in enumerate(cams):
        out: list = []
        fusion.camera_points(c.name, render(c, people=(), table=False)[0], out)
        if out:
            outside.append((i, *out[0]))
    none = np.zeros((0, 3), np.float32)

    def box(half_y):  # a box against the wall at x = ROOM, behind cam0: only cam1 sees it
        lo, hi = np.array([ROOM - 0.3, -half_y, 0.1]), np.array([ROOM, half_y, 1.9])
        return lo, hi, 0.0, 0.5 * (lo + hi)

    narrow = fusion._rescue(none, outside, box(0.5))  # the largest: a wall piece 1.6 m across, taken
    assert narrow is not None and np.ptp(narrow[0][:, 1]) < 1.7 and np.ptp(narrow[0][:, 2]) > 2.4
    assert fusion._rescue(none, outside, box(1.0)) is None  # 2.6 m across: not a person
    # follow_nearest (the default): the piece is taller than anyone (the rescue looks up to 1 m
    # above the box), and no cluster there is the person
    assert Fusion(cams, FusionConfig())._rescue(none, outside, box(0.5)) is None


def test_the_rescue_adds_nothing_when_every_camera_sees_the_person(scene2):
    cams, depths, _ = scene2
    on = Fusion(cams, FusionConfig()).fuse(depths)
    off = Fusion(cams, FusionConfig(view_rescue=0.0)).fuse(depths)
    assert "rescued" not in on.extra and np.array_equal(on.points, off.points)


def test_floor_fit_crops_a_floor_that_is_not_at_z0():
    """The rig's calibration puts the floor 5 cm too high (cameras 5 cm higher than they are):
    cropping at z = 0.04 leaves the whole floor, which swallows the person; the fitted floor
    plane is cropped instead (``fusion.floor_fit``), from the group after the first fit on."""
    from dataclasses import replace

    rng = np.random.default_rng(4)
    true = rig(2)
    rendered = {c.name: render(c, table=False, noise=0.0015, rng=rng) for c in true}
    raised = []
    for c in true:
        T = c.T_world_camera.copy()
        T[2, 3] += 0.05
        raised.append(replace(c, T_world_camera=T))
    depths = {k: v[0] for k, v in rendered.items()}
    labels = {k: v[1] for k, v in rendered.items()}
    off = Fusion(raised, FusionConfig(floor_fit=False, cluster_above=0.0))
    cloud = off.fuse(depths, return_pixels=True)
    precision_off, _ = precision_recall(cloud, labels, depths, off.config.stride)
    assert precision_off < 0.5  # the floor came along with the person
    # clustered above the band, the floor 5 cm up no longer swallows the person either: only the
    # floor within two cells of the feet comes along
    above = precision_recall(Fusion(raised, FusionConfig(floor_fit=False)).fuse(depths, return_pixels=True),
                             labels, depths, off.config.stride)  # fmt: skip
    assert above[0] > 0.85 and above[1] > 0.95, above
    on = Fusion(raised, FusionConfig())
    on.fuse(depths)  # the first group fits the floor
    assert on.floor_fits == 1
    assert on.floor_n @ [0.0, 0.0, 1.0] > np.cos(np.radians(0.5))
    assert on.floor_d == pytest.approx(-0.05, abs=0.01)  # height above the floor = z - 0.05
    cloud = on.fuse(depths, return_pixels=True)
    precision, recall = precision_recall(cloud, labels, depths, on.config.stride)
    assert precision > 0.95 and recall > 0.9
    # a "floor" further from z = 0 than floor_fit_max_shift is not taken
    far = Fusion(raised, FusionConfig(floor_fit_max_shift=0.02))
    far.fuse(depths)
    assert far.floor_fits == 0 and far.floor_d == 0.0
    with pytest.raises(ValueError, match="floor_fit_every"):
        FusionConfig(floor_fit_every=0)


# ----------------------------------------------------------------------------- still release
def _still_and_mover(cams, cfg, seconds=3.0, mover=True, first="still"):
    """Fuse ``seconds`` at 10 Hz of a figure standing still at (0, -0.8) and, with ``mover``, one
    walking along y = 0.9 at 0.5 m/s; ``first``: the figure the fusion starts on. Returns the fusion and, per group, the
    y of the cloud's mean (which figure was sent first; nan: an empty cloud)."""
    def at(t):
        return [(0.0, -0.8)] + ([(-0.9 + 0.5 * t, 0.9)] if mover else [])

    fusion, _, ys = _confirm_run(cams, cfg, at, (0.0, -0.8) if first == "still" else (-0.9, 0.9), seconds)
    return fusion, ys


def test_a_still_cluster_sent_first_is_let_go_for_one_that_moves():
    """fusion.still_release: the figure standing still that the fusion started on has not moved
    once the map settled (still_after_s + still_settle_s, 0.7 s) and for still_window_s (0.3 s)
    after: it is let go, becomes static scene, and the walking figure is sent first from then
    on; switched off, the still figure keeps the cloud. With the times of an earlier default
    (1.0, 0.5, 0.5 s) the same happens a second later."""
    cams = rig(2)
    for cfg in (FusionConfig(), FusionConfig(still_after_s=1.0, still_settle_s=0.5, still_window_s=0.5)):
        fusion, ys = _still_and_mover(cams, cfg)
        assert fusion.released == 1
        due = round(10 * (cfg.still_after_s + cfg.still_settle_s + cfg.still_window_s))  # groups at 10 Hz
        assert due >= 10 and np.all(np.abs(ys[:due - 1] + 0.8) < 0.15), ys  # before: the still figure
        switch = int(np.argmax(np.abs(ys - 0.9) < 0.15))
        assert due - 1 <= switch <= due + 3 and np.all(np.abs(ys[switch:] - 0.9) < 0.15), (cfg, ys)
    assert fusion.static.lookup(np.array([[0.17, -0.8, 1.2], [-0.17, -0.8, 1.2]]), 3.5).all()  # scene now
    off, ys_off = _still_and_mover(cams, FusionConfig(still_release=False))
    assert off.released == 0 and off.still is None and np.all(np.abs(ys_off + 0.8) < 0.15)


def test_a_still_cluster_is_kept_with_nobody_moving_and_a_moving_one_is_never_let_go():
    cams = rig(2)
    alone, ys = _still_and_mover(cams, FusionConfig(), mover=False)  # someone standing still: stays
    assert alone.released == 0 and np.all(np.abs(ys + 0.8) < 0.15)
    walker, ys = _still_and_mover(cams, FusionConfig(), first="mover")  # the one sent first moves
    assert walker.released == 0 and np.all(np.abs(ys - 0.9) < 0.15)


def test_a_cluster_let_go_marks_the_voxels_round_it_with_still_grow():
    """StaticMap.mark(grow=k): the voxels of the points and those up to k cells round them are
    static (a later frame's noise puts the same shelf's points into the neighbouring voxels);
    grow=0 marks the points' own voxels only."""
    from mdcad.fusion.static import StaticMap

    p = np.array([[1.025, 0.525, 1.025]])  # the middle of voxel (20, 10, 20)
    near = p + [[0.05, 0.0, 0.0], [0.0, -0.05, 0.05], [0.05, 0.05, 0.05]]  # one cell away
    far = p + [[0.10, 0.0, 0.0], [0.0, 0.0, -0.10]]  # two cells away
    own = StaticMap(0.05, hold_s=10.0)
    own.mark(p, 0.0)
    assert own.lookup(p, 1.0).all() and not own.lookup(near, 1.0).any()
    grown = StaticMap(0.05, hold_s=10.0)
    grown.mark(p, 0.0, grow=1)
    assert grown.lookup(p, 1.0).all() and grown.lookup(near, 1.0).all() and not grown.lookup(far, 1.0).any()
    assert not grown.lookup(near, 10.5).any()  # held for hold_s only


def _confirm_run(cams, cfg, people_at, first_xy, seconds=2.0):
    """Fuse ``seconds`` at 10 Hz of the figures ``people_at(t)`` with the fusion started on the
    one at ``first_xy``; returns the fusion and, per group, whether the cloud was sent
    ``unconfirmed`` and the y of its mean (which figure was sent first; nan: an empty cloud)."""
    fusion = Fusion(cams, cfg)
    fusion.previous = np.array([*first_xy, 1.0])
    flags, ys = [], []
    for i in range(int(seconds * 10)):
        t = i / 10
        depths = {c.name: render(c, people=people_at(t), table=False)[0] for c in cams}
        cloud = fusion.fuse(depths, t=t, seq=i)
        flags.append(bool(cloud.extra.get("unconfirmed")))
        ys.append(float(cloud.points[:, 1].mean()) if len(cloud.points) else float("nan"))
    return fusion, np.array(flags), np.array(ys)


def test_a_still_cluster_sent_first_is_unconfirmed_while_another_moves():
    """fusion.confirm_moves: the figure standing still that the fusion started on has not moved
    while another walks: its groups go out ``unconfirmed`` from the fourth group on (the
    cameras' depths compared are three groups apart; the still watch reads moving shares from
    the start: what was there in its first 0.1 s, ``still_from_start_s``, has not moved)
    until the still release lets it go for the walker (1.0 s); the walker, sent first from
    then on, moves in its first groups and is confirmed (the walker was counted from its first
    sight, as a cluster not sent first). Off (``confirm_moves: 0``; on by default, 2), nothing
    is flagged and the clouds are the same."""
    cams = rig(2)
    at = lambda t: [(0.0, -0.8), (-0.9 + 0.5 * t, 0.9)]  # noqa: E731
    on, flags, ys = _confirm_run(cams, FusionConfig(confirm_moves=2), at, (0.0, -0.8))
    assert on.released == 1
    switch = int(np.argmax(np.abs(ys - 0.9) < 0.15))
    assert 9 <= switch <= 13, ys
    assert flags[3:switch].all() and not flags[:3].any(), flags
    assert not flags[switch + 2:].any(), flags  # the walker moved in its first two groups
    assert on.unconfirmed == int(flags.sum())
    assert FusionConfig().confirm_moves == 2  # on by default
    off, flags_off, ys_off = _confirm_run(cams, FusionConfig(confirm_moves=0), at, (0.0, -0.8))
    assert not flags_off.any() and np.array_equal(np.isnan(ys), np.isnan(ys_off))
    assert np.allclose(ys, ys_off, equal_nan=True)  # the still watch's reading from the start changes no cloud


def test_nothing_is_unconfirmed_where_nothing_else_moves_or_the_one_sent_first_moves():
    """A figure standing still alone (a frame shown again and again, a mannequin: motion cannot
    tell) is never held back; a walker sent first beside a still figure is confirmed by its own
    motion before anything else moves."""
    cams = rig(2)
    cfg = FusionConfig(confirm_moves=2)
    _, alone, _ = _confirm_run(cams, cfg, lambda t: [(0.0, -0.8)], (0.0, -0.8))
    assert not alone.any()
    _, walker, ys = _confirm_run(cams, cfg, lambda t: [(0.0, -0.8), (-0.9 + 0.5 * t, 0.9)], (-0.9, 0.9))
    assert not walker.any() and np.all(np.abs(ys - 0.9) < 0.15)


def test_motion_outside_the_common_view_holds_a_still_cluster_back():
    """Someone walking where only cam1 sees them (outside the common view, never a cluster
    there) while the fusion sends a still figure: their changed readings (``confirm_motion_px``,
    depths three groups apart) are enough; with the walker standing still instead, nothing is
    flagged."""
    cams = rig(2)
    cfg = FusionConfig(confirm_moves=2, view_follow_s=0.0)
    walking = lambda t: [(0.0, -0.8), (1.9 + 0.1 * t, 0.9 + 0.5 * t)]  # noqa: E731
    _, flags, ys = _confirm_run(cams, cfg, walking, (0.0, -0.8), seconds=1.0)
    assert np.all(np.abs(ys + 0.8) < 0.15), ys  # the still figure is the cloud throughout
    assert flags[3:].all() and not flags[:3].any(), flags
    standing = lambda t: [(0.0, -0.8), (1.9, 0.9)]  # noqa: E731
    _, flags, _ = _confirm_run(cams, cfg, standing, (0.0, -0.8), seconds=1.0)
    assert not flags.any()


def test_the_still_watch_reads_what_was_there_from_its_start_as_settled():
    """StaticMap(from_start_s): a voxel whose run began within from_start_s of the first update
    is steady at once; one first seen later only after after_s; reset() starts again."""
    from mdcad.fusion.static import StaticMap

    a, b = np.array([[1.025, 0.525, 1.025]]), np.array([[2.025, 0.525, 1.025]])
    m = StaticMap(0.05, after_s=0.5, gap_s=1.0, hold_s=0.0, from_start_s=0.1)
    m.update(a, 0.0)
    assert m.lookup(a, 0.0).all()
    m.update(np.r_[a, b], 0.2)
    assert m.lookup(a, 0.2).all() and not m.lookup(b, 0.2).any()
    m.update(np.r_[a, b], 0.75)
    assert m.lookup(b, 0.75).all()
    plain = StaticMap(0.05, after_s=0.5, gap_s=1.0, hold_s=0.0)
    plain.update(a, 0.0)
    assert not plain.lookup(a, 0.0).any()
    m.reset()
    m.update(b, 5.0)
    assert m.start == 5.0 and m.lookup(b, 5.0).all()


@pytest.mark.parametrize("key,value", [("still_release", "yes"), ("still_window_s", -1.0), ("still_max", 1.5),
                                       ("moving_min", -0.1), ("still_after_s", 0.0), ("still_settle_s", -0.1),
                                       ("still_grow", -1), ("still_grow", 1.5), ("confirm_moves", -1),
                                       ("confirm_moves", 1.5), ("confirm_motion_px", -5),
                                       ("confirm_motion_s", 0.0), ("still_from_start_s", -0.1)])
def test_still_release_config_is_checked(key, value):
    with pytest.raises(ValueError, match=f"fusion.{key}"):
        FusionConfig(**{key: value})


def test_clusters_above_the_floor_band_separate_what_floor_noise_joins():
    """Two people 1.2 m apart on a floor whose noise reaches 0.08 m above the crop: clustered as
    they are, the band joins them into one; clustered above 0.10 m, they are two, their feet
    (0.02-0.10 m, under their legs) go with them, and the band's points far from both are -1."""
    rng = np.random.default_rng(7)
    people = [rng.uniform([x - 0.15, -0.15, 0.10], [x + 0.15, 0.15, 1.7], (1500, 3)) for x in (-0.6, 0.6)]
    feet = [rng.uniform([x - 0.12, -0.12, 0.02], [x + 0.12, 0.12, 0.10], (150, 3)) for x in (-0.6, 0.6)]
    band = rng.uniform([-1.5, -1.0, 0.0], [1.5, 1.0, 0.08], (6000, 3))
    pts = np.concatenate([*people, *feet, band])
    heights = pts[:, 2]
    labels, count = euclidean_clusters(pts, 0.05, 1)
    assert labels[0] == labels[1500] and labels[0] == labels[3000]  # one cluster through the band
    labels, count = clusters_above(pts, heights, 0.05, 0.10)
    a, b = labels[0], labels[1500]
    assert a >= 0 and b >= 0 and a != b
    assert np.all(labels[:1500] == a) and np.all(labels[1500:3000] == b)
    assert np.mean(labels[3000:3150] == a) > 0.9 and np.mean(labels[3150:3300] == b) > 0.9  # the feet
    far = np.abs(np.abs(band[:, 0]) - 0.6) > 0.35
    assert np.all(labels[3300:][far] == -1)
    same, n = clusters_above(pts, heights, 0.05, 0.0)  # off: the points as they are
    assert np.array_equal(same, euclidean_clusters(pts, 0.05, 1)[0])
    with pytest.raises(ValueError, match="cluster_above"):
        FusionConfig(cluster_above=-0.1)


# ----------------------------------------------------------------------------- hold
def _leaves_and_other(cams, cfg, back_at=None, reset_at=None):
    """10 Hz: a figure at (0, -0.8) for 0.5 s, then gone (out of the common view) while another
    stands at (0.6, 0.9), 1.8 m away; with ``back_at`` (s) the first is back from then on.
    ``reset_at``: the group at which ``Fusion.reset`` is called (the daemon's track lost).
    Returns the fusion and, per group, the y of the cloud's mean (NaN: an empty cloud) and
    whether the group was held."""
    fusion = Fusion(cams, cfg)
    ys, held = [], []
    for i in range(20):
        t = i / 10
        people = [(0.6, 0.9)] if i >= 5 else [(0.0, -0.8)]
        if back_at is not None and t >= back_at - 1e-9:
            people.append((0.0, -0.8))
        if reset_at == i:
            fusion.reset()
        depths = {c.name: render(c, people=people, table=False)[0] for c in cams}
        cloud = fusion.fuse(depths, t=t, seq=i)
        ys.append(float(cloud.points[:, 1].mean()) if len(cloud.points) else float("nan"))
        held.append(bool(cloud.extra.get("held")))
    return fusion, np.array(ys), np.array(held)


def test_hold_takes_no_other_cluster_for_the_person_for_hold_s():
    """fusion.hold_s: the person sent first vanishes (t = 0.5 s) and the only person-shaped
    cluster left is 1.8 m away (beyond search_radius). Off (0), the other is sent from the next
    group on; with 0.5 s (the default is 2.0 s), the groups up to 0.5 s after the last that had
    the person (t = 0.4) send no cluster, and from t = 1.0 the other is taken. A reset (the
    daemon's lost track) inside the hold does not end it."""
    cams = rig(2)
    off, ys, held = _leaves_and_other(cams, FusionConfig(hold_s=0.0))
    assert np.all(np.abs(ys[:5] + 0.8) < 0.15) and np.all(np.abs(ys[5:] - 0.9) < 0.15), ys
    assert not held.any() and off.held == 0
    for reset_at in (None, 6):
        on, ys, held = _leaves_and_other(cams, FusionConfig(hold_s=0.5), reset_at=reset_at)
        assert np.all(np.abs(ys[:5] + 0.8) < 0.15), ys
        assert np.all(np.isnan(ys[5:10])) and held[5:10].all() and on.held == 5, (ys, held)
        assert np.all(np.abs(ys[10:] - 0.9) < 0.15) and not held[10:].any(), ys


def test_a_person_back_within_the_hold_is_taken_again():
    cams = rig(2)
    fusion, ys, held = _leaves_and_other(cams, FusionConfig(hold_s=1.0), back_at=0.8)
    assert np.all(np.isnan(ys[5:8])) and held[5:8].all()
    assert np.all(np.abs(ys[8:] + 0.8) < 0.15), ys  # the person again, not the other
    assert fusion.held == 3


@pytest.mark.parametrize("value", [-0.5, float("nan"), "1"])
def test_hold_config_is_checked(value):
    with pytest.raises(ValueError, match="fusion.hold_s"):
        FusionConfig(hold_s=value)


def test_segment_distance():
    from mdcad.fusion.segmentation import segment_distance

    assert segment_distance([0.5, 1.0], [0, 0], [1, 0]) == pytest.approx(1.0)
    assert segment_distance([2.0, 0.0], [0, 0], [1, 0]) == pytest.approx(1.0)  # beyond the end
    assert segment_distance([-3.0, 4.0], [0, 0], [1, 0]) == pytest.approx(5.0)  # before the start
    assert segment_distance([3.0, 4.0], [0, 0], [0, 0]) == pytest.approx(5.0)  # a point


def test_search_motion_takes_a_walker_back_where_their_speed_put_them():
    """A figure walks along y = -0.8 at 1 m/s (10 Hz), is hidden from t = 0.5 to 0.9 s and is
    back at t = 1.0 s, 0.6 m on from where it was last seen: beyond search_radius (0.5 m) of
    that position, so without fusion.search_motion it is held (hold_s) and then taken afresh
    as the largest cluster; with it, the search reaches along the walk and takes it back at
    once. A figure standing 1.7 m away is never taken."""
    cams = rig(2)

    def run(motion):
        fusion = Fusion(cams, FusionConfig(hold_s=1.0, search_radius=0.5, search_motion=motion))
        xs, held = [], []
        for i in range(16):
            t = i / 10
            people = [(-0.5, 0.9)]
            if not 5 <= i <= 9:
                people.insert(0, (-0.9 + 1.0 * t, -0.8))
            depths = {c.name: render(c, people=people, table=False)[0] for c in cams}
            fusion.previous = np.array([-0.9, -0.8, 1.0]) if i == 0 else fusion.previous
            cloud = fusion.fuse(depths, t=t, seq=i)
            xs.append(float(cloud.points[:, 0].mean()) if len(cloud.points) else float("nan"))
            held.append(bool(cloud.extra.get("held")))
        return np.array(xs), np.array(held), fusion

    xs, held, fusion = run(True)
    walker = -0.9 + 0.1 * np.arange(16)
    assert np.all(np.abs(xs[:5] - walker[:5]) < 0.12) and held[5:10].all(), (xs, held)
    assert np.all(np.abs(xs[10:] - walker[10:]) < 0.12) and not held[10:].any(), xs
    assert 0.7 < np.hypot(*fusion._velocity) < 1.3
    xs, held, _ = run(False)
    assert held[5:15].all() and np.all(np.isnan(xs[10:15])), (xs, held)  # held until 1.4 s


@pytest.mark.parametrize("key,value", [("search_motion", 1), ("search_max_speed", 0.0),
                                       ("search_max_speed", -1.0)])
def test_search_motion_config_is_checked(key, value):
    with pytest.raises(ValueError, match=f"fusion.{key}"):
        FusionConfig(**{key: value})


def test_a_cluster_taken_afresh_is_flagged_new_person():
    """extra["new_person"] marks the group whose cloud is another cluster than the one sent
    before (tracker.new_person): the group in which a still cluster is let go for one that
    moves, and the first group after the hold in which another person is taken; no group of a
    cluster that goes on, and not the very first (nothing was sent before)."""
    cams = rig(2)
    fusion = Fusion(cams, FusionConfig())
    fusion.previous = np.array([0.0, -0.8, 1.0])
    flags = []
    for i in range(20):
        t = i / 10
        depths = {c.name: render(c, people=[(0.0, -0.8), (-0.9 + 0.5 * t, 0.9)], table=False)[0] for c in cams}
        flags.append(bool(fusion.fuse(depths, t=t, seq=i).extra.get("new_person")))
    assert fusion.released == 1 and sum(flags) == 1, flags
    fusion = Fusion(cams, FusionConfig(hold_s=0.5))
    flags = []
    for i in range(15):
        t = i / 10
        people = [(0.6, 0.9)] if i >= 5 else [(0.0, -0.8)]
        depths = {c.name: render(c, people=people, table=False)[0] for c in cams}
        flags.append(bool(fusion.fuse(depths, t=t, seq=i).extra.get("new_person")))
    assert flags == [False] * 10 + [True] + [False] * 4, flags  # t = 1.0: the other, after the hold


def test_follow_takes_the_cluster_nearest_the_last_cloud_not_the_largest(scene2):
    """Out of the common view (no person's points left there) the rescue's cluster nearest the
    last cloud is the person: a shelf the person walks past has more points, a wall's strip
    within the box is taller than anyone, a leg cut off reaches too low (``follow_nearest``)."""
    cams, _, _ = scene2
    rng = np.random.default_rng(11)
    person = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 1.75], (1500, 3)) + [1.5, 1.4, 0]
    shelf = rng.uniform([-0.2, -0.3, 0.0], [0.2, 0.3, 1.9], (4000, 3)) + [2.3, 1.4, 0]
    wall = rng.uniform([-0.01, -0.4, 0.0], [0.01, 0.4, 2.8], (6000, 3)) + [1.0, 1.4, 0]
    leg = rng.uniform([-0.06, -0.06, 0.0], [0.06, 0.06, 0.5], (60, 3)) + [1.45, 1.95, 0]
    cand = np.concatenate([shelf, wall, person, leg]).astype(np.float32)
    labels, count = euclidean_clusters(cand, 0.1, 1)
    assert count == 4
    last = (np.array([1.2, 1.1, 0.0]), np.array([1.6, 1.5, 1.7]), 0.0, np.array([1.45, 1.35, 0.9]))
    mask = Fusion(cams, FusionConfig())._followed_cluster(cand, labels, count, last)
    assert mask is not None and mask.sum() == 1500
    np.testing.assert_allclose(cand[mask].mean(axis=0)[:2], [1.5, 1.4], atol=0.05)
    # the previous rule: the largest cluster, and none when it is wider than a person
    old = Fusion(cams, FusionConfig(follow_nearest=False))
    largest = old._followed_cluster(cand, labels, count, last)
    assert largest is not None and largest.sum() == 6000  # the wall's strip, taken for the person
    only_person_and_shelf = np.concatenate([shelf, person]).astype(np.float32)
    labels2, count2 = euclidean_clusters(only_person_and_shelf, 0.1, 1)
    got = old._followed_cluster(only_person_and_shelf, labels2, count2, last)
    assert got is not None and got.sum() == 4000  # the shelf
    with pytest.raises(ValueError, match="fusion.follow_nearest"):
        FusionConfig(follow_nearest=1)
    # a cluster beyond search_radius + search_max_speed x the time since the last cloud is
    # someone else (a passer-by), even when it is the only one
    far = (person + [1.0, 0.0, 0.0]).astype(np.float32)
    lf, cf = euclidean_clusters(far, 0.1, 1)
    assert Fusion(cams, FusionConfig())._followed_cluster(far, lf, cf, last, t=0.1) is None  # 1 m > 0.9
    assert Fusion(cams, FusionConfig())._followed_cluster(far, lf, cf, last, t=0.2).sum() == 1500  # < 1.3


