"""The loose garment (tracker.garment): a skirt's or a coat's points are held from the legs. The
fit finds a flared skirt's shell and no shell around bare legs, standing or striding; the shell
is a row of the legs' base costs only; the hypothesis's cost counts the shell as explained; a
tracked bare body holds no shell; the configuration is checked."""

import re

import numpy as np
import pytest
from test_support import _skirted
from tracking_helpers import CAMS, DIMS, STAND_Z, cfg, cloud

from mdcad.model import rest_pose
from mdcad.model.kinematics import PARTITION_PARTS
from mdcad.tracker.config import GarmentConfig, TrackerConfig
from mdcad.tracker.filter import LIMBS, fit_garment, other_parts_costs
from mdcad.tracker.tracker import Tracker

G = GarmentConfig(enabled=True)


def _filter(**kw):
    tr = Tracker(cfg(**kw), CAMS, subject=DIMS)
    tr.filter.set_dims(DIMS)
    return tr.filter


def _legs_reach(filt):
    return DIMS.hip_width / 2 + filt.shape.parts[PARTITION_PARTS["rleg"][0]].b_right


def test_the_fit_finds_a_flared_skirt_and_not_its_shins():
    filt = _filter()
    x = rest_pose((0.1, -0.1, STAND_Z), yaw=0.4)
    pts = np.asarray(_skirted(x, np.random.default_rng(3), 0, 0.0).points, dtype=np.float64)
    mask = fit_garment(pts - x[0:3], DIMS.scale, DIMS.upper_leg, _legs_reach(filt), G)
    assert mask is not None
    rel = pts - x[0:3]
    rho = np.hypot(rel[:, 0], rel[:, 1])
    band = (rel[:, 2] < -G.top * DIMS.scale) & (rel[:, 2] > -G.reach * DIMS.upper_leg)
    on_skirt = band & (rho > 0.2)
    assert mask[on_skirt].mean() > 0.8  # the shell holds the skirt's points in the band...
    assert not mask[rel[:, 2] < -0.6].any()  # ...and none of the shins below its hem
    assert not mask[rel[:, 2] >= G.waist * DIMS.scale].any()  # nor the trunk above the waist


@pytest.mark.parametrize("pose", ["standing", "striding", "legs apart"])
def test_bare_legs_are_no_garment(pose):
    filt = _filter()
    x = rest_pose((0.0, 0.0, STAND_Z))
    if pose == "striding":
        x[14:18] = [0.5, 0.0, 0.0, 0.3]  # right hip flexed forwards, knee bent
        x[18:22] = [-0.4, 0.0, 0.0, 0.2]  # left hip extended backwards
    elif pose == "legs apart":
        x[14:18] = [0.0, 0.35, 0.0, 0.0]
        x[18:22] = [0.0, -0.35, 0.0, 0.0]
    pts = np.asarray(cloud(x).points, dtype=np.float64)
    assert fit_garment(pts - x[0:3], DIMS.scale, DIMS.upper_leg, _legs_reach(filt), G) is None


def test_the_shell_is_a_row_of_the_legs_base_costs_only():
    rng = np.random.default_rng(0)
    C = rng.uniform(0.0, 1.0, (9, 50))
    head = np.ones(50)
    garment = np.where(np.arange(50) < 10, 0.0, 1.0)
    with_g = other_parts_costs(C, head, LIMBS, garment)
    without = other_parts_costs(C, head, LIMBS)
    for name in LIMBS:
        if name.endswith("leg"):
            assert np.all(with_g[name][:10] == 0.0)
            assert np.array_equal(with_g[name][10:], without[name][10:])
        else:
            assert np.array_equal(with_g[name], without[name])


def test_the_hypothesis_cost_counts_the_shell_as_explained():
    x = rest_pose((0.1, -0.1, STAND_Z), yaw=0.4)
    costs = {}
    for on in (True, False):
        tr = Tracker(cfg(garment=GarmentConfig(enabled=on)), CAMS, subject=DIMS)
        tr.step(_skirted(x, np.random.default_rng(4), 0, 0.0))
        costs[on] = (tr.filter.cost(tr.h), tr.filter.explained(tr.h), tr.filter.garment_frames)
    assert costs[True][2] >= 1 and costs[False][2] == 0
    assert costs[True][0] < costs[False][0] and costs[True][1] > costs[False][1]


@pytest.mark.parametrize("key,value,text", [("top", -0.1, ">= 0"), ("reach", 0.0, "> 0"), ("tol", 0.0, "> 0"),
                                            ("sectors", 2, ">= 4"), ("min_sectors", 20, "in [1, sectors]"),
                                            ("min_points", 0, ">= 1")])
def test_garment_config_is_checked(key, value, text):
    with pytest.raises(ValueError, match=re.escape(f"tracker.garment.{key}: must be {text}")):
        GarmentConfig(**{key: value})
    with pytest.raises(ValueError, match="tracker.garment.enabled"):
        GarmentConfig(enabled="yes")
    assert not TrackerConfig().garment.enabled  # off by default (docs/tracking.md)


def test_no_skirt_no_shell_on_a_tracked_bare_body():
    x = rest_pose((0.0, 0.0, STAND_Z))
    tr = Tracker(cfg(garment=G), CAMS, subject=DIMS)
    for i in range(3):
        tr.step(cloud(x, i, i / 30))
    assert tr.filter.garment_frames == 0
