"""Person-shaped clusters beside the one sent first (fusion.candidates, tracker.candidates): the
tracker initialises on each and keeps the one whose fit explains the most points, follows the one nearest its track, and
tells the fusion (on_follow); off, the cloud sent first alone is tracked."""

import numpy as np
from tracking_helpers import CAMS, DIMS, cfg, cloud, marker_error, pose_a

from mdcad.fusion.cloud import PointCloud
from mdcad.tracker.tracker import Tracker


def _shelf(offset=(-1.6, 1.2, 0.0), n=2500, seed=0):
    """A shelf: the faces of a 1.0 x 0.4 x 1.9 m box, as two opposed cameras see it."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([0.0, 0.0, 0.05]), np.array([1.0, 0.4, 1.9])
    p = rng.uniform(lo, hi, (n, 3))
    face = rng.integers(0, 4, n)
    p[face == 0, 1], p[face == 1, 1] = lo[1], hi[1]
    p[face == 2, 0], p[face == 3, 0] = lo[0], hi[0]
    return (p + offset).astype(np.float32)


def _scene(x, seq=0, t=0.0, person_first=False, candidates=True):
    """The shelf sent first and the person as a candidate (or the other way round)."""
    person = cloud(x, seq, t).points
    shelf = _shelf()
    first, other = (person, shelf) if person_first else (shelf, person)
    extra = {}
    if candidates:
        extra["candidates"] = [{"centroid": other.mean(0), "points": other, "static": None}]
    return PointCloud(first, np.zeros(len(first), np.uint8), t=t, seq=seq, extra=extra)


def test_initialises_on_the_best_explained_cluster_and_tells_the_fusion():
    x = pose_a()
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    followed = []
    tr.on_follow = followed.append
    pose = tr.step(_scene(x))
    assert not pose.lost and pose.score > 0.6
    assert np.median(marker_error(pose, x)) < 0.1  # the person, not the shelf
    assert len(followed) == 1 and np.hypot(*(followed[0][:2] - x[:2])) < 0.3
    assert tr.candidate_switches == 1 and tr.comparison_searches == 1 and tr.initialisations == 1


def test_switched_off_the_cloud_sent_first_is_tracked():
    x = pose_a()
    tr = Tracker(cfg(candidates=False), CAMS, subject=DIMS)
    followed = []
    tr.on_follow = followed.append
    pose = tr.step(_scene(x))
    assert followed == [] and tr.comparison_searches == 0
    assert np.median(marker_error(pose, x)) > 0.5  # the body was fitted into the shelf


def test_a_person_sent_first_is_kept_and_the_track_is_that_of_the_person_alone():
    """tracker.compare: points (the default) searches the shelf too and keeps the person, whose
    track is the one its search alone gives (the random state restored, the search repeated);
    fraction, the rule before it, does not compare a first cloud that is explained."""
    x = pose_a()
    b = Tracker(cfg(), CAMS, subject=DIMS)
    pb = b.step(_scene(x, person_first=True, candidates=False))
    for compare, searches in (("points", 2), ("fraction", 0)):
        a = Tracker(cfg(compare=compare), CAMS, subject=DIMS)
        pa = a.step(_scene(x, person_first=True))
        assert a.candidate_switches == 0 and a.comparison_searches == searches, compare
        np.testing.assert_array_equal(pa.dof, pb.dof)


def test_the_cluster_whose_fit_explains_most_points_is_kept():
    """A thin pole sent first (0.1 m across, 1.0 m tall) is explained as well as a person by its
    fraction, by a limb: by the points explained the person is kept; by the fraction (only
    compared below lost_score) the pole is."""
    x = pose_a()
    rng = np.random.default_rng(2)
    a = rng.uniform(0, 2 * np.pi, 150)
    pole = np.stack([0.05 * np.cos(a) + 1.5, 0.05 * np.sin(a) - 1.0, rng.uniform(0.05, 1.0, 150)], 1)
    pole = pole.astype(np.float32)
    person = cloud(x).points
    extra = {"candidates": [{"centroid": person.mean(0), "points": person, "static": None}]}
    out = {}
    for compare in ("points", "fraction"):
        tr = Tracker(cfg(compare=compare), CAMS, subject=DIMS)
        pose = tr.step(PointCloud(pole, np.zeros(len(pole), np.uint8), t=0.0, extra=dict(extra)))
        out[compare] = (float(np.median(marker_error(pose, x))), tr.candidate_switches)
    assert out["points"][0] < 0.1 and out["points"][1] == 1, out
    assert out["fraction"][0] > 0.5 and out["fraction"][1] == 0, out


def test_a_lost_comparison_leaves_the_track_of_the_first_cluster_alone():
    """A first cluster explained too little, a candidate explained less: the first is kept, and
    its track is the one its search alone gives (the random state restored, the search repeated)."""
    x = pose_a()
    person = cloud(x).points
    half = person[person[:, 2] > 1.0]  # an upper body: explained less than lost_score
    junk = _shelf(n=1500)
    a = Tracker(cfg(lost_score=0.99), CAMS, subject=DIMS)
    b = Tracker(cfg(lost_score=0.99, candidates=False), CAMS, subject=DIMS)
    extra = {"candidates": [{"centroid": junk.mean(0), "points": junk, "static": None}]}
    pa = a.step(PointCloud(half, np.zeros(len(half), np.uint8), t=0.0, extra=extra))
    pb = b.step(PointCloud(half, np.zeros(len(half), np.uint8), t=0.0))
    assert a.candidate_switches == 0 and a.comparison_searches == 2  # the shelf's search, the repeat
    np.testing.assert_array_equal(pa.dof, pb.dof)


def test_while_tracking_the_cluster_nearest_the_track_is_followed():
    x = pose_a()
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    followed = []
    tr.on_follow = followed.append
    tr.step(_scene(x, person_first=True))
    assert followed == []
    # the fusion now sends the shelf first (it was nearer its last position): the track stays
    pose = tr.step(_scene(x, seq=1, t=1 / 30))
    assert not pose.lost and np.median(marker_error(pose, x)) < 0.1
    assert len(followed) == 1


def test_config_checks():
    import pytest

    with pytest.raises(ValueError, match="candidate_switch"):
        cfg(candidate_switch=-1.0)
    with pytest.raises(ValueError, match="tracker.compare must be 'points' or 'fraction'"):
        cfg(compare="size")
    with pytest.raises(ValueError, match="candidates"):
        cfg(candidates="yes")
