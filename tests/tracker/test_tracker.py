"""The tracker's frame step through its public interface (step / estimate / finish, the pose
and counters it reports), on clouds of the tracker's own model (tests/synth.py).

Accuracy against a different body surface is measured on simulated recordings
(tools/accuracy.py, docs/accuracy.md; tests/golden/ keeps seeded pose streams)."""

import numpy as np
from tracking_helpers import CAMS, DIMS, STAND_Z, cfg, cloud, marker_error, pose_a

from mdcad.fusion.cloud import PointCloud
from mdcad.model import rest_pose
from mdcad.model.kinematics import PARTITIONS
from mdcad.tracker.tracker import Tracker


def test_initialisation_recovers_a_known_pose():
    x = pose_a()
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    est = tr.step(cloud(x))
    assert not est.lost
    err = marker_error(est, x)
    assert err.max() < 0.08, err
    assert est.score > 0.8 and tr.initialisations == 1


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
    assert tr.x is None
    # back, somewhere else and turned: re-initialised and tracked again
    y = rest_pose((-0.4, 0.3, STAND_Z), yaw=-1.2)
    y[9] = y[13] = 0.9  # elbows and knees bent: a pose whose front is not ambiguous
    y[17] = y[21] = 0.4
    est = tr.step(cloud(y, seq=30, t=1.5))
    assert not est.lost
    assert marker_error(est, y).max() < 0.15


def test_a_limb_that_jumps_is_refound_by_finish_after_the_pose_is_out():
    """estimate() reports the frame as the filter tracked it (the arm left behind: its points
    are beyond the diffusion's reach); finish() re-detects the arm from the uniform prior, and
    the next pose has it. step() is estimate() then finish(). With re-detection switched off
    (tracker.proposals.redetect.enabled: false) the arm stays behind."""
    x = pose_a()
    y = x.copy()
    y[list(PARTITIONS["rarm"])] = [-1.5, 0.3, 0.0, 1.2]  # the right arm swung up and out
    for enabled in (True, False):
        c = cfg(particles=1000)  # the search finds the arm on 12 of 12 seeds
        c.proposals.redetect.enabled = enabled
        tr = Tracker(c, CAMS, subject=DIMS)
        for i in range(4):
            tr.step(cloud(x, seq=i, t=i / 30))
        before = tr.redetections  # the first frames may have re-found a limb of the initial pose
        est = tr.estimate(cloud(y, seq=4, t=4 / 30))
        assert marker_error(est, y).max() > 0.4 and tr.redetections == before
        tr.finish()
        if not enabled:
            assert tr.redetections == 0 and marker_error(tr.x, y).max() > 0.4
            continue
        assert tr.redetections == before + 1
        assert marker_error(tr.x, y).max() < 0.1
        tr.finish()  # nothing left to do
        assert tr.redetections == before + 1
        assert marker_error(tr.step(cloud(y, seq=5, t=5 / 30)), y).max() < 0.1


def _track_then_jump(anchor: float):
    """Track pose_a still for 6 frames, then a frame 0.5 s later (a gap of 15 frames, a slow
    step or initialisation) with the body 0.6 m away: the estimates of the frames after it."""
    tr = Tracker(cfg(cloud_anchor=anchor), CAMS, subject=DIMS)
    x = pose_a()
    for i in range(6):
        tr.step(cloud(x, seq=i, t=i / 30))
    inits = tr.initialisations
    y = x.copy()
    y[0] += 0.6
    out = [tr.step(cloud(y, seq=6 + k, t=0.7 + k / 30)) for k in range(3)]
    return tr, inits, y, out


def test_after_a_gap_the_cloud_anchor_catches_up_with_the_body_without_a_search():
    """tracker.cloud_anchor: after a gap longer than the motion model bridges, a tenth of the
    torso's particles starts where the cloud puts the pelvis; the track follows the body at
    once. Without it the same frames are lost (the random walk does not reach 0.6 m)."""
    tr, inits, y, out = _track_then_jump(0.1)
    assert not out[0].lost and tr.initialisations == inits
    assert marker_error(out[-1], y).max() < 0.12
    _, _, _, plain = _track_then_jump(0.0)
    assert plain[0].lost


def test_the_cloud_anchor_leaves_a_track_that_keeps_up_alone():
    """While the track explains its frames at camera rate the anchor draws nothing: the run is
    the same with it and without it, to the last bit."""
    runs = []
    for anchor in (0.1, 0.0):
        tr = Tracker(cfg(cloud_anchor=anchor), CAMS, subject=DIMS)
        x = pose_a()
        poses = []
        for i in range(8):
            x = x.copy()
            x[0] += 0.02
            poses.append(tr.step(cloud(x, seq=i, t=i / 30)).dof)
        runs.append(np.array(poses))
    assert np.array_equal(runs[0], runs[1])


def _switch_to_another(new_person: bool, flag: bool):
    """Track pose_a for 4 frames, then the fusion sends another person 1.5 m away, turned (a
    still cluster let go for one that moves): the tracker's initialisations after its first
    frame, and the poses of the 3 frames."""
    tr = Tracker(cfg(new_person=new_person), CAMS, subject=DIMS)
    x = pose_a()
    for i in range(4):
        tr.step(cloud(x, seq=i, t=i / 30))
    inits = tr.initialisations
    y = rest_pose((-1.3, 0.5, STAND_Z), yaw=-1.2)
    y[9] = y[13] = 0.9
    y[17] = y[21] = 0.4
    out = []
    for k in range(3):
        c = cloud(y, seq=4 + k, t=(4 + k) / 30)
        if flag and k == 0:
            c.extra["new_person"] = True
        out.append((tr.step(c), tr.initialisations - inits))
    return out, y


def test_a_cluster_taken_afresh_is_not_traded_for_a_candidate_near_the_old_track():
    """The fusion lets a still cluster go for one that moves and sends the old one (or a piece
    of it) among the candidates: the track's nearness to it is no evidence, the tracker searches
    the cloud sent (with tracker.new_person; the candidate nearest the track was followed
    instead, and the search ran on it)."""
    tr = Tracker(cfg(), CAMS, subject=DIMS)
    x = pose_a()
    for i in range(4):
        tr.step(cloud(x, seq=i, t=i / 30))
    y = rest_pose((-1.3, 0.5, STAND_Z), yaw=-1.2)
    old = np.asarray(cloud(x).points)
    out = []
    for k in range(3):
        c = cloud(y, seq=4 + k, t=(4 + k) / 30)
        c.extra["candidates"] = [{"points": old, "centroid": old.mean(axis=0)}]
        if k == 0:
            c.extra["new_person"] = True
        out.append(tr.step(c))
    assert out[0].lost
    assert all(not o.lost and marker_error(o, y).max() < 0.1 for o in out[1:])


def test_a_cluster_taken_afresh_is_searched_at_its_first_lost_frame():
    """tracker.new_person: the first frame of a cluster the fusion took afresh
    (extra["new_person"]) is lost to the track of the one before; the search runs in that
    frame's finish (the next frame is tracked from it) instead of after lost_frames (3) lost
    frames. Off, or without the flag, the cloud anchor pulls the old track onto the new person
    in the second frame: it explains most of the points, so no search follows, and faces
    the old track's way (0.9 m off)."""
    out, y = _switch_to_another(True, True)
    assert out[0][0].lost and out[0][1] == 1  # searched in the first frame's finish
    assert all(not o[0].lost and marker_error(o[0], y).max() < 0.1 for o in out[1:])
    for new_person, flag in ((False, True), (True, False)):
        out, _ = _switch_to_another(new_person, flag)
        assert [o[1] for o in out] == [0, 0, 0] and not out[2][0].lost
        assert marker_error(out[2][0], y).max() > 0.5
