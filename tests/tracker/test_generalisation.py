"""The tracker's generalisation mechanisms through its frame step: the clutter term for points of
the static scene (tracker.clutter) and the body fit (tracker.body_fit), each on and off."""

import numpy as np
from tracking_helpers import CAMS, DIMS, cfg, cloud, pose_a

from mdcad.fusion.cloud import PointCloud
from mdcad.likelihood.reference import NumpyLikelihood
from mdcad.model.subject import RATIOS
from mdcad.tracker.bodyfit import TRUNK_WIDTH_RATIO, BodyFitConfig
from mdcad.tracker.config import ClutterConfig
from mdcad.tracker.tracker import Tracker


class Spy(NumpyLikelihood):
    """The reference likelihood, remembering the floors of each frame's set_points."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.floors = []

    def set_points(self, points, clutter_cost=None):
        self.floors.append(None if clutter_cost is None else np.asarray(clutter_cost).copy())
        super().set_points(points, clutter_cost)


def _with_static(c: PointCloud, frac=0.2, seed=0) -> PointCloud:
    static = np.random.default_rng(seed).random(len(c.points)) < frac
    return PointCloud(c.points, c.camera_ids, c.t, c.seq, static=static)


def _tracker(config, subject=DIMS):
    from mdcad.model.shape import ShapeModel

    spy = Spy(ShapeModel.from_dimensions(DIMS))
    return Tracker(config, CAMS, subject=subject, likelihood=spy), spy


def test_static_points_get_the_clutter_floor_and_leave_the_explained_fraction():
    c = _with_static(cloud(pose_a()))
    tr, spy = _tracker(cfg(particles=60, init_layers=2, layers=1, max_points=10**6,
                           clutter=ClutterConfig(static_cost=0.05)))  # fmt: skip
    est = tr.estimate(c)
    floors = spy.floors[-1]
    assert floors is not None and len(floors) == len(c.points)
    assert np.array_equal(floors == np.float32(0.05), c.static)  # every point kept (max_points)
    assert np.all(floors[~c.static] == 1.0)
    # the explained fraction is over the person's points: the static ones do not count
    ok = tr.filter.costs(W=tr.h.W).min(axis=0) < 1.0
    assert est.score == float(np.mean(ok[~c.static]))
    tr.finish()


def test_clutter_off_or_no_static_marks_score_plainly():
    c = _with_static(cloud(pose_a()))
    tr, spy = _tracker(cfg(particles=60, init_layers=2, layers=1, clutter=ClutterConfig(enabled=False)))
    tr.step(c)
    assert spy.floors == [None]
    tr2, spy2 = _tracker(cfg(particles=60, init_layers=2, layers=1))
    tr2.step(cloud(pose_a()))  # a cloud without static marks
    assert spy2.floors == [None] and tr2.filter.static is None


def test_body_fit_tracks_with_the_trunk_of_the_population_prior_and_off_with_the_subjects():
    narrow = type(DIMS)(**{**DIMS.as_dict(), "shoulder_width": 0.13 * DIMS.height})
    on, _ = _tracker(cfg(particles=40, init_layers=1, layers=1, body_fit=BodyFitConfig(enabled=True)),
                     subject=narrow)  # fmt: skip
    assert on.bodyfit is not None
    assert on.shape.parts[0].b_left == TRUNK_WIDTH_RATIO * RATIOS["shoulder_width"] * DIMS.height
    assert on.dims == narrow  # the joints are the subject's
    off, _ = _tracker(cfg(particles=40, init_layers=1, layers=1), subject=narrow)  # off by default
    assert off.bodyfit is None
    assert off.shape.parts[0].b_left == TRUNK_WIDTH_RATIO * narrow.shoulder_width


def test_body_fit_moves_the_trunk_towards_the_cloud_while_tracking():
    """The cloud is the model's own surface at the standard width; the track starts from a
    trunk 20 % narrower (bound and prior moved there) and the fit widens it."""
    bf = BodyFitConfig(enabled=True, every=1, update_every=2)
    tr, _ = _tracker(cfg(particles=120, init_layers=3, layers=2, body_fit=bf))
    tr.bodyfit.mu["trunk_width"] *= 0.8
    tr.bodyfit.value["trunk_width"] *= 0.8
    tr.bodyfit.s["trunk_width"] = 1.0  # a flat prior: the cloud decides
    tr.filter.set_dims(tr.bodyfit.dims, tr.bodyfit.shape())
    start = tr.shape.parts[0].b_left
    x = pose_a()
    for i in range(14):
        tr.step(cloud(x, seq=i, t=i / 30))
    assert tr.bodyfit.updates >= 2 and "fit" in tr.body_report
    assert tr.shape.parts[0].b_left > start * 1.05


def _near_and_far_cloud():
    """9000 points 1 m from camera 0 and 250 points 6 m from camera 1 (a person next to one camera
    of the rig, the other camera across the room)."""
    rng = np.random.default_rng(5)
    p0, p1 = CAMS[0].position, CAMS[1].position
    near = p0 + (rng.normal(size=(9000, 3)) * 0.05 + (1.0, 0, 0)) @ np.eye(3)
    far = p1 + rng.normal(size=(250, 3)) * 0.05
    far = p1 + (far - p1) / np.linalg.norm(far - p1, axis=1, keepdims=True) * 6.0
    pts = np.vstack([near, far]).astype(np.float32)
    ids = np.r_[np.zeros(9000, np.uint8), np.ones(250, np.uint8)]
    return PointCloud(pts, ids, t=0.0, cameras=(CAMS[0].name, CAMS[1].name))


def test_thinning_by_area_keeps_the_far_cameras_points():
    c = _near_and_far_cloud()
    kept = {}
    for on in (False, True):
        tr, _ = _tracker(cfg(max_points=2500, thin_by_area=on))
        pts, _ = tr._thin(c.points, None, np.random.default_rng(0), c.camera_ids, c.cameras)
        assert len(pts) == 2500 and len(np.unique(pts, axis=0)) == 2500  # without replacement
        far = np.linalg.norm(pts - CAMS[0].position, axis=1) > 2.0  # not the near cluster
        kept[on] = int(far.sum())
    # uniformly, the far camera keeps its share of the count (250 x 2500 / 9250 ~ 68); by area
    # (weights 36 to 1), nearly all of its 250
    assert 40 < kept[False] < 100
    assert kept[True] > 200
    # without camera ids, the nearest camera stands in for each point's own: the same here
    tr, _ = _tracker(cfg(max_points=2500, thin_by_area=True))
    pts, _ = tr._thin(c.points, None, np.random.default_rng(0))
    assert int((np.linalg.norm(pts - CAMS[0].position, axis=1) > 2.0).sum()) > 200


def test_thinning_by_area_off_or_below_max_points_takes_every_point_alike():
    c = _near_and_far_cloud()
    a, _ = _tracker(cfg(max_points=2500))
    b, _ = _tracker(cfg(max_points=2500, thin_by_area=False))
    pa, _ = a._thin(c.points, None, np.random.default_rng(1), c.camera_ids, c.cameras)
    pb, _ = b._thin(c.points, None, np.random.default_rng(1))
    np.testing.assert_array_equal(pa, pb)
    t, _ = _tracker(cfg(max_points=20000, thin_by_area=True))
    pt, _ = t._thin(c.points, None, np.random.default_rng(1), c.camera_ids, c.cameras)
    np.testing.assert_array_equal(pt, c.points)


def test_thinning_by_area_with_ids_beyond_the_names_falls_back_to_the_nearest_camera():
    # a candidate's ids index the fusion's camera list before the cloud's own is compacted; ids
    # that the names given do not cover are not trusted
    c = _near_and_far_cloud()
    tr, _ = _tracker(cfg(max_points=2500, thin_by_area=True))
    pts, _ = tr._thin(c.points, None, np.random.default_rng(0), c.camera_ids, (CAMS[0].name,))
    assert len(pts) == 2500
    assert int((np.linalg.norm(pts - CAMS[0].position, axis=1) > 2.0).sum()) > 200
