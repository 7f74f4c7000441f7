"""Tracker mechanics on clouds of the tracker's own model (tests/synth.py).

Accuracy against a different body surface is measured on simulated recordings
(tools/accuracy.py, docs/accuracy.md; the daemon end-to-end test checks a tracked walk).
"""

import numpy as np
import pytest
from synth import opposed_cameras, synthetic_cloud

from mdcad.fusion.cloud import PointCloud
from mdcad.model import BodyDimensions, forward_kinematics, rest_pose
from mdcad.tracker.apf import (
    NormalPool,
    anneal,
    anneal_batch,
    normalised_weights,
    survival_beta,
    systematic_resample,
)
from mdcad.tracker.config import TrackerConfig
from mdcad.tracker.tracker import Tracker

DIMS = BodyDimensions.standard(1.75)
CAMS = opposed_cameras()
STAND_Z = DIMS.upper_leg + DIMS.lower_leg + 0.039 * DIMS.height


def pose_a():
    x = rest_pose((0.2, -0.1, STAND_Z), yaw=0.7)
    x[6], x[9], x[11], x[14], x[17] = 0.8, 1.0, 0.5, 0.4, 0.6
    return x


def cfg(**kw):
    base = dict(particles=250, max_points=700, init_layers=5, layers=3, seed=3)
    base.update(kw)
    return TrackerConfig(**base)


def cloud(x, seq=0, t=0.0):
    pts, ids = synthetic_cloud(x, DIMS, CAMS, step=5)
    return PointCloud(pts, ids, t=t, seq=seq)


def marker_error(est, x):
    return np.linalg.norm(est.joints - forward_kinematics(x, DIMS).joints[0], axis=1)


def test_survival_rule_hits_the_target_ess():
    """Within 0.1 % of the target, also where a Gaussian start is far off (a small cluster of
    good particles far above the rest, a skewed spread)."""
    rng = np.random.default_rng(0)
    cases = [rng.normal(0, 50, 2000), -rng.exponential(80, 2000),
             np.concatenate([rng.normal(0, 5, 20), rng.normal(-300, 50, 1980)])]  # fmt: skip
    for ll in cases:
        for target in (0.05, 0.2, 0.5, 0.8):
            beta = survival_beta(ll, target)
            w = normalised_weights(beta * ll)
            assert 1.0 / np.sum(w**2) / len(ll) == pytest.approx(target, rel=2e-3)
    assert survival_beta(np.zeros(10), 0.5) == 1.0
    assert survival_beta(np.array([0.0, -np.inf, -1.0]), 0.5) == 1.0  # no finite spread: no tempering


def test_survival_rule_and_resampling_on_rows_agree_with_one_row_at_a_time():
    """The batched forms (one bisection and one draw for b rows at once, as anneal_batch uses
    them) give each row what the one-row forms give it."""
    rng = np.random.default_rng(2)
    ll = rng.normal(0, 40, (3, 500))
    ll[2] = 7.0  # a flat row: any beta keeps every particle
    betas = survival_beta(ll, [0.5, 0.05, 0.5])
    want = [survival_beta(ll[0], 0.5), survival_beta(ll[1], 0.05), 1.0]
    np.testing.assert_allclose(betas, want, rtol=1e-3)  # rows solved together iterate as long as the slowest
    w = normalised_weights(betas[:, None] * ll)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    ess = 1.0 / np.sum(w**2, axis=1) / ll.shape[1]
    np.testing.assert_allclose(ess, [0.5, 0.05, 1.0], rtol=2e-3)
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    rows = systematic_resample(a, w)
    assert rows.shape == (3, 500)
    for i in range(3):
        np.testing.assert_array_equal(rows[i], systematic_resample(b, w[i]))


def test_normal_pool_hands_out_its_generators_numbers_in_order_whenever_it_fills():
    """The numbers depend on the seed and the sizes taken, not on when fill() ran (the
    tracker fills after each pose, the sizes follow the frames)."""
    sizes = [(2, 5, 4), (7,), (30, 6), (1, 1)]
    want = np.random.default_rng(11).standard_normal(sum(int(np.prod(s)) for s in sizes))
    for fill_after in ((), (0,), (0, 1, 2), (1, 3)):
        pool = NormalPool(np.random.default_rng(11), capacity=16)  # smaller than some takes
        got = []
        for i, shape in enumerate(sizes):
            a = pool.take(shape)
            assert a.shape == shape and not a.flags.writeable
            got.append(a.ravel().copy())
            if i in fill_after:
                pool.fill()
        np.testing.assert_array_equal(np.concatenate(got), want)


def test_systematic_resampling_follows_the_weights():
    rng = np.random.default_rng(1)
    w = np.array([0.5, 0.25, 0.25, 0.0])
    idx = systematic_resample(rng, w, 1000)
    counts = np.bincount(idx, minlength=4)
    assert counts.tolist() == [500, 250, 250, 0]


def test_initialisation_recovers_a_known_pose():
    x = pose_a()
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    est = tr.step(cloud(x))
    assert not est.lost
    err = marker_error(est, x)
    assert err.max() < 0.08, err
    assert est.score > 0.8


def test_seeded_runs_repeat_exactly():
    frames = [cloud(pose_a(), seq=i, t=i / 30) for i in range(3)]
    runs = []
    for _ in range(2):
        tr = Tracker(cfg(particles=120, init_layers=3), CAMS, subject=DIMS)
        runs.append(np.stack([tr.step(f).dof for f in frames]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_short_sequence_is_tracked_and_loss_is_flagged_and_recovered():
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    x = pose_a()
    errs = []
    for i in range(12):
        x = x.copy()
        x[0] += 0.02  # walking sideways at 0.6 m/s
        x[3] += 0.03
        x[6] = 0.8 + 0.4 * np.sin(i / 3)
        est = tr.step(cloud(x, seq=i, t=i / 30))
        errs.append(marker_error(est, x).max())
    assert max(errs[2:]) < 0.12, errs
    # the person leaves the view: empty clouds are lost frames
    empty = PointCloud(np.zeros((0, 3), np.float32), np.zeros(0, np.uint8), t=1.0, seq=20)
    assert all(tr.step(empty).lost for _ in range(4))
    # back, somewhere else and turned: re-initialised and tracked again
    y = rest_pose((-0.4, 0.3, STAND_Z), yaw=-1.2)
    y[9] = y[13] = 0.9  # elbows and knees bent: a pose whose front is not ambiguous
    y[17] = y[21] = 0.4
    est = tr.step(cloud(y, seq=30, t=1.5))
    assert not est.lost
    assert marker_error(est, y).max() < 0.15


def test_velocity_is_estimated_wrapped_and_bounded():
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    before = pose_a()
    before[3] = np.pi - 0.01
    tr.x = before.copy()
    tr.x[0] += 0.05  # 1.5 m/s over one frame
    tr.x[3] = -np.pi + 0.02  # the heading crossed +-pi: a turn of 0.03 rad, not ~2 pi
    tr.x[9] += 2.0  # 60 rad/s: bounded
    tr._update_velocity(before, 1 / 30)
    assert tr._vel[0] == pytest.approx(1.5) and tr._vel[3] == pytest.approx(0.9)
    assert tr._vel[9] == pytest.approx(15.0)
    tr._update_velocity(tr.x.copy(), 1 / 30)  # standing still now: the smoothed velocity halves
    assert tr._vel[0] == pytest.approx(0.75)
    tr._update_velocity(tr.x.copy(), 1.0)  # a long gap: no velocity to trust
    assert tr._vel is None


@pytest.mark.parametrize("fraction", [0.0, 0.5, 1.0])
def test_prediction_moves_that_fraction_of_particles_within_limits(fraction):
    from mdcad.model.kinematics import LOWER, UPPER

    tr = Tracker(cfg(velocity=fraction), CAMS, subject=DIMS)
    x = pose_a()
    m = 400
    tr.particles = {"torso": np.tile(x[0:6], (m, 1)), "rarm": np.tile(x[6:10], (m, 1))}
    tr._vel = np.zeros(22)
    tr._vel[0], tr._vel[9] = 1.2, 100.0  # the elbow would pass its limit
    tr._predict(1 / 30)
    moved = np.abs(tr.particles["torso"][:, 0] - x[0]) > 1e-9
    assert moved.mean() == pytest.approx(fraction, abs=0.08)
    assert np.allclose(tr.particles["torso"][moved, 0], x[0] + 0.04)
    assert np.all(tr.particles["rarm"][:, 3] <= UPPER[9]) and np.all(tr.particles["rarm"][:, 3] >= LOWER[9])
    with pytest.raises(ValueError, match="tracker.velocity"):
        TrackerConfig(velocity=1.5)


def test_anneal_batch_runs_partitions_side_by_side():
    """One partition through ``anneal_batch`` is ``anneal`` (the same random numbers); two
    partitions side by side each converge on their own optimum within their own limits, with
    one score call per layer."""
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    target = np.array([[0.3, -0.2], [-0.5, 0.4]])

    def score1(p):
        return -np.sum((p - target[0]) ** 2, axis=-1) / 0.01

    P0 = np.random.default_rng(0).uniform(-1, 1, (500, 2))
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    one = anneal(rng_a, P0, np.array([0.2, 0.2]), 4, 0.6, 0.5, score1, lo, hi)
    batch = anneal_batch(rng_b, P0[None], np.array([[0.2, 0.2]]), 4, 0.6, 0.5, lambda p: score1(p[0])[None],
                         lo[None], hi[None])  # fmt: skip
    assert np.array_equal(one[0], batch[0][0]) and np.array_equal(one[1], batch[1][0])

    calls = []

    def score2(p):
        calls.append(p.shape)
        return -np.sum((p - target[:, None, :]) ** 2, axis=-1) / 0.01

    lo2 = np.array([[-1.0, -1.0], [-1.0, 0.45]])  # the second partition's optimum lies past its limit
    P, est, best = anneal_batch(np.random.default_rng(4), np.stack([P0, P0]), np.full((2, 2), 0.2), 5,
                                0.6, 0.5, score2, lo2, np.ones((2, 2)))  # fmt: skip
    assert calls == [(2, 500, 2)] * 5 and P.shape == (2, 500, 2) and best.shape == (2,)
    assert np.abs(est[0] - target[0]).max() < 0.05
    assert abs(est[1][0] - target[1][0]) < 0.05 and est[1][1] >= 0.45 and np.all(P[1][:, 1] >= 0.45)
    with pytest.raises(ValueError, match="constrain"):
        anneal_batch(np.random.default_rng(0), np.stack([P0, P0]), np.full((2, 2), 0.2), 1, 0.6, 0.5, score2,
                     lo2, np.ones((2, 2)), constrain=[None])  # fmt: skip


def test_torso_subset_leaves_out_points_the_fixed_parts_explain():
    """The torso partition is scored on points the forearms and shanks (held fixed) do not
    explain within (alpha / 4)^2, a seeded subset of ``torso_points`` of them in index
    order; when almost every point is on those parts, on all points."""
    tr = Tracker(cfg(torso_points=50), CAMS, subject=DIMS)
    rest = np.r_[np.full(100, 0.01), np.full(200, 1.0)]
    sub = tr._torso_subset(rest)
    assert len(sub) == 50 and sub.min() >= 100 and np.all(np.diff(sub) > 0)
    assert np.array_equal(tr._torso_subset(np.r_[np.full(100, 0.01), np.full(40, 1.0)]), np.arange(100, 140))
    assert np.array_equal(tr._torso_subset(np.full(20, 0.01)), np.arange(20))


def test_legs_are_not_scored_on_the_feet():
    """Points lower than FOOT_TOP (a fraction of height) above the floor are the feet's,
    which the model lacks: they are left out of a leg's points (a shank folded over them
    would explain them), not out of an arm's; everything else within reach stays."""
    from mdcad.tracker.tracker import FOOT_TOP

    tr = Tracker(cfg(), CAMS, subject=DIMS)
    root = np.array([0.0, 0.1, STAND_Z])
    z = np.linspace(0.0, STAND_Z, 200)
    pts = np.stack([np.zeros_like(z), np.full_like(z, 0.1), z], axis=1).astype(np.float32)
    base = np.ones(len(pts))
    leg = tr._limb_subset("rleg", pts, base, root)
    assert np.array_equal(leg, np.nonzero(z > FOOT_TOP * DIMS.height)[0]) and 10 < leg[0] < 30
    arm_root = np.array([0.0, 0.1, 0.3])  # an arm reaching down to the floor keeps them
    assert np.array_equal(tr._limb_subset("rarm", pts, base, arm_root)[:3], [0, 1, 2])


def test_an_initialisation_searches_each_leg_on_its_own_half_of_the_body():
    """A leg's initial search sees only the points on its side of the torso's mid-plane
    (and MIDLINE_M across it), in the torso's frame (here turned by 2 rad): the first leg
    searched cannot settle on the other leg's points and leave it the first's."""
    from mdcad.model.kinematics import torso_frame
    from mdcad.tracker.tracker import MIDLINE_M

    tr = Tracker(cfg(), CAMS, subject=DIMS)
    x = rest_pose((0.3, -0.2, STAND_Z), yaw=2.0)
    R_t, pelvis = torso_frame(x[None, 0:6])
    lateral = np.arange(-30, 30) * 0.01 + 0.005  # along the subject's left, off the boundaries
    pts = (pelvis[0] + lateral[:, None] * R_t[0][:, 1] + [0.0, 0.0, -0.5]).astype(np.float32)
    idx = np.arange(len(pts))
    right = tr._own_side("rleg", pts, idx, R_t[0], pelvis[0])
    left = tr._own_side("lleg", pts, idx, R_t[0], pelvis[0])
    assert np.array_equal(right, np.nonzero(lateral < MIDLINE_M)[0])
    assert np.array_equal(left, np.nonzero(lateral > -MIDLINE_M)[0])
    assert len(np.intersect1d(left, right)) == 6  # the band across the mid-plane: both


def feet_points(x, seed: int) -> np.ndarray:
    """40 points on each foot of pose ``x``: heel (0.05 m behind the ankle) to toe (0.15 m in
    front) along its heading, 3 cm below the ankle joint, 1 cm noise."""
    from mdcad.model.kinematics import JOINT_INDEX

    joints = forward_kinematics(x, DIMS).joints[0]
    fwd = np.array([np.cos(x[3]), np.sin(x[3]), 0.0])
    rng = np.random.default_rng(seed)
    feet = []
    for name in ("rankle", "lankle"):
        u = rng.uniform(-0.05, 0.15, 40)  # heel to toe along the foot
        a = joints[JOINT_INDEX[name]] + [0.0, 0.0, -0.03]
        feet.append(a + u[:, None] * fwd + rng.normal(0, 0.01, (40, 3)))
    return np.concatenate(feet).astype(np.float32)


def test_feet_tell_the_heading_of_someone_standing():
    """The low points around the ankles (the feet, which the model lacks) lie in front of
    them: positive facing the right way, negative turned round, None without feet points;
    and they decide a heading race that the fit alone leaves open."""
    from mdcad.tracker.tracker import FEET_FRAMES

    tr = Tracker(cfg(), CAMS, subject=DIMS)
    x = rest_pose(position=(0.2, -0.1, STAND_Z), yaw=0.6)
    pts = feet_points(x, seed=2)
    ahead = tr._feet_forward(pts, x)
    turned = x.copy()
    turned[3] += np.pi
    assert 0.03 < ahead < 0.07 and tr._feet_forward(pts, turned) == pytest.approx(-ahead, abs=1e-6)
    assert tr._feet_forward(pts[::10], x) is None  # 8 points in all: too few at each ankle
    assert tr._feet_forward(pts + np.float32([0, 0, 0.2]), x) is None  # nothing near the floor
    rival = {"x": turned, "cost": [100.0, 99.0], "start": x[:2].copy(), "feet": [10 * ahead, -10 * ahead, 10]}
    tr.x = x
    assert not tr._rival_leads(rival)  # it fits 1 % better, but its feet point backwards
    rival["feet"] = [(FEET_FRAMES - 1) * v for v in (ahead, -ahead)] + [FEET_FRAMES - 1]
    assert not tr._rival_leads(rival)  # too few frames to switch, enough to keep the main
    rival["feet"] = [(FEET_FRAMES - 1) * v for v in (-ahead, ahead)] + [FEET_FRAMES - 1]
    assert tr._rival_leads(rival)  # the rival's feet point forwards, but too few frames: the fit decides
    rival["cost"] = [100.0, 120.0]
    assert not tr._rival_leads(rival)


def test_an_initialisation_of_someone_standing_faces_the_way_the_feet_point():
    """Of two hypotheses turned round from each other that fit within 10 %, the one whose
    feet lie forwards is put first, when both stand with straight knees."""
    from mdcad.tracker.tracker import _KNEES

    tr = Tracker(cfg(), CAMS, subject=DIMS)
    x = rest_pose(position=(0.2, -0.1, STAND_Z), yaw=0.6)
    pts = feet_points(x, seed=4)
    turned = x.copy()
    turned[3] += np.pi

    def first(cost_turned, cost_right, knee=0.0):
        right = x.copy()
        right[_KNEES] = knee
        hyps = [(-cost_turned, turned, {}), (-cost_right, right, {})]
        tr._feet_first(pts, hyps)
        return "right" if hyps[0][1] is right else "turned"

    assert first(100.0, 105.0) == "right"  # fits 5 % worse, its feet point forwards
    assert first(100.0, 115.0) == "turned"  # 15 % worse: the fit decides
    assert first(100.0, 105.0, knee=0.6) == "turned"  # knees bent (a stride): no feet test


def test_walking_backwards_check_leaves_side_steps_alone():
    """A track whose pelvis goes 0.4 m in 0.8 s straight behind its heading is searched again
    facing the way it went; a step 130 degrees off the heading (a side step, a sideways sway
    while running) is not walking backwards and leaves the track as it is."""
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    searched = []
    tr.initialise = lambda pts, heading=None: searched.append(heading) or 1.0
    tr._costs = lambda x=None, W=None: np.ones((9, 10))
    for direction, expected in ((130.0, False), (180.0, True)):
        searched.clear()
        tr._walk.clear()
        tr.x = rest_pose(position=(0.0, 0.0, STAND_Z), yaw=0.0)
        tr._W = forward_kinematics(tr.x, DIMS).world_to_part()[0]
        u = np.array([np.cos(np.radians(direction)), np.sin(np.radians(direction))])
        for k in range(25):
            tr.x[0:2] = 0.5 * (k / 30) * u
            tr._check_walking_backwards(np.zeros((10, 3), np.float32), k / 30)
        assert bool(searched) is expected
        if expected:
            assert abs(np.cos(searched[0]) + 1.0) < 1e-9  # facing the way it went: 180 degrees


def test_walking_backwards_starts_a_race_instead_of_turning_the_track():
    """The search facing the way the pelvis went does not replace the track: it becomes the
    rival of a heading race that may not take over for BACKWARDS_RACE_FRAMES frames, and the
    check waits BACKWARDS_RETRY_S before it searches again (someone who walks backwards for
    long is not searched every second)."""
    from mdcad.tracker.tracker import BACKWARDS_RACE_FRAMES, BACKWARDS_RETRY_S

    tr = Tracker(cfg(), CAMS, subject=DIMS)
    searched, where, when, now = [], [], [], [0.0]

    def search(pts, heading=None):
        searched.append(heading)
        where.append(tr.x[:2].copy())
        when.append(now[0])
        tr.x = rest_pose(position=tuple(tr.x[0:3]), yaw=heading)
        return 1.0

    tr.initialise = search
    tr.x = rest_pose(position=(0.0, 0.0, STAND_Z), yaw=0.0)
    tr._W = forward_kinematics(tr.x, DIMS).world_to_part()[0]
    pts = np.zeros((10, 3), np.float32)
    for k in range(25):  # 0.4 m in 0.8 s straight behind the heading
        tr.x[0] = -0.5 * k / 30
        now[0] = k / 30
        tr._check_walking_backwards(pts, k / 30)
    assert len(searched) == 1 and abs(np.cos(searched[0]) + 1.0) < 1e-9
    assert abs(np.cos(tr.x[3]) - 1.0) < 1e-9  # the reported track still faces +x
    rival = tr._rival
    assert rival is not None and abs(np.cos(rival["x"][3]) + 1.0) < 1e-9
    assert rival["min_frames"] == BACKWARDS_RACE_FRAMES and np.allclose(rival["start"], where[0])
    tr._rival = None  # the race is over, the track kept: walking on backwards
    for k in range(25, 200):
        tr.x[0] -= 0.5 / 30
        now[0] = k / 30
        tr._check_walking_backwards(pts, k / 30)
    assert len(searched) > 1 and when[1] - when[0] == pytest.approx(BACKWARDS_RETRY_S, abs=0.04)


def test_walking_forwards_wins_a_heading_race_only_by_a_small_margin():
    """Once the pelvis went WALK_EVIDENCE, the heading that walks forwards wins a race it fits
    up to WALK_COST_MARGIN worse; the fit decides beyond that (the joint limits make the
    turned-round pose fit a stride ~10 % worse, whichever way the person walks)."""
    from mdcad.tracker.tracker import WALK_COST_MARGIN, WALK_EVIDENCE

    tr = Tracker(cfg(), CAMS, subject=DIMS)
    tr.x = rest_pose(position=(-WALK_EVIDENCE - 0.01, 0.0, STAND_Z), yaw=0.0)  # went -x, faces +x
    turned = rest_pose(position=tuple(tr.x[0:3]), yaw=np.pi)
    for worse, leads in ((0.5 * WALK_COST_MARGIN, True), (2.0 * WALK_COST_MARGIN, False)):
        rival = {"x": turned, "cost": [100.0, 100.0 * (1 + worse)], "start": np.zeros(2)}
        assert tr._rival_leads(rival) is leads
    assert WALK_COST_MARGIN <= 0.05


def test_a_side_step_is_no_walking_evidence_and_its_frames_show_the_feet():
    """A step 74 degrees off the heading (a side step with a small forwards part) leaves the
    heading race to the fit; a frame whose pelvis moved 3 cm across the heading counts as
    standing for the feet cue, one that moved 3 cm along it does not."""
    tr = Tracker(cfg(redetect_points=0), CAMS, subject=DIMS)
    tr.x = rest_pose(position=(-0.046, 0.161, STAND_Z), yaw=0.0)
    turned = rest_pose(position=tuple(tr.x[0:3]), yaw=np.pi)
    rival = {"x": turned, "cost": [100.0, 101.5], "start": np.zeros(2)}
    assert not tr._rival_leads(rival)  # the turned heading "walks forwards" a little: no evidence
    tr.x[0:2] = (-0.16, 0.05)  # 17 degrees off straight behind: walking backwards, evidence
    rival["x"] = rest_pose(position=tuple(tr.x[0:3]), yaw=np.pi)
    assert tr._rival_leads(rival)
    for move, counted in (((0.0, 0.03), 1), ((0.03, 0.0), 0)):
        tr.x = rest_pose(position=(0.0, 0.0, STAND_Z), yaw=0.0)
        tr._W = forward_kinematics(tr.x, DIMS).world_to_part()[0]
        before = tr.x.copy()
        before[0:2] -= move
        turned = rest_pose(position=(0.0, 0.0, STAND_Z), yaw=np.pi)
        tr._rival = {"x": turned, "particles": {}, "W": tr._W, "frames": 0, "cost": [0.0, 0.0],
                     "start": np.zeros(2)}  # fmt: skip
        tr._track = lambda pts, layers=None: None
        tr._costs = lambda x=None, W=None: np.full((1, 1), 10.0)
        tr._feet_forward = lambda pts, x: 0.05 * np.cos(x[3])
        rival = tr._rival  # its track does not move (the tracking is stubbed): only the main's step counts
        tr._race(np.zeros((10, 3), np.float32), before)
        assert rival.get("feet", [0, 0, 0])[2] == counted, move


def test_a_heading_race_waits_its_minimum_frames_before_switching():
    tr = Tracker(cfg(redetect_points=0), CAMS, subject=DIMS)
    tr.x = rest_pose(position=(0.0, 0.0, STAND_Z), yaw=0.0)
    tr._W = forward_kinematics(tr.x, DIMS).world_to_part()[0]
    turned = rest_pose(position=(0.0, 0.0, STAND_Z), yaw=np.pi)
    tr._rival = {"x": turned, "particles": {}, "W": tr._W, "frames": 0, "cost": [0.0, 0.0],
                 "start": tr.x[:2].copy(), "min_frames": 3}  # fmt: skip
    tr._track = lambda pts, layers=None: None
    costs = iter([10.0, 5.0] * 10)  # (main, rival) per frame: the rival fits twice as well
    tr._costs = lambda x=None, W=None: np.full((1, 1), next(costs))
    facing = []
    for _ in range(4):
        tr._race(np.zeros((10, 3), np.float32), tr.x.copy())
        facing.append(round(float(np.cos(tr.x[3]))))
    assert facing == [1, 1, -1, -1]  # frames 1-2 keep the track; from frame 3 on the rival leads


def test_a_step_across_both_headings_is_searched_but_kept_only_when_it_fits_better():
    """Both raced headings moving backwards (the pelvis went across both: someone facing 90
    degrees from both, or stepping sideways) searches again facing the way it went; the
    search replaces the two only when it fits better than the better of them."""
    for found_cost, kept in ((9.0, True), (10.5, False)):
        tr = Tracker(cfg(redetect_points=0), CAMS, subject=DIMS)
        tr.x = rest_pose(position=(0.0, -0.3, STAND_Z), yaw=0.1)
        tr._W = forward_kinematics(tr.x, DIMS).world_to_part()[0]
        turned = rest_pose(position=(0.0, -0.3, STAND_Z), yaw=np.pi - 0.1)
        tr._rival = {"x": turned, "particles": {}, "W": tr._W, "frames": 0, "cost": [0.0, 0.0],
                     "start": np.array([0.0, 0.0])}  # fmt: skip
        tr._track = lambda pts, layers=None: None
        state = {"searched": False}

        def search(pts, heading=None, tr=tr, state=state):
            state["searched"] = heading
            tr.x = rest_pose(position=tuple(tr.x[0:3]), yaw=heading)
            tr._rival = None
            return 1.0

        tr.initialise = search
        tr._costs = lambda x=None, W=None, state=state, c=found_cost: np.full(
            (1, 1), c if state["searched"] is not False else 10.0)
        switches = tr.heading_switches
        tr._race(np.zeros((10, 3), np.float32), tr.x.copy())
        assert state["searched"] == pytest.approx(-np.pi / 2)  # the way the pelvis went (-y)
        if kept:
            assert tr._rival is None and tr.heading_switches == switches + 1
            assert tr.x[3] == pytest.approx(-np.pi / 2)
        else:  # both raced headings stay, the walking evidence counted again from here
            assert tr.x[3] == pytest.approx(0.1) and tr._rival is not None
            assert np.allclose(tr._rival["start"], tr.x[:2]) and tr.heading_switches == switches


def test_a_re_detected_limb_is_kept_only_when_it_explains_clearly_more():
    """A search from the uniform prior that lands a few nats better than the tracked limb (a
    straight arm's twist half a turn round, a squatting leg folded back) is not taken; one that
    explains REDETECT_GAIN of redetect_points more is."""
    from mdcad.model.kinematics import LOWER, PARTITIONS, UPPER, torso_frame
    from mdcad.tracker.tracker import REDETECT_GAIN

    tr = Tracker(cfg(), CAMS, subject=DIMS)
    x = pose_a()
    for i in range(2):
        tr.step(cloud(x, seq=i, t=i / 30))
    c = tr.config
    need = REDETECT_GAIN * c.redetect_points * c.alpha**2 / (2 * c.sigma**2)
    dof = list(PARTITIONS["rarm"])
    pts = tr._pts
    idx = np.arange(40)  # 40 points the limb's reach holds and nothing explains: a search is due
    C = np.full((9, len(pts)), 2.0 * c.alpha**2)
    head = np.full(len(pts), 2.0 * c.alpha**2)
    R_t, pelvis = torso_frame(tr.x[None, 0:6])
    found = tr.x[dof] + [0.0, 0.0, 1.5, 0.0]  # the twist half a turn round
    assert need > 30.0  # ~7 unexplained points' worth: what the flips gained
    for extra, kept in ((10.0, False), (0.9 * need, False), (1.5 * need, True)):
        tr._redetect_wait.clear()
        tr._init_limb = lambda score, lo, hi, layers, con=None: (np.tile(found, (c.particles, 1)), found)
        tr._limb_score = lambda name, ctx, R, root, e=extra: (lambda p, k=2: np.array([-500.0, -500.0 + e]))
        y = tr.x.copy()
        before = tr.redetections
        tr._redetect_limb("rarm", y, tr._W.copy(), C, head, np.full(len(pts), c.alpha**2), idx,
                          tr.particles["rarm"], LOWER[dof], UPPER[dof], R_t[0], pelvis[0])  # fmt: skip
        assert tr.redetections == before + 1  # searched either way
        assert np.allclose(y[dof], found) == kept, (extra, need)


def test_a_limb_that_jumps_is_refound_by_finish_after_the_pose_is_out():
    """estimate() reports the frame as the filter tracked it (the arm left behind: its points
    are beyond the diffusion's reach); finish() re-detects the arm from the uniform prior, and
    the next pose has it. step() is estimate() then finish()."""
    from mdcad.model.kinematics import PARTITIONS

    tr = Tracker(cfg(particles=1000), CAMS, subject=DIMS)  # the search finds the arm on 12 of 12 seeds
    x = pose_a()
    for i in range(4):
        tr.step(cloud(x, seq=i, t=i / 30))
    y = x.copy()
    y[list(PARTITIONS["rarm"])] = [-1.5, 0.3, 0.0, 1.2]  # the right arm swung up and out
    before = tr.redetections  # the first frames may have re-found a limb of the initial pose
    est = tr.estimate(cloud(y, seq=4, t=4 / 30))
    assert marker_error(est, y).max() > 0.4 and tr.redetections == before
    tr.finish()
    assert tr.redetections == before + 1
    assert np.linalg.norm(forward_kinematics(tr.x, DIMS).joints[0] - forward_kinematics(y, DIMS).joints[0],
                          axis=1).max() < 0.1  # fmt: skip
    tr.finish()  # nothing left to do
    assert tr.redetections == before + 1
    assert marker_error(tr.step(cloud(y, seq=5, t=5 / 30)), y).max() < 0.1


def _ankles_lateral(x):
    """Right and left ankle across the torso's mid-plane (m, + = the subject's left)."""
    from mdcad.model.kinematics import JOINT_INDEX, torso_frame

    R, p = torso_frame(x[None, 0:6])
    j = forward_kinematics(x, DIMS).joints[0][[JOINT_INDEX["rankle"], JOINT_INDEX["lankle"]]]
    return (j - p[0]) @ R[0][:, 1]


def _crossed(x):
    """``x`` with each leg swung across the mid-plane (the right ankle ~0.15 m on the left)."""
    y = x.copy()
    for abd in np.linspace(-0.6, 0.6, 25):
        y[15], y[19] = abd, abd  # r_hip_abd, l_hip_abd
        lat = _ankles_lateral(y)
        if lat[0] - lat[1] > 0.15:
            return y
    raise AssertionError("no crossing abduction found")


def test_crossed_legs_are_searched_again_on_their_own_sides():
    """A track whose legs swapped sides (each leg on the other's points) is searched again
    leg by leg on the leg's own half of the body after CROSSED_FRAMES frames and uncrossed;
    a track whose legs are apart is left alone."""
    from mdcad.tracker.tracker import CROSSED_FRAMES

    x = rest_pose((0.2, -0.1, STAND_Z), yaw=0.7)
    x[14], x[18] = 0.25, -0.15  # a stride: the legs apart front to back
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    for i in range(2):
        tr.step(cloud(x, seq=i, t=i / 30))
    for _ in range(2 * CROSSED_FRAMES):  # legs apart: nothing to do
        tr._check_crossed_legs(tr._pts)
    assert tr.uncrossings == 0
    y = _crossed(tr.x)
    tr.x, tr._W = y, forward_kinematics(y, DIMS).world_to_part()[0]
    for _ in range(CROSSED_FRAMES - 1):
        tr._check_crossed_legs(tr._pts)
    assert tr.uncrossings == 0  # not yet: a crossing must last CROSSED_FRAMES frames
    tr._check_crossed_legs(tr._pts)
    assert tr.uncrossings == 1
    lat = _ankles_lateral(tr.x)
    assert lat[0] < lat[1]  # the right ankle back on the right
    err = marker_error(tr._output(cloud(x), tr._pts, lost=False, score=1.0), x)
    assert err.max() < 0.10, err


def test_legs_that_really_cross_stay_crossed():
    """When the cloud shows crossed legs, the search on each leg's own side explains it worse
    and the crossed pair is kept."""
    from mdcad.tracker.tracker import CROSSED_FRAMES

    x = _crossed(rest_pose((0.2, -0.1, STAND_Z), yaw=0.7))
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    tr.step(cloud(x))
    tr.x, tr._W = x.copy(), forward_kinematics(x, DIMS).world_to_part()[0]
    tr._pts = np.asarray(cloud(x).points)
    tr.lik.set_points(tr._pts)
    for _ in range(CROSSED_FRAMES):
        tr._check_crossed_legs(tr._pts)
    assert tr.uncrossings == 0
    assert np.allclose(tr.x, x)


def test_other_parts_costs_are_the_minimum_over_the_other_parts_rows():
    """Each limb's base costs from ``_other_parts_costs`` equal the minimum over the seven
    rows of the parts that are not the limb's and the head ball's costs, bit for bit."""
    from mdcad.model.kinematics import PARTITION_PARTS
    from mdcad.tracker.tracker import LIMBS, _other_parts_costs

    rng = np.random.default_rng(5)
    C = rng.uniform(0.0, 1.0, (9, 300))
    head = rng.uniform(0.0, 1.2, 300)
    got = _other_parts_costs(C, head, LIMBS)
    assert set(got) == set(LIMBS)
    for name in LIMBS:
        rows = [q for q in range(9) if q not in PARTITION_PARTS[name]]
        want = np.minimum(C[rows].min(axis=0), head)
        assert np.array_equal(got[name], want)
        assert not np.array_equal(got[name], np.minimum(C.min(axis=0), head))  # its own parts left out
