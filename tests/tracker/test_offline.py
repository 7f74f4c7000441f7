import numpy as np
import pytest

from mdcad.sensors.base import Frame
from mdcad.tracker.offline import iter_groups, prefetch


def test_prefetch_keeps_order_and_reraises():
    assert list(prefetch(range(100), depth=3)) == list(range(100))

    def broken():
        yield 1
        raise RuntimeError("disk gone")

    it = prefetch(broken())
    assert next(it) == 1
    with pytest.raises(RuntimeError, match="disk gone"):
        next(it)


def test_prefetch_stops_its_producer_when_closed():
    produced = []

    def endless():
        i = 0
        while True:
            produced.append(i)
            yield i
            i += 1

    it = prefetch(endless(), depth=2)
    assert [next(it) for _ in range(5)] == [0, 1, 2, 3, 4]
    it.close()
    n = len(produced)
    assert n < 20
    import time

    time.sleep(0.2)
    assert len(produced) <= n + 1


def test_iter_groups_streams_pairs_of_two_cameras():
    depth = np.zeros((2, 2), np.float32)
    frames = []
    for k in range(10):
        for cam, off in (("a", 0.0), ("b", 0.01)):
            t = k / 30 + off
            frames.append(Frame(cam, k, t, t, t, depth))
    frames.sort(key=lambda f: f.t)
    groups = list(iter_groups(iter(frames), ["a", "b"]))
    assert len(groups) == 10
    assert all(set(g.frames) == {"a", "b"} for g in groups)
    assert [g.frames["a"].seq for g in groups] == list(range(10))


def test_iter_poses_fusing_on_its_own_thread_gives_the_same_poses(sim_recording):
    """``overlap`` (fusion on its own thread, the default) changes where the time goes, not
    the clouds or the poses; the stage times add up in both modes and ``max_frames`` holds."""
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.offline import StageTimes, iter_poses
    from mdcad.tracker.tracker import Tracker

    out = {}
    for overlap in (True, False):
        rec = open_offline(sim_recording)
        tracker = Tracker(TrackerConfig(particles=150, init_layers=3, device="numpy"), rec.cameras,
                          subject=rec.subject)  # fmt: skip
        times = StageTimes()
        poses = [(cloud.seq, len(cloud.points), pose.dof.copy())
                 for cloud, pose in iter_poses(rec, tracker, times=times, max_frames=12, overlap=overlap)]
        assert times.frames == len(poses) == 12 and times.overlapped is overlap
        assert times.fusion > 0 and times.track > 0 and times.read >= 0
        out[overlap] = poses
    for (s1, n1, x1), (s2, n2, x2) in zip(out[True], out[False], strict=True):
        assert s1 == s2 and n1 == n2 and np.array_equal(x1, x2, equal_nan=True)


def test_iter_poses_with_a_stride_tracks_every_k_th_group(sim_recording):
    """``stride`` k: the groups a tracker slower than the cameras gets; the clouds are those of
    every k-th group (their seqs and points as with stride 1), and a stride below 1 is refused."""
    import pytest

    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.offline import iter_poses
    from mdcad.tracker.tracker import Tracker

    def clouds(stride, frames):
        rec = open_offline(sim_recording)
        tracker = Tracker(TrackerConfig(particles=50, init_layers=2, device="numpy"), rec.cameras,
                          subject=rec.subject)  # fmt: skip
        return [(c.seq, len(c.points)) for c, _ in iter_poses(rec, tracker, max_frames=frames, stride=stride)]

    every = clouds(1, 24)
    assert clouds(3, 8) == every[::3]  # more frames than the follow hints' lag: no wait on them
    with pytest.raises(ValueError, match="stride"):
        clouds(0, 1)


def test_offline_configs_take_the_file_then_the_flags():
    """Defaults without a config; the file's sections; particles / seed / device replaced only
    where given."""
    from mdcad.config import parse_config
    from mdcad.fusion.fusion import FusionConfig
    from mdcad.fusion.grouping import GroupingConfig
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.offline import offline_configs

    t, f, g = offline_configs(None)
    assert (t, f, g) == (TrackerConfig(), FusionConfig(), GroupingConfig())
    cfg = parse_config({"tracker": {"particles": 700, "seed": 4}})
    t, _, _ = offline_configs(cfg)
    assert (t.particles, t.seed) == (700, 4)
    t, _, _ = offline_configs(cfg, particles=300, device="numpy")
    assert (t.particles, t.seed, t.device) == (300, 4, "numpy")


class _Exports:
    active = False

    def __init__(self):
        self.discarded = False

    def discard(self):
        self.discarded = True


def test_track_to_file_writes_one_pose_per_frame_and_keeps_the_old_file_on_an_error(sim_recording, tmp_path):
    import json

    from mdcad.outputs import OutputFile
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.offline import track_to_file
    from mdcad.tracker.tracker import Tracker

    def tracker(rec):
        return Tracker(TrackerConfig(particles=150, init_layers=3, device="numpy"), rec.cameras,
                       subject=rec.subject)  # fmt: skip

    rec = open_offline(sim_recording)
    seen = []
    path = tmp_path / "poses.jsonl"
    run = track_to_file(rec, tracker(rec), OutputFile(path), _Exports(), max_frames=10,
                        progress=lambda i, el, lost: seen.append(i))  # fmt: skip
    lines = path.read_text().splitlines()
    assert run.written == run.times.frames == len(lines) == 10 and not run.interrupted
    assert seen == [5, 10] and run.lost == sum(bool(json.loads(x).get("lost")) for x in lines)
    assert [json.loads(x)["seq"] for x in lines] == sorted(json.loads(x)["seq"] for x in lines)
    assert run.low_score == sum(json.loads(x).get("reason") == "low score" for x in lines)

    # every pose too unsure to publish (tracker.publish_score above any fit): all lost, counted
    unsure = Tracker(TrackerConfig(particles=150, init_layers=3, device="numpy", publish_score=1.0),
                     rec.cameras, subject=rec.subject)  # fmt: skip
    run = track_to_file(open_offline(sim_recording), unsure, OutputFile(tmp_path / "u.jsonl"), _Exports(),
                        max_frames=4)  # fmt: skip
    msgs = [json.loads(x) for x in (tmp_path / "u.jsonl").read_text().splitlines()]
    assert run.lost == run.low_score == len(msgs) == 4
    assert all(m["lost"] and m["reason"] == "low score" and "markers" not in m for m in msgs)

    def fail(i, el, lost):
        raise RuntimeError("disk gone")

    rec, exports = open_offline(sim_recording), _Exports()
    with pytest.raises(RuntimeError, match="disk gone"):
        track_to_file(rec, tracker(rec), OutputFile(path), exports, max_frames=10, progress=fail)
    assert exports.discarded and len(path.read_text().splitlines()) == 10  # the earlier file stays
    assert not list(tmp_path.glob(".*partial*"))
