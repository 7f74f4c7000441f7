"""tracker.publish_score: a pose explained less than it is reported lost (reason "low score"),
the same check for the first pose as for any other, and the track goes on as without it."""

import numpy as np
import pytest
from tracking_helpers import CAMS, DIMS, cfg, cloud, pose_a

from mdcad.tracker.pose import LOW_SCORE
from mdcad.tracker.tracker import Tracker


def test_an_unsure_pose_is_reported_lost_and_the_track_is_the_same():
    x = pose_a()
    gated = Tracker(cfg(publish_score=0.99), CAMS, subject=DIMS)
    free = Tracker(cfg(publish_score=0.0), CAMS, subject=DIMS)
    for i in range(3):
        pg, pf = gated.step(cloud(x, i, i / 30)), free.step(cloud(x, i, i / 30))
        assert not pf.lost and cfg().lost_score <= pf.score < 0.99 and "reason" not in pf.extra
        assert pg.lost and pg.extra == {"reason": LOW_SCORE} and pg.unsure, i  # the first pose too
        assert not pf.unsure
        assert pg.score == pf.score
        np.testing.assert_array_equal(pg.dof, pf.dof)  # only the report differs
    assert gated.initialisations == free.initialisations == 1  # no re-initialisation for it
    msg = pg.to_message()  # a POSE (and an mdcad track line): a lost pose carries no positions
    assert msg["reason"] == LOW_SCORE and msg["lost"] is True
    assert not {"markers", "joints", "dof", "bones", "unseen"} & set(msg)
    assert "markers" in pg.to_message(lost_positions=True)  # the live view shows where the track is
    assert "markers" in pf.to_message()


def test_a_pose_explained_enough_is_published():
    x = pose_a()
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    pose = tr.step(cloud(x))
    assert pose.score >= cfg().publish_score == 0.5 and not pose.lost and pose.extra == {}


def test_config_check():
    with pytest.raises(ValueError, match="tracker.publish_score must be in"):
        cfg(publish_score=1.5)


def test_a_pose_on_a_cluster_that_has_not_moved_is_reported_lost_while_marked_unconfirmed():
    """fusion.confirm_moves: a cloud sent ``unconfirmed`` (its cluster has not moved while
    something else does) gives a pose reported lost with reason "still", tracked as without
    the mark; a low score keeps its own reason."""
    from mdcad.fusion.cloud import PointCloud
    from mdcad.tracker.pose import STILL

    x = pose_a()

    def marked(i):
        c = cloud(x, i, i / 30)
        return PointCloud(c.points, c.camera_ids, c.t, c.seq, c.cameras, extra={"unconfirmed": i < 2})

    held = Tracker(cfg(), CAMS, subject=DIMS)
    free = Tracker(cfg(), CAMS, subject=DIMS)
    for i in range(4):
        ph, pf = held.step(marked(i)), free.step(cloud(x, i, i / 30))
        np.testing.assert_array_equal(ph.dof, pf.dof)  # only the report differs
        assert not pf.lost
        if i < 2:
            assert ph.lost and ph.extra == {"reason": STILL} and ph.unsure, i
            assert "markers" not in ph.to_message() and ph.to_message()["reason"] == STILL
        else:
            assert not ph.lost and ph.extra == {}, i
    low = Tracker(cfg(publish_score=0.99), CAMS, subject=DIMS).step(marked(0))
    assert low.lost and low.extra == {"reason": LOW_SCORE}
