"""The One Euro filter on published poses (mdcad.server.smoothing)."""

import numpy as np
import pytest

from mdcad.config import parse_config
from mdcad.errors import ConfigError
from mdcad.model.kinematics import DOF, forward_kinematics, rest_pose
from mdcad.model.subject import BodyDimensions
from mdcad.server.smoothing import OneEuroFilter, PoseSmoother, SmoothingConfig
from mdcad.tracker.pose import PoseEstimate


def test_constant_input_passes_unchanged_and_noise_is_reduced():
    f = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    assert np.allclose([f(np.array([2.0, -1.0]), n / 30)[0] for n in range(30)], 2.0)
    rng = np.random.default_rng(0)
    f.reset()
    x = rng.normal(0, 1.0, 600)
    y = np.array([f(np.array([v]), n / 30)[0] for n, v in enumerate(x)])
    # a first-order low-pass at 1 Hz sampled at 30 Hz keeps alpha/(2-alpha) of white noise's variance
    alpha = 1 / (1 + 30 / (2 * np.pi))
    assert np.var(y[30:]) == pytest.approx(alpha / (2 - alpha), rel=0.25)


def test_speed_raises_the_cutoff_lag_falls():
    """A ramp at 1 unit/s: the steady lag of a low-pass is 1/(2 pi fc) s; with beta the cut-off rises."""
    def lag(beta):
        f = OneEuroFilter(min_cutoff=1.0, beta=beta, d_cutoff=1.0)
        t = np.arange(300) / 30
        y = np.array([f(np.array([v]), v)[0] for v in t])
        return t[-1] - y[-1]

    assert lag(0.0) == pytest.approx(1 / (2 * np.pi), rel=0.05)
    # the speed is taken against the previous *filtered* value (as in Casiez et al.): with a lag of
    # L samples it reads (L + 1) units/s, so fc = 1 + (L + 1) and L = 30 / (2 pi fc) samples:
    # fc = 1 + sqrt(1 + 30 / (2 pi)) = 3.40 Hz
    fc = 1 + np.sqrt(1 + 30 / (2 * np.pi))
    assert lag(1.0) == pytest.approx(1 / (2 * np.pi * fc), rel=0.05)


def test_restarts_after_a_gap_or_time_going_back():
    f = OneEuroFilter()
    f(np.array([0.0]), 0.0)
    f(np.array([0.0]), 1 / 30)
    assert f(np.array([5.0]), 0.0)[0] == 5.0  # time went back: restart


def _pose(x, t, lost=False):
    return PoseEstimate(int(t * 30), t, lost, x,
                        forward_kinematics(x, BodyDimensions.standard(1.6)).joints[0])


def test_pose_smoother_keeps_a_model_pose_and_passes_lost_poses():
    sm = PoseSmoother(SmoothingConfig(json="one_euro"))
    rng = np.random.default_rng(1)
    base = rest_pose()
    out = [sm(_pose(base + rng.normal(0, 0.02, DOF), n / 30)) for n in range(20)]
    last = out[-1]
    np.testing.assert_allclose(last.joints,
                               forward_kinematics(last.dof, BodyDimensions.standard(1.6)).joints[0],
                               atol=1e-9)  # fmt: skip
    lost = PoseEstimate(20, 20 / 30, True, np.full(DOF, np.nan), np.full((14, 3), np.nan))
    assert sm(lost) is lost
    fresh = _pose(base + 1.0, 21 / 30)  # after a lost pose the filter restarts: no pull towards the past
    np.testing.assert_allclose(sm(fresh).dof, fresh.dof)
    far = _pose(base, 5.0)  # a gap longer than reset_after_s: restart too
    np.testing.assert_allclose(sm(far).dof, far.dof)


@pytest.mark.parametrize("section,key", [({"json": "kalman"}, "json"), ({"min_cutoff": 0}, "min_cutoff"),
                                         ({"beta": -1}, "beta"), ({"vmc": 3}, "vmc"),
                                         ({"jsn": "none"}, "jsn")])  # fmt: skip
def test_bad_smoothing_config_is_refused(section, key):
    with pytest.raises(ConfigError, match=key):
        parse_config({"smoothing": section})


def test_a_whole_turn_of_the_heading_is_no_movement():
    sm = PoseSmoother(SmoothingConfig(json="one_euro"))
    base = rest_pose(yaw=3.1)
    for n in range(10):
        sm(_pose(base, n / 30))
    turned = base.copy()
    turned[3] -= 2 * np.pi  # the same heading, one turn less
    out = sm(_pose(turned, 10 / 30))
    np.testing.assert_allclose(out.joints, _pose(base, 0).joints, atol=1e-9)
