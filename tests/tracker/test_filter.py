"""The partitioned annealed filter's parts (mdcad.tracker.filter): the points each partition
is scored on, the base costs, the motion model."""

import numpy as np
import pytest
from tracking_helpers import CAMS, DIMS, STAND_Z, cfg, pose_a

from mdcad.model import rest_pose
from mdcad.model.kinematics import LOWER, PARTITION_PARTS, UPPER, torso_frame
from mdcad.tracker.apf import NormalPool
from mdcad.tracker.config import FilterConfig, TrackerConfig
from mdcad.tracker.filter import LIMBS, PartitionedFilter, other_parts_costs
from mdcad.tracker.state import Hypothesis


class _NoLikelihood:
    """The filter's parts below need the body, not a likelihood."""

    def set_shape(self, shape):
        self.shape = shape


def make_filter(**kw) -> PartitionedFilter:
    c = cfg(**kw)
    f = PartitionedFilter(c, np.random.default_rng(c.seed), NormalPool(np.random.default_rng(1)),
                          _NoLikelihood())
    f.set_dims(DIMS)
    return f


def test_torso_subset_leaves_out_points_the_fixed_parts_explain():
    """The torso partition is scored on points the forearms and shanks (held fixed) do not
    explain within (alpha / 4)^2, a seeded subset of ``torso_points`` of them in index
    order; when almost every point is on those parts, on all points."""
    f = make_filter(torso_points=50)
    rest = np.r_[np.full(100, 0.01), np.full(200, 1.0)]
    sub = f.torso_subset(rest)
    assert len(sub) == 50 and sub.min() >= 100 and np.all(np.diff(sub) > 0)
    assert np.array_equal(f.torso_subset(np.r_[np.full(100, 0.01), np.full(40, 1.0)]), np.arange(100, 140))
    assert np.array_equal(f.torso_subset(np.full(20, 0.01)), np.arange(20))


def test_legs_are_not_scored_on_the_feet():
    """Points lower than filter.foot_top (a fraction of height) above the floor are the feet's,
    which the model lacks: they are left out of a leg's points (a shank folded over them
    would explain them), not out of an arm's; everything else within reach stays."""
    f = make_filter()
    foot_top = FilterConfig().foot_top
    root = np.array([0.0, 0.1, STAND_Z])
    z = np.linspace(0.0, STAND_Z, 200)
    pts = np.stack([np.zeros_like(z), np.full_like(z, 0.1), z], axis=1).astype(np.float32)
    base = np.ones(len(pts))
    leg = f.limb_subset("rleg", pts, base, root)
    assert np.array_equal(leg, np.nonzero(z > foot_top * DIMS.height)[0]) and 10 < leg[0] < 30
    arm_root = np.array([0.0, 0.1, 0.3])  # an arm reaching down to the floor keeps them
    assert np.array_equal(f.limb_subset("rarm", pts, base, arm_root)[:3], [0, 1, 2])
    # configurable: a higher foot top leaves more out
    g = make_filter(filter=FilterConfig(foot_top=0.2))
    assert np.array_equal(g.limb_subset("rleg", pts, base, root), np.nonzero(z > 0.2 * DIMS.height)[0])


def test_an_initialisation_searches_each_leg_on_its_own_half_of_the_body():
    """A leg's initial search sees only the points on its side of the torso's mid-plane
    (and filter.midline_m across it), in the torso's frame (here turned by 2 rad): the first
    leg searched cannot settle on the other leg's points and leave it the first's."""
    f = make_filter()
    midline = FilterConfig().midline_m
    x = rest_pose((0.3, -0.2, STAND_Z), yaw=2.0)
    R_t, pelvis = torso_frame(x[None, 0:6])
    lateral = np.arange(-30, 30) * 0.01 + 0.005  # along the subject's left, off the boundaries
    pts = (pelvis[0] + lateral[:, None] * R_t[0][:, 1] + [0.0, 0.0, -0.5]).astype(np.float32)
    idx = np.arange(len(pts))
    right = f.own_side("rleg", pts, idx, R_t[0], pelvis[0])
    left = f.own_side("lleg", pts, idx, R_t[0], pelvis[0])
    assert np.array_equal(right, np.nonzero(lateral < midline)[0])
    assert np.array_equal(left, np.nonzero(lateral > -midline)[0])
    assert len(np.intersect1d(left, right)) == 6  # the band across the mid-plane: both


def test_velocity_is_estimated_wrapped_and_bounded():
    f = make_filter()
    before = pose_a()
    before[3] = np.pi - 0.01
    x = before.copy()
    x[0] += 0.05  # 1.5 m/s over one frame
    x[3] = -np.pi + 0.02  # the heading crossed +-pi: a turn of 0.03 rad, not ~2 pi
    x[9] += 2.0  # 60 rad/s: bounded
    f.update_velocity(x, before, 1 / 30)
    assert f.vel[0] == pytest.approx(1.5) and f.vel[3] == pytest.approx(0.9)
    assert f.vel[9] == pytest.approx(15.0)
    f.update_velocity(x, x.copy(), 1 / 30)  # standing still now: the smoothed velocity halves
    assert f.vel[0] == pytest.approx(0.75)
    f.update_velocity(x, x.copy(), 1.0)  # a long gap: no velocity to trust
    assert f.vel is None


@pytest.mark.parametrize("fraction", [0.0, 0.5, 1.0])
def test_prediction_moves_that_fraction_of_particles_within_limits(fraction):
    f = make_filter(velocity=fraction)
    x = pose_a()
    m = 400
    h = Hypothesis(x, {"torso": np.tile(x[0:6], (m, 1)), "rarm": np.tile(x[6:10], (m, 1))})
    f.vel = np.zeros(22)
    f.vel[0], f.vel[9] = 1.2, 100.0  # the elbow would pass its limit
    f.predict(h, 1 / 30)
    moved = np.abs(h.particles["torso"][:, 0] - x[0]) > 1e-9
    assert moved.mean() == pytest.approx(fraction, abs=0.08)
    assert np.allclose(h.particles["torso"][moved, 0], x[0] + 0.04)
    assert np.all(h.particles["rarm"][:, 3] <= UPPER[9]) and np.all(h.particles["rarm"][:, 3] >= LOWER[9])
    with pytest.raises(ValueError, match="tracker.velocity"):
        TrackerConfig(velocity=1.5)


@pytest.mark.parametrize("growth", [1.0, 0.5, 0.0])
def test_diffusion_after_a_gap_grows_as_configured_up_to_its_bound(growth):
    """eq. (6)'s sigmas are per frame: after a gap of g frames they are scaled by
    min(g, filter.max_dt_scale) ** filter.gap_growth (the default 0: not at all), a
    repeated or unknown time stamp by 1."""
    from dataclasses import replace

    f = make_filter(filter=replace(FilterConfig(), gap_growth=growth))
    base = f.sigmas("torso").copy()
    top = FilterConfig().max_dt_scale
    for dt, gap in ((2.5 / 30, 2.5), (10.0, top), (0.0, 1.0), (np.nan, 1.0)):
        f.begin_frame(dt)
        np.testing.assert_allclose(f.sigmas("torso"), base * gap**growth)
    assert FilterConfig().gap_growth == 0.0
    with pytest.raises(ValueError, match="gap_growth"):
        FilterConfig(gap_growth=1.5)


def test_anchor_moves_a_fraction_of_the_torso_particles_to_the_point_given():
    """PartitionedFilter.anchor: about ``frac`` of the torso particles get the horizontal
    position given (their other DOF and the limbs' particles untouched)."""
    f = make_filter(particles=2000)
    x = rest_pose((0.0, 0.0, STAND_Z))
    rng = np.random.default_rng(4)
    h = Hypothesis(x, {"torso": x[0:6] + rng.normal(0, 0.02, (2000, 6)), "rarm": np.tile(x[6:10], (2000, 1))})
    before = {k: v.copy() for k, v in h.particles.items()}
    f.anchor(h, np.array([0.7, -0.3]), 0.25)
    P = h.particles["torso"]
    moved = np.any(P[:, :2] != before["torso"][:, :2], axis=1)
    assert moved.mean() == pytest.approx(0.25, abs=0.05)
    assert np.allclose(P[moved, :2], [0.7, -0.3])
    assert np.array_equal(P[:, 2:], before["torso"][:, 2:])
    assert all(np.array_equal(h.particles[k], before[k]) for k in h.particles if k != "torso")
    with pytest.raises(ValueError, match="tracker.cloud_anchor"):
        TrackerConfig(cloud_anchor=-0.1)


def test_other_parts_costs_are_the_minimum_over_the_other_parts_rows():
    """Each limb's base costs from ``other_parts_costs`` equal the minimum over the seven
    rows of the parts that are not the limb's and the head ball's costs, bit for bit."""
    rng = np.random.default_rng(5)
    C = rng.uniform(0.0, 1.0, (9, 300))
    head = rng.uniform(0.0, 1.2, 300)
    got = other_parts_costs(C, head, LIMBS)
    assert set(got) == set(LIMBS)
    for name in LIMBS:
        rows = [q for q in range(9) if q not in PARTITION_PARTS[name]]
        want = np.minimum(C[rows].min(axis=0), head)
        assert np.array_equal(got[name], want)
        assert not np.array_equal(got[name], np.minimum(C.min(axis=0), head))  # its own parts left out


def test_the_filter_tracks_a_hypothesis_in_place_and_a_copy_is_independent():
    """track() moves the hypothesis it is given (pose, particles, transforms); a copy taken
    before is untouched (the proposals work on copies)."""
    from tracking_helpers import cloud

    from mdcad.tracker.tracker import Tracker

    tr = Tracker(cfg(), CAMS, subject=DIMS)
    x = pose_a()
    tr.step(cloud(x))
    h = tr.h
    saved = h.copy()
    x0, P0 = h.x.copy(), {k: v.copy() for k, v in h.particles.items()}
    y = x.copy()
    y[0] += 0.03
    c = cloud(y, seq=1, t=1 / 30)
    tr.lik.set_points(np.asarray(c.points, np.float32))
    tr.filter.frame += 1
    tr.filter.track(h, np.asarray(c.points, np.float32))
    assert abs(h.x[0] - y[0]) < 0.02 and not np.array_equal(h.x, saved.x)
    assert all(not np.array_equal(h.particles[k], saved.particles[k]) for k in saved.particles)
    assert not np.array_equal(h.W, saved.W)
    assert np.array_equal(saved.x, x0) and all(np.array_equal(saved.particles[k], P0[k]) for k in P0)
