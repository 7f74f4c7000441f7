"""The height of a subject without ``subject.yaml``: the median of the per-frame tops of the
cloud, counting only the frames whose top a standing adult could have (``tracker.filter.
height_in_range``)."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad import config as C
from mdcad.tracker.body import HEAD_TOP_MARGIN, HEIGHT_RANGE, HeightEstimator, estimate_height
from mdcad.tracker.config import TrackerConfig


def column(top: float, n: int = 400, seed: int = 0) -> np.ndarray:
    """A person-like column of points from the floor to ``top`` (m)."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.15, 0.15, n), rng.uniform(0.0, top, n)])


def test_estimate_is_the_cloud_top_plus_the_hair_margin():
    pts = column(1.70)
    assert estimate_height(pts) == pytest.approx(np.percentile(pts[:, 2], 99.7) + HEAD_TOP_MARGIN)
    assert 1.69 < estimate_height(pts) < 1.72
    with pytest.raises(ValueError, match="too few points"):
        estimate_height(pts[:10])


def test_frames_outside_the_adult_range_do_not_count():
    """A chair (top 0.9 m) and a wall joined to the person (2.5 m) the cloud held before the
    person came into the common view are no one's height: with ``in_range`` the estimate waits
    for frames of the person; without, the median takes the wall."""
    chair, wall, person = column(0.9, seed=1), column(2.5, seed=2), column(1.62, seed=3)
    gated, every = HeightEstimator(5, in_range=True), HeightEstimator(5)
    for pts in [chair, chair, wall, wall, wall, wall, person, person, person, person, person]:
        for est in (gated, every):
            if not est.ready:  # the tracker stops adding once the estimate is ready
                est.add(pts)
    assert every.ready and every.dimensions().height == pytest.approx(HEIGHT_RANGE[1])  # clipped wall
    assert gated.rejected == 6 and gated.ready
    assert gated.dimensions().height == pytest.approx(1.62 + HEAD_TOP_MARGIN, abs=0.02)
    fresh = HeightEstimator(3, in_range=True)
    for pts in [chair, wall, chair]:
        fresh.add(pts)
    assert not fresh.ready and fresh.values == []  # no frame of a person yet: not ready


def test_the_tracker_config_switches_the_range_check(tmp_path):
    assert TrackerConfig().filter.height_in_range is True
    f = tmp_path / "mdcad.yaml"
    f.write_text("tracker:\n  filter: {height_in_range: false}\n")
    assert C.load_config(f).tracker.filter.height_in_range is False
