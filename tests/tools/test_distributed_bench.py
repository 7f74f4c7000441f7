"""tools/distributed_bench.py: the live runs' configuration per mode and the figures it derives
from the pose streams (latency from ``age_ms``, the streams compared group by group, the
medians and spreads over repeated runs). No daemon is started here."""

import importlib.util
from pathlib import Path

import pytest

from mdcad.config import load_config

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("distributed_bench", ROOT / "tools" / "distributed_bench.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


def _config(tmp_path, lines):
    f = tmp_path / "c.yaml"
    f.write_text("\n".join(lines) + "\n")
    return load_config(f)


def test_the_fixed_mode_is_a_valid_config_with_fixed_work_and_no_skipping(tmp_path):
    cfg = _config(tmp_path, bench.daemon_sections("fixed", particles=300, tolerance=0.02))
    p = cfg.pipeline
    assert p.anytime is False and p.just_in_time is False and p.stall_s == 5.0
    assert p.track_queue >= 100000 and p.publish_queue >= 100000
    assert cfg.grouping.tolerance == 0.02 and cfg.grouping.deadline == 0.4
    assert cfg.grouping.max_ready >= 100000
    assert cfg.tracker.particles == 300
    d = _config(tmp_path, bench.daemon_sections("default"))
    assert d.pipeline.anytime is True and d.pipeline.just_in_time is True and d.pipeline.stall_s == 5.0
    assert d.tracker.particles == 2000  # the daemon's own default: the default mode changes no work
    with pytest.raises(ValueError):
        bench.daemon_sections("fast")


def test_latency_is_the_percentiles_of_the_poses_age():
    poses = [{"t": i / 30, "age_ms": float(a)} for i, a in enumerate(range(1, 101))]
    poses.append({"t": 4.0})  # a pose without age_ms is not counted
    lat = bench.pose_latency(poses)
    assert lat == {"p50": 50.5, "p99": 99.01, "n": 100}
    assert bench.pose_latency([{"t": 0.0}]) == {}


def _pose(t, x=0.0, lost=False):
    p = {"class": "POSE", "t": t, "lost": lost}
    if not lost:
        p["joints"] = {"pelvis": [x, 0.0, 1.0], "neck": [x, 0.0, 1.5]}
    return p


def test_pose_streams_are_compared_group_by_group():
    a = [_pose(0.0135), _pose(0.0468, 0.1), _pose(0.08, lost=True), _pose(0.1135, 0.2), _pose(0.15)]
    b = [_pose(0.0135), _pose(0.0468, 0.1004), _pose(0.08), _pose(0.1135, 0.23), _pose(0.1401)]
    c = bench.compare_poses(a, b)
    assert c["groups_a"] == 5 and c["groups_b"] == 5
    assert c["common"] == 4  # 0.15 and 0.1401: groups of different reference frames
    assert c["both_tracked"] == 3 and c["same"] == 2  # 0.4 mm is the same, 3 cm is not
    assert c["joint_diff_max_m"] == 0.03 and c["joint_diff_mean_m"] == round((0 + 0.0004 + 0.03) / 3, 4)
    same = bench.compare_poses(a, a)
    assert same["same"] == same["both_tracked"] == 4 and same["joint_diff_max_m"] == 0.0


def test_repeated_runs_give_medians_spread_and_the_added_latency():
    local = [{"mean_m": m, "latency_ms": {"p50": p50, "p99": p99}}
             for m, p50, p99 in ((0.048, 27.7, 83.8), (0.052, 30.0, 90.0), (0.045, 25.0, 80.0))]  # fmt: skip
    nodes = [{"mean_m": m, "latency_ms": {"p50": p50, "p99": p99}}
             for m, p50, p99 in ((0.050, 31.0, 85.0), (0.049, 33.0, 99.0), (0.060, 29.0, 95.0))]  # fmt: skip
    streams = [[_pose(0.0135, 0.0)], [_pose(0.0135, 0.002)], [_pose(0.0135, 0.0)]]
    s = bench.aggregate(local, nodes, streams, streams)
    assert s["runs"] == 3 and s["local_p50_ms"] == 27.7 and s["nodes_p50_ms"] == 31.0
    assert s["added_p50_ms"] == 3.3 and s["added_p99_ms"] == 11.2  # medians 95.0 - 83.8
    assert s["local_spread_m"] == 0.007 and s["nodes_spread_m"] == 0.011
    assert s["accuracy_delta_m"] == 0.002  # median 0.050 - median 0.048
    assert [c["same"] for c in s["local_vs_local"]] == [0, 1]  # run 2 is 2 mm off run 1, run 3 the same
    assert [c["same"] for c in s["nodes_vs_local"]] == [1, 1, 1]
    untracked, tracked = {"mean_m": None, "latency_ms": {}}, {"mean_m": 0.05, "latency_ms": {}}
    none = bench.aggregate([untracked], [tracked], [[]], [[]])
    assert none["accuracy_delta_m"] is None and none["local_spread_m"] is None
    assert none["added_p50_ms"] is None
