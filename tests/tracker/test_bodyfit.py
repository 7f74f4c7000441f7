"""The online body fit (mdcad.tracker.bodyfit): evidence, prior, updates and its config."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.config import parse_config
from mdcad.errors import ConfigError
from mdcad.model.kinematics import forward_kinematics, rest_pose
from mdcad.model.shape import HEAD, ShapeModel, _profile
from mdcad.model.subject import RATIOS, BodyDimensions
from mdcad.tracker.bodyfit import TRUNK_WIDTH_RATIO, BodyFit, BodyFitConfig, body_shape


def surface_cloud(dims: BodyDimensions, shape: ShapeModel, x: np.ndarray, per_part: int = 300,
                  seed: int = 0, parts=tuple(range(9)) + (HEAD,)) -> np.ndarray:  # fmt: skip
    """Points on the extended cylinders of ``shape`` (eq. 2-4) at pose ``x``, world metres."""
    rng = np.random.default_rng(seed)
    T9 = forward_kinematics(x, dims).transforms[0]
    out = []
    for q in parts:
        p = shape.part(q)
        T = T9[0] if q == HEAD else T9[q]
        z = rng.uniform(max(p.aoi_lo, 0.0), min(p.aoi_hi, p.length), per_part)
        th = rng.uniform(-np.pi, np.pi, per_part)
        front = np.cos(th) >= 0
        a = np.where(front, p.a_front, p.a_back)
        c = np.where(front, p.c_front, p.c_back)
        k = np.where(front, p.k_front, p.k_back)
        b = np.where(np.sin(th) >= 0, p.b_left, p.b_right)
        f = _profile(z, p.length, c, k)
        local = np.stack([a * f * np.cos(th), b * np.sin(th), z + p.z0], axis=1)
        out.append(local @ T[:3, :3].T + T[:3, 3])
    return np.concatenate(out)


DIMS = BodyDimensions.standard(1.75)
POSE = rest_pose()
POSE[[7, 11]] = 0.35  # arms a little away from the trunk


def test_off_is_the_shape_model_of_the_dimensions():
    a, b = body_shape(DIMS), ShapeModel.from_dimensions(DIMS)
    assert a == b
    c = body_shape(DIMS, 0.2)
    assert c.parts[0].b_left == c.parts[0].b_right == 0.2 and c.parts[1:] == b.parts[1:]


def test_the_trunk_prior_is_the_population_one_even_with_a_subject():
    narrow = BodyDimensions(**{**DIMS.as_dict(), "shoulder_width": 0.13 * 1.75})
    fit = BodyFit(BodyFitConfig(), narrow, subject_given=True)
    assert fit.mu["trunk_width"] == pytest.approx(TRUNK_WIDTH_RATIO * RATIOS["shoulder_width"] * 1.75)
    assert fit.mu["shoulder_width"] == pytest.approx(0.13 * 1.75)
    assert fit.s["shoulder_width"] == pytest.approx(0.02)  # subject_sigma: a measurement's error
    est = BodyFit(BodyFitConfig(population_sigma=0.1), DIMS, subject_given=False)
    assert est.s["shoulder_width"] == pytest.approx(0.1 * DIMS.shoulder_width)
    # the model tracked with: the subject's joints, the trunk at the prior's width
    assert fit.shape().parts[0].b_left == pytest.approx(fit.mu["trunk_width"])
    assert fit.dims.shoulder_width == pytest.approx(0.13 * 1.75)


def test_evidence_is_least_at_the_true_model():
    fit = BodyFit(BodyFitConfig(params=["trunk_width", "hip_width", "lower_arm", "upper_leg"]), DIMS, False)
    pts = surface_cloud(fit.dims, fit.shape(), POSE)
    rows = fit.costs(pts, POSE, alpha=1.0)
    for name, row in rows.items():
        assert row[2] == 0.0
        assert np.all(row >= -1e-6), (name, row)  # no move explains the true surface better
    assert rows["trunk_width"][0] > 0.05 and rows["trunk_width"][-1] > 0.05  # and moving costs


@pytest.mark.parametrize("true_width", [0.13, 0.19])
def test_the_trunk_width_converges_to_the_cloud(true_width):
    cfg = BodyFitConfig(every=1, update_every=2, points=600)
    fit = BodyFit(cfg, DIMS, subject_given=True)
    start = fit.value["trunk_width"]
    truth = surface_cloud(DIMS, body_shape(DIMS, true_width), POSE, seed=3)
    moved = 0
    for _ in range(60):
        moved += fit.observe(truth, POSE, score=1.0, alpha=1.0, sigma=0.35)
    assert moved > 0 and fit.updates == moved
    # within 6 % (the population prior pulls a little towards its mean), from 15-20 % off
    assert abs(fit.value["trunk_width"] - true_width) < 0.06 * true_width < abs(start - true_width) / 2
    assert fit.shape().parts[0].b_left == fit.value["trunk_width"]
    # the joints were not fitted: the subject's lengths are kept exactly
    assert fit.dims == DIMS


def test_frames_below_min_score_and_frames_between_are_not_observed():
    cfg = BodyFitConfig(every=2, update_every=1, min_score=0.9)
    fit = BodyFit(cfg, DIMS, subject_given=True)
    truth = surface_cloud(DIMS, body_shape(DIMS, 0.19), POSE)
    assert not fit.observe(truth, POSE, score=1.0, alpha=1.0, sigma=0.35)  # frame 1 of every 2
    assert not fit.observe(truth, POSE, score=0.5, alpha=1.0, sigma=0.35)  # frame 2, score too low
    assert not fit.observe(truth, np.full(22, np.nan), score=1.0, alpha=1.0, sigma=0.35)  # no pose
    assert fit.updates == 0 and fit._seen == 0
    assert fit.observe(truth, POSE, score=1.0, alpha=1.0, sigma=0.35) in (True, False)
    assert fit._seen == 0  # an update came (update_every 1) and reset the evidence


def test_the_prior_bounds_and_holds_without_evidence():
    cfg = BodyFitConfig(every=1, update_every=1, bound=0.1)
    fit = BodyFit(cfg, DIMS, subject_given=True)
    legs = surface_cloud(DIMS, fit.shape(), POSE, parts=(5, 6, 7, 8))  # no trunk point
    for _ in range(5):
        assert not fit.observe(legs, POSE, score=1.0, alpha=1.0, sigma=0.35)
    assert fit.value["trunk_width"] == fit.mu["trunk_width"]
    wide = surface_cloud(DIMS, body_shape(DIMS, 0.3), POSE, seed=1)
    for _ in range(20):
        fit.observe(wide, POSE, score=1.0, alpha=1.0, sigma=0.35)
    assert fit.value["trunk_width"] <= fit.mu["trunk_width"] * 1.1 + 1e-12


def test_a_moved_shoulder_reaims_the_upper_arm_at_the_elbow():
    fit = BodyFit(BodyFitConfig(params=["shoulder_width"]), DIMS, subject_given=True)
    T9 = forward_kinematics(POSE, DIMS).transforms[0]
    T = np.concatenate([T9, T9[:1]])
    values = {**fit.value, "shoulder_width": fit.value["shoulder_width"] + 0.04}
    T2 = fit._moved(T, "shoulder_width", values, fit.dims)
    for up, lo, side in ((1, 2, -1.0), (3, 4, 1.0)):
        R_t = T[0, :3, :3]
        assert np.allclose(T2[up, :3, 3], T[up, :3, 3] + side * 0.02 * R_t[:, 1])
        axis = T[lo, :3, 3] - T2[up, :3, 3]
        assert np.allclose(T2[up, :3, 2], axis / np.linalg.norm(axis))  # aimed at the old elbow
        assert np.allclose(T2[up, :3, :3] @ T2[up, :3, :3].T, np.eye(3))
        assert np.allclose(T2[lo, :3, :3], T[lo, :3, :3])  # the forearm keeps its direction
    assert np.array_equal(T2[[0, 5, 6, 7, 8, 9]], T[[0, 5, 6, 7, 8, 9]])


def test_config_keys_are_validated():
    cfg = parse_config({"tracker": {"body_fit": {"enabled": False, "params": ["trunk_width", "hip_width"]}}})
    assert cfg.tracker.body_fit.enabled is False
    assert cfg.tracker.body_fit.params == ["trunk_width", "hip_width"]
    assert parse_config({}).tracker is None or parse_config({}).tracker.body_fit.params == ["trunk_width"]
    for bad, key in (({"params": ["nose"]}, "tracker.body_fit.params"),
                     ({"stepp": 1}, "tracker.body_fit.stepp"),
                     ({"step": 0.5}, "tracker.body_fit.step"), ({"every": 0}, "tracker.body_fit.every"),
                     ({"subject_sigma": 0}, "tracker.body_fit")):  # fmt: skip
        with pytest.raises(ConfigError) as err:
            parse_config({"tracker": {"body_fit": bad}})
        assert key in str(err.value)
