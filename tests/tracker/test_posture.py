"""The posture prior (tracker.posture): a hypothesis's cost gains, per rad^2 by which the trunk
leans back or a shoulder or hip extends behind the body beyond the comfortable bounds, the
configured fraction of the frame's points; nothing inside the bounds, nothing when off."""

import numpy as np
import pytest
from tracking_helpers import DIMS, STAND_Z, cfg

from mdcad.model import rest_pose
from mdcad.model.kinematics import DOF_NAMES
from mdcad.tracker.apf import NormalPool
from mdcad.tracker.config import PostureConfig, TrackerConfig
from mdcad.tracker.filter import PartitionedFilter
from mdcad.tracker.state import Hypothesis


class _FixedCosts:
    """Every part's cost of every point, whatever the pose: the data term held fixed."""

    def __init__(self, n):
        self.C = np.tile(np.linspace(0.0, 1.0, n, dtype=np.float32), (9, 1))

    def set_shape(self, shape):
        pass

    def part_costs(self, W):
        return self.C.copy()


def _filter(n=200, **posture):
    c = cfg(posture=PostureConfig(**posture))
    f = PartitionedFilter(c, np.random.default_rng(0), NormalPool(np.random.default_rng(1)), _FixedCosts(n))
    f.set_dims(DIMS)
    return f


def _hyp(**angles_deg):
    x = rest_pose((0.0, 0.0, STAND_Z))
    for name, deg in angles_deg.items():
        x[DOF_NAMES.index(name)] = np.deg2rad(deg)
    return Hypothesis(x, {}, np.tile(np.eye(4), (9, 1, 1)))


def test_the_prior_costs_the_excess_beyond_each_bound_squared_times_weight_and_points():
    f = _filter(enabled=True, weight=0.05)
    data = float(np.linspace(0.0, 1.0, 200, dtype=np.float32).sum())
    assert f.cost(_hyp()) == pytest.approx(data)  # standing: inside every bound
    # within the bounds: a trunk 10 deg back, shoulders 40 deg and hips 10 deg behind
    assert f.cost(_hyp(pitch=-10, r_sh_flex=-40, l_sh_flex=-40, r_hip_flex=-10, l_hip_flex=-10)) == pytest.approx(data)
    # beyond: the trunk 25 deg back (10 over), the right shoulder 75 deg behind (30 over), the left hip 35 (20 over)
    excess = np.deg2rad([10.0, 30.0, 20.0])
    h = _hyp(pitch=-25, r_sh_flex=-75, l_hip_flex=-35)
    assert f.posture_cost(h.x, 200) == pytest.approx(0.05 * 200 * float(excess @ excess))
    assert f.cost(h) == pytest.approx(data + 0.05 * 200 * float(excess @ excess))
    # forwards is free however far: a bow, arms raised, a knee lifted
    assert f.posture_cost(_hyp(pitch=60, r_sh_flex=170, l_hip_flex=110).x, 200) == 0.0


def test_off_or_weightless_the_cost_is_the_clouds_alone():
    h = _hyp(pitch=-30, r_sh_flex=-80)
    for kw in ({}, {"enabled": False, "weight": 1.0}, {"enabled": True, "weight": 0.0}):
        f = _filter(**kw)
        assert f.posture_cost(h.x, 200) == 0.0
        assert f.cost(h) == pytest.approx(float(np.linspace(0.0, 1.0, 200, dtype=np.float32).sum()))


def test_the_bounds_are_configurable_and_checked():
    idx, lower = PostureConfig(trunk_back_deg=20, shoulder_back_deg=50, hip_back_deg=5).bounds()
    assert [DOF_NAMES[i] for i in idx] == ["pitch", "r_sh_flex", "l_sh_flex", "r_hip_flex", "l_hip_flex"]
    assert np.allclose(np.rad2deg(lower), [-20, -50, -50, -5, -5])
    assert TrackerConfig().posture.enabled is False
    for bad, key in (({"weight": -1.0}, "weight"), ({"trunk_back_deg": 120.0}, "trunk_back_deg"),
                     ({"hip_back_deg": -1.0}, "hip_back_deg")):  # fmt: skip
        with pytest.raises(ValueError, match=f"tracker.posture.{key}"):
            PostureConfig(**bad)
    with pytest.raises(ValueError, match="tracker.posture.enabled"):
        PostureConfig(enabled="yes")
