import json

import numpy as np
import pytest

from mdcad.errors import RecordingError
from mdcad.evaluation import evaluate, format_table, load_poses
from mdcad.formats.v1 import GroundTruth


def pose(t, markers, lost=False):
    names = ("RW", "LW", "RA", "LA")
    return {"class": "POSE", "seq": 0, "t": t, "lost": lost,
            "markers": {k: list(map(float, v)) for k, v in zip(names, markers, strict=True)}}


def test_table_counts_errors_lost_and_missing_samples():
    t = np.arange(10) / 30
    truth = np.zeros((10, 4, 3))
    gt = GroundTruth(t=t, markers=truth)
    offsets = [0.05, 0.12, 0.17, 0.30]  # one marker in each bin
    poses = []
    for i in range(8):  # samples 8 and 9 have no pose
        m = np.zeros((4, 3))
        m[:, 0] = offsets
        poses.append(pose(t[i] + 0.005, m, lost=(i == 7)))
    ev = evaluate(gt, poses)
    tab = ev.table()
    rw = tab["markers"]["RW"]
    assert rw["lt_0.10"] == pytest.approx(70.0)  # 7 of 10 samples tracked, all at 5 cm
    assert rw["ge_0.20"] == pytest.approx(30.0)  # lost (1) + no pose (2)
    assert rw["mean"] == pytest.approx(0.05)
    assert rw["mean_all"] == pytest.approx((7 * 0.05 + 3 * 0.20) / 10)
    la = tab["markers"]["LA"]
    assert la["lt_0.20"] == 0.0 and la["ge_0.20"] == 100.0 and la["mean"] == pytest.approx(0.30)
    assert tab["markers"]["Avg"]["mean"] == pytest.approx(np.mean(offsets))
    assert tab["lost_frames_pct"] == pytest.approx(30.0)
    assert "RW" in format_table(tab)


def test_samples_csv_gives_each_sample_and_leaves_lost_ones_empty():
    t = np.arange(4) / 30
    gt = GroundTruth(t=t, markers=np.zeros((4, 4, 3)))
    m = np.zeros((4, 3))
    m[:, 1] = [0.01, 0.02, 0.03, 0.25]
    ev = evaluate(gt, [pose(t[0], m), pose(t[1], m, lost=True), pose(t[2], m)])  # sample 3: no pose
    lines = ev.samples_csv().splitlines()
    assert lines[0] == "t,RW,LW,RA,LA"
    assert lines[1] == "0.000000,0.0100,0.0200,0.0300,0.2500"
    assert lines[2] == "0.033333,,,,"
    assert lines[4] == "0.100000,,,,"
    back = np.genfromtxt(lines[1:], delimiter=",")
    assert np.allclose(back[:, 0], t, atol=1e-6)
    assert np.array_equal(np.isnan(back[:, 1:]), np.isnan(ev.errors))
    assert np.allclose(back[[0, 2], 1:], ev.errors[[0, 2]], atol=5e-5)


def test_pose_further_than_20ms_does_not_count():
    gt = GroundTruth(t=np.array([0.0]), markers=np.zeros((1, 4, 3)))
    ev = evaluate(gt, [pose(0.021, np.zeros((4, 3)))])
    assert np.isnan(ev.errors).all()
    ev = evaluate(gt, [pose(0.019, np.zeros((4, 3)))])
    assert np.allclose(ev.errors, 0.0)


def test_bad_pose_files_are_named(tmp_path):
    p = tmp_path / "poses.jsonl"
    p.write_text('{"class": "POSE", "t": 0.1}\nnot json\n')
    with pytest.raises(RecordingError, match="line 2: not JSON"):
        load_poses(p)
    p.write_text(json.dumps({"class": "POSE", "t": "soon"}) + "\n")
    with pytest.raises(RecordingError, match="finite 't'"):
        load_poses(p)
    with pytest.raises(RecordingError, match="cannot read"):
        load_poses(tmp_path / "absent.jsonl")


def _moving_truth(n=10, speed=1.2):
    """Ground truth at k / 30 s of markers moving along x at ``speed`` m/s (marker j offset
    by j metres in y)."""
    t = np.arange(n) / 30
    markers = np.zeros((n, 4, 3))
    markers[:, :, 0] = speed * t[:, None]
    markers[:, :, 1] = np.arange(4)
    return GroundTruth(t=t, markers=markers)


def at_time(t, speed=1.2):
    m = np.zeros((4, 3))
    m[:, 0] = speed * t
    m[:, 1] = np.arange(4)
    return m


def test_pose_is_compared_with_the_truth_at_its_own_time():
    gt = _moving_truth()
    lag = 0.012  # a camera 12 ms after the ground truth's sample clock
    poses = [pose(t + lag, at_time(t + lag)) for t in gt.t[:-1]]  # the last would be past the truth
    ev = evaluate(gt, poses)
    assert np.isnan(ev.errors[-1]).all()  # no pose for the last sample (lost)
    assert np.allclose(ev.errors[:-1], 0.0, atol=1e-12)
    # the nearest-sample rule charges each pose with the 12 ms of motion: 1.2 m/s x 12 ms
    ev = evaluate(gt, poses, truth_at="sample")
    assert np.allclose(ev.errors[:-1], 1.2 * lag)
    # a pose right on the truth but stamped 12 ms early is 14.4 mm off, not 0
    early = [pose(t, at_time(t + lag)) for t in gt.t]
    assert np.allclose(evaluate(gt, early).errors, 1.2 * lag)


def test_truth_between_samples_and_unknown_markers():
    from mdcad.evaluation import truth_at_times

    gt = _moving_truth(4)
    gt.markers[2, 1] = np.nan  # marker LW unknown at sample 2
    got = truth_at_times(gt, np.array([1 / 60, 1 / 30, 2.5 / 30, -1.0, 9.0]))
    assert np.allclose(got[0, :, 0], 1.2 / 60)  # half way between samples 0 and 1
    assert np.allclose(got[1], gt.markers[1])  # on sample 1: that sample, its unknown neighbour aside
    assert np.isnan(got[2, 1]).all() and np.isfinite(got[2, [0, 2, 3]]).all()  # beside the unknown one
    assert np.allclose(got[3], gt.markers[0]) and np.allclose(got[4], gt.markers[3])  # outside: the ends
    with pytest.raises(ValueError, match="truth_at"):
        evaluate(gt, [], truth_at="nearest")
