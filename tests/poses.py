"""Random poses of the tracker's model within its joint limits, shared by the tests of several
folders (the humanoid skeleton's, the VMC output's)."""

import numpy as np

from mdcad.model.kinematics import DOF, LOWER, UPPER, clamp_to_limits


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(LOWER), LOWER, -np.pi)
    hi = np.where(np.isfinite(UPPER), UPPER, np.pi)
    x = rng.uniform(lo, hi, (n, DOF))
    x[:, 0:2] = rng.uniform(-2.5, 2.5, (n, 2))
    x[:, 2] = rng.uniform(0.6, 1.1, n)
    return clamp_to_limits(x)
