"""The clutter term (per-point floors of eq. 8) in both likelihoods, and the static map that marks
the points it applies to (mdcad.fusion.static)."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.fusion.cloud import PointCloud
from mdcad.fusion.static import StaticMap
from mdcad.likelihood.checking import discontinuity_slack, random_problem, tolerance_nats
from mdcad.likelihood.reference import LikelihoodParams, NumpyLikelihood
from mdcad.model.shape import ShapeModel
from mdcad.model.subject import BodyDimensions

SHAPE = ShapeModel.from_dimensions(BodyDimensions.standard())
PARAMS = LikelihoodParams()
ALL = tuple(range(9))


def _floors(rng, n):
    """Most points at alpha^2, a third lower (static), some above it (clipped)."""
    f = np.full(n, PARAMS.alpha**2, np.float32)
    low = rng.random(n) < 0.33
    f[low] = rng.uniform(0.0, 0.3, int(low.sum()))
    f[rng.random(n) < 0.05] = 7.0
    return f


def test_reference_floors_are_base_costs():
    """eq. (8) floored at c_i == the minimum with a base cost c_i, subset or not."""
    rng = np.random.default_rng(1)
    points, w2p = random_problem(rng, 30, 600, SHAPE)
    floors = _floors(rng, 600)
    a, b = NumpyLikelihood(SHAPE, PARAMS), NumpyLikelihood(SHAPE, PARAMS)
    a.set_points(points, floors)
    b.set_points(points)
    clipped = np.minimum(floors, PARAMS.alpha**2)
    np.testing.assert_array_equal(a.evaluate(a.prepare(), w2p, ALL),
                                  b.evaluate(b.prepare(None, clipped), w2p, ALL))
    idx = rng.choice(600, 211, replace=False)
    base = rng.uniform(0, 1.2, 211)
    np.testing.assert_array_equal(a.evaluate(a.prepare(idx, base), w2p[:, [1, 2]], (1, 2)),
                                  b.evaluate(b.prepare(idx, np.minimum(np.minimum(base, 1.0), clipped[idx])),
                                             w2p[:, [1, 2]], (1, 2)))  # fmt: skip
    # with the floors, the particles' spread shrinks: clutter points pull less
    assert np.ptp(a.evaluate(a.prepare(), w2p, ALL)) < np.ptp(b.evaluate(b.prepare(), w2p, ALL))


def test_a_floored_point_gains_a_part_at_most_its_floor():
    points = np.array([[0.0, 0.0, 1.0]], np.float32)
    lik = NumpyLikelihood(SHAPE, PARAMS)
    far = np.tile(np.eye(4), (1, 9, 1, 1))
    far[:, :, :3, 3] = 100.0
    for c in (1.0, 0.1, 0.0):
        lik.set_points(points, np.array([c]))
        ll = lik.evaluate(lik.prepare(), far, ALL)
        assert ll[0] == pytest.approx(-c / (2 * PARAMS.sigma**2), rel=1e-6)


@pytest.mark.parametrize("bad", [np.zeros(3), np.array([0.1, np.nan, 0.2, 0.3])])
def test_floor_arguments_are_checked(bad):
    lik = NumpyLikelihood(SHAPE, PARAMS)
    with pytest.raises(ValueError, match="clutter_cost"):
        lik.set_points(np.zeros((4, 3), np.float32), bad)


@pytest.mark.opencl
def test_opencl_floors_match_the_reference(opencl_device):
    from mdcad.likelihood.opencl import OpenCLLikelihood

    cl = OpenCLLikelihood(SHAPE, PARAMS, device=opencl_device)
    ref = NumpyLikelihood(SHAPE, PARAMS)
    rng = np.random.default_rng(7)
    points, w2p = random_problem(rng, 203, 900, SHAPE)
    floors = _floors(rng, 900)
    idx = np.sort(rng.choice(900, 401, replace=False))
    base = rng.uniform(0, 1.3, 401)
    for index, b, parts in ((None, None, ALL), (idx, base, (1, 2)), (idx, None, (0, 5, 6)),
                            (None, rng.uniform(0, 1, 900), (7, 8))):
        cl.set_points(points, floors)
        ref.set_points(points, floors)
        got = cl.evaluate(cl.prepare(index, b), w2p[:, list(parts)], parts)
        want = ref.evaluate(ref.prepare(index, b), w2p[:, list(parts)], parts)
        sel = points if index is None else points[index]
        eff = np.minimum(np.full(len(sel), PARAMS.alpha**2) if b is None else np.minimum(b, 1.0),
                         np.minimum(floors, 1.0) if index is None
                         else np.minimum(floors, 1.0)[index]).astype(np.float32)  # fmt: skip
        slack = discontinuity_slack(sel, w2p[:, list(parts)], parts, SHAPE, PARAMS, eff, eps=3e-6)
        assert np.all(np.abs(got - want) - slack <= tolerance_nats(len(sel)))
        # and the same numbers as the base costs alone would give on the device
        cl.set_points(points)
        plain = cl.evaluate(cl.prepare(index, eff), w2p[:, list(parts)], parts)
        np.testing.assert_allclose(got, plain, rtol=0, atol=1e-9)
    # the limbs' and the torso's calls use the prepared floors too
    from mdcad.model.kinematics import PARTITION_PARTS, forward_kinematics, rest_pose, rigid_inverse

    x = rest_pose()
    dims = BodyDimensions.standard()
    T = forward_kinematics(x, dims).transforms[0]
    ang = x[6:10] + rng.normal(size=(64, 4)) * 0.2
    for lik in (cl, ref):
        lik.set_points(points, floors)
    got = cl.evaluate_limb(cl.prepare(idx, base), "rarm", T[0, :3, :3], T[1, :3, 3], ang, dims)
    want = ref.evaluate_limb(ref.prepare(idx, base), "rarm", T[0, :3, :3], T[1, :3, 3], ang, dims)
    np.testing.assert_allclose(got, want, atol=tolerance_nats(401) * 4)
    assert PARTITION_PARTS["rarm"] == (1, 2) and rigid_inverse is not None


# ---------------------------------------------------------------- the static map


def _table(rng, n=200):
    return rng.uniform([1.0, 1.0, 0.6], [1.6, 1.5, 0.75], (n, 3))


def test_a_thing_that_stays_put_becomes_static_and_a_passer_does_not():
    rng = np.random.default_rng(0)
    m = StaticMap(voxel=0.05, after_s=1.0, gap_s=0.25, hold_s=5.0)
    table = _table(rng)
    for k in range(20):  # 0.0 .. 0.633 s: not yet
        t = k / 30
        walker = rng.uniform([-1.0 + 0.1 * k, 0, 0.1], [-0.8 + 0.1 * k, 0.3, 1.7], (300, 3))
        m.update(np.concatenate([table, walker]), t)
        assert not m.lookup(table, t).any()
    for k in range(20, 45):  # past 1 s
        t = k / 30
        m.update(table, t)
    assert m.lookup(table, t).mean() > 0.99
    # something that moved through the room (a second person) is not static
    assert m.lookup(rng.uniform([-0.9, 0.05, 0.2], [-0.1, 0.25, 1.6], (300, 3)), t).mean() < 0.05
    # when the table joins the person's cloud it is no longer seen outside it: it stays static for hold_s
    assert m.lookup(table, t + 4.9).mean() > 0.99 and not m.lookup(table, t + 5.1).any()


def test_gaps_start_a_new_run():
    m = StaticMap(voxel=0.05, after_s=1.0, gap_s=0.25)
    p = np.array([[0.52, 0.52, 0.52]])
    for t in (0.0, 0.2, 0.4, 0.8, 1.0, 1.2, 1.4, 1.6):  # the gap 0.4 -> 0.8 restarts at 0.8
        m.update(p, t)
    assert not m.lookup(p, 1.6).any()
    m.update(p, 1.8)
    assert m.lookup(p, 1.8).all()
    assert StaticMap().lookup(np.zeros((0, 3)), 0.0).shape == (0,)
    with pytest.raises(ValueError):
        StaticMap(voxel=0.0)


def test_cloud_subset_keeps_the_static_marks():
    pts = np.arange(12, dtype=np.float32).reshape(4, 3)
    c = PointCloud(pts, np.array([0, 1, 0, 1], np.uint8), 0.0, static=np.array([True, False, False, True]))
    s = c.subset([1])
    assert np.array_equal(s.points, pts[[1, 3]]) and np.array_equal(s.static, [False, True])
    assert PointCloud(pts, np.zeros(4, np.uint8), 0.0).subset([0]).static is None
