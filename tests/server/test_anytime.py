"""Anytime tracking and the POSE contract (issue 20, items 1 and 4): the budget controller, the
pipeline fitting a tracker's work to the frame budget, ``t`` strictly increasing with ``seq``, lost
poses without positions, no pose before the track is confirmed, the stream's rate while the
tracker is busy on a lost track."""

from __future__ import annotations

import time

import numpy as np
import pytest
from daemon_helpers import SyntheticSource, fake_parts, started

from mdcad.config import PipelineConfig, default_config
from mdcad.fusion.grouping import FrameGrouper
from mdcad.sensors.base import Frame
from mdcad.server.client import PoseClient
from mdcad.tracker.budget import UP_FRAMES, BudgetController, Work, ladder
from mdcad.tracker.config import TrackerConfig
from mdcad.tracker.pose import LOW_SCORE, PoseEstimate

CEILING = Work(2000, 2, 2500)


# ------------------------------------------------------------------------------ the controller
def test_ladder_starts_at_the_ceiling_and_only_goes_down():
    levels = ladder(CEILING, min_particles=100)
    assert levels[0] == CEILING
    units = [w.units() for w in levels]
    assert all(a > b for a, b in zip(units[:-1], units[1:], strict=True))
    assert all(w.particles <= CEILING.particles and w.layers <= CEILING.layers and w.points <= CEILING.points
               for w in levels)  # fmt: skip
    assert levels[-1].particles == 100 and levels[-1].layers == 1 and levels[-1].points == 1250
    with pytest.raises(ValueError):
        Work(0, 2, 100)


def _run(ctrl: BudgetController, cost, frames: int) -> list[Work]:
    """Frames whose time is ``cost(work)``; returns the work of each."""
    done = []
    for _ in range(frames):
        w = ctrl.work
        done.append(w)
        ctrl.observe(cost(w))
    return done


def test_controller_fits_the_budget_and_comes_back_to_the_ceiling():
    def slow(w):  # a loaded machine: the ceiling takes 90 ms, a fifth of it fixed
        return 0.018 + 0.072 * w.units() / CEILING.units()

    def fast(w):  # the load gone: the ceiling takes 20 ms
        return 0.004 + 0.016 * w.units() / CEILING.units()

    ctrl = BudgetController(CEILING, 1 / 30)
    done = _run(ctrl, slow, 60)
    assert done[0] == CEILING and ctrl.level > 0
    assert "over budget" in ctrl.status()["reason"] and ctrl.status()["budget_ms"] == 33.3
    # within a few frames every frame fits the budget, and it stays at the most work that fits
    assert all(slow(w) <= 1 / 30 for w in done[5:])
    fitting = [i for i, w in enumerate(ctrl.levels) if slow(w) <= 0.85 / 30]
    assert ctrl.level <= fitting[0] + 1
    done = _run(ctrl, fast, 40 * UP_FRAMES)
    assert done[-1] == CEILING and ctrl.status()["reason"] == "ceiling" and ctrl.reduced > 0


def test_controller_does_not_flutter_on_a_level_that_just_fits():
    def cost(w):  # only the ceiling is over the target
        return 0.030 if w == CEILING else 0.020

    ctrl = BudgetController(CEILING, 1 / 30)
    done = _run(ctrl, cost, 400)
    over = sum(w == CEILING for w in done)
    assert 1 <= over <= 12  # each try at the ceiling waits twice as long as the one before


def test_controller_disabled_keeps_the_ceiling():
    ctrl = BudgetController(CEILING, 1 / 30, enabled=False)
    assert set(_run(ctrl, lambda w: 1.0, 20)) == {CEILING} and ctrl.status()["level"] == 0
    with pytest.raises(ValueError):
        BudgetController(CEILING, 0)


def test_a_loaded_machine_s_scatter_does_not_send_the_work_back_to_the_ceiling():
    """Frame times that scatter several-fold at one level (a loaded machine: log-normal, sigma 0.6,
    seeded) around 60 ms that no level removes plus 40 ms of the ceiling's work: no level fits the
    33 ms budget. The fixed part is fitted to the levels' medians, so a few slow frames at one
    level do not make every level look as fast as the lowest (a line through the raw frames went
    back to the ceiling, 100 ms a frame, for a tenth of frames 100-300 with seed 0); and where the
    work per frame is most of it (20 ms fixed, 200 ms of work), the fit finds the fixed part."""

    def run(fixed_s, work_s, seed, frames=300):
        rng = np.random.default_rng(seed)
        ctrl = BudgetController(CEILING, 1 / 30)
        levels = []
        for _ in range(frames):
            levels.append(ctrl.level)
            t = (fixed_s + work_s * ctrl.work.units() / CEILING.units()) * float(rng.lognormal(0.0, 0.6))
            ctrl.observe(t, cloud_points=2500)
        return np.array(levels[100:]), ctrl

    for seed in range(6):
        levels, ctrl = run(0.06, 0.04, seed)
        assert np.mean(levels == 0) <= 0.05 and np.median(levels) >= 3, (seed, np.bincount(levels))
        assert ctrl.status()["reason"].startswith("no level fits")
        levels, ctrl = run(0.02, 0.2, seed)
        assert 0.05 <= ctrl.fixed <= 0.2 and np.median(levels) >= 7, (seed, ctrl.fixed)  # truth 0.09


# ------------------------------------------------------------------------------ the pipeline
class WorkTracker:
    """TEST DOUBLE: a tracker that takes its work (``set_work``); a frame takes ``per_particle``
    seconds per particle and layer. ``lost_at``: step numbers reported lost; ``finish_s``: time of
    ``finish`` after a lost step."""

    def __init__(self, per_particle=0.0, lost_at=(), finish_s=0.0, first_s=0.0):
        self.config = TrackerConfig()
        self.per_particle = per_particle
        self.lost_at = set(lost_at)
        self.finish_s = finish_s
        self.first_s = first_s  # the first step's time (an initialisation)
        self.work = Work(self.config.particles, self.config.layers, self.config.max_points)
        self.work_done: dict = {}
        self.steps = 0
        self.initialisations = 0
        self._lost = False

    def set_work(self, work):
        self.work = work

    def estimate(self, cloud):
        time.sleep(self.per_particle * self.work.particles * self.work.layers)
        if self.steps == 0:
            time.sleep(self.first_s)
        self.steps += 1
        self.work_done = {"particles": self.work.particles, "layers": self.work.layers, "points": 7}
        self._lost = self.steps in self.lost_at
        joints = np.ones((14, 3))
        joints[:, 0] = self.steps
        return PoseEstimate(cloud.seq, cloud.t, self._lost, np.zeros(22), joints, 1.0, 7)

    def finish(self):
        if self._lost:
            time.sleep(self.finish_s)


def test_the_work_shrinks_to_hold_camera_rate_and_status_says_why():
    parts = fake_parts()
    parts.tracker = WorkTracker(per_particle=20e-6)  # the ceiling: 80 ms a frame (2000 particles, 2 layers)
    d = started(parts=parts)
    try:
        time.sleep(4.0)
        st = d.status()
    finally:
        d.stop()
    from protocol_check import VALIDATOR

    VALIDATOR.validate(st)
    work = st["work"]
    assert work["level"] > 0 and work["particles"] < 2000 and work["points"] == 7  # as done
    # over budget (or, on a machine so loaded that the frame's fixed part alone is over it, no
    # level fits and the work stops where less would buy little)
    assert work["reason"].startswith(("over budget", "no level fits")) and work["budget_ms"] == 33.3
    assert work["reduced"] >= 10
    w = parts.tracker.work
    assert w.particles * w.layers * 20e-6 <= 1 / 30 or work["reason"].startswith("no level fits")


def test_anytime_off_keeps_the_configured_work():
    cfg = default_config()
    cfg.pipeline = PipelineConfig(anytime=False)
    parts = fake_parts()
    parts.tracker = WorkTracker(per_particle=20e-6)
    d = started(cfg, parts=parts)
    try:
        time.sleep(1.5)
        st = d.status()
    finally:
        d.stop()
    assert st["work"]["level"] == 0 and st["work"]["particles"] == 2000 and st["work"]["reason"] == "ceiling"


class LaggingSource(SyntheticSource):
    """TEST DOUBLE: a camera whose capture times run ``lag`` s behind its arrival (another
    clock, a slow driver): groups whose reference it is have an earlier ``t``."""

    kind = "test-lagging"

    def __init__(self, name, camera, lag):
        super().__init__(name, camera)
        self.lag = lag

    def read(self, timeout=1.0):
        f = super().read(timeout)
        if f is None:
            return None
        return Frame(f.camera, f.seq, f.t - self.lag, f.host_ts, f.device_ts, f.depth_m)


def _poses(d, count):
    host, port = d.server.address
    with PoseClient(host, port, timeout=2) as c:
        c.subscribe()
        return list(c.poses(count=count, idle_timeout=20))


def test_t_strictly_increases_with_seq_when_the_cameras_clocks_disagree():
    parts = fake_parts()
    parts.sources[1] = LaggingSource("c1", parts.cameras["c1"], lag=0.05)
    parts.grouper = FrameGrouper(["c0", "c1"])
    d = started(parts=parts)
    try:
        poses = _poses(d, 40)
    finally:
        d.stop()
    seqs, ts = [p["seq"] for p in poses], [p["t"] for p in poses]
    assert all(b > a for a, b in zip(seqs[:-1], seqs[1:], strict=True))
    assert all(b > a for a, b in zip(ts[:-1], ts[1:], strict=True))
    # whether a group with an earlier t arises (then skipped, counted in drops.stale) depends on the
    # cameras' arrival order at start-up: on a quiet machine often none does, so it is not asserted


class ScriptedGrouper:
    """TEST DOUBLE: hands out the given groups one by one, nothing newer meanwhile."""

    def __init__(self, groups):
        self.groups = list(groups)

    def get(self, timeout=None):
        return self.groups.pop(0) if self.groups else None

    def poll(self, now=None):
        return []

    def push(self, frame):
        pass


def _lagging_groups():
    """Groups of the real grouper from frames pushed at given host times: camera c1 stamps its
    capture 50 ms behind its arrival. The reference of a group is the frame that arrived first,
    so a group that c1 opens has a ``t`` 50 ms earlier than the one c0 opened before it."""
    cam = fake_parts().cameras["c0"]
    depth = np.zeros((cam.height, cam.width), np.float32)
    grouper = FrameGrouper(["c0", "c1"])
    arrivals = [("c0", 0.000), ("c1", 0.005),  # c0 first: t = 0.000
                ("c1", 0.030), ("c0", 0.036),  # c1 first: t = -0.020, before the last group's
                ("c0", 0.066), ("c1", 0.070),  # c0 first: t = 0.066
                ("c0", 0.100), ("c1", 0.104)]  # fmt: skip
    groups = []
    for i, (name, host) in enumerate(arrivals):
        t = host - (0.05 if name == "c1" else 0.0)
        grouper.push(Frame(name, i, t, host, t, depth), now=host)
        groups += grouper.poll(now=host)
    groups += grouper.poll(now=1.0)
    return groups


def test_a_group_captured_before_the_last_tracked_one_is_skipped():
    """Deterministic: the groups go through the pipeline's own fuse, track and publish steps one
    at a time (no threads, no cameras): the group whose ``t`` is not after the last tracked one is
    never fused nor tracked, counted in ``drops.stale``, and ``t`` strictly increases with ``seq``."""
    groups = _lagging_groups()
    assert [g.reference for g in groups] == ["c0", "c1", "c0", "c0"]
    assert [round(g.t, 3) for g in groups] == [0.0, -0.02, 0.066, 0.1]
    from mdcad.fusion.cloud import PointCloud
    from mdcad.server.pipeline import Pipeline

    fused, sent = [], []

    def fuse(group):
        fused.append(group.t)
        return PointCloud(np.zeros((7, 3), np.float32), np.zeros(7, np.uint8), group.t, group.seq)

    tracker = WorkTracker()
    cfg = PipelineConfig(just_in_time=False, startup_wait_s=0.0, confirm_frames=0)
    pipe = Pipeline([], ScriptedGrouper(groups), fuse, tracker, sent.append, cfg)
    for _ in groups:
        pipe._fuse_step()
        pipe._track_step()
        pipe._publish_step()
    assert [round(t, 3) for t in fused] == [0.0, 0.066, 0.1]  # the stale group was not fused
    assert tracker.steps == 3 and pipe.stale == 1 and pipe.status()["drops"]["stale"] == 1
    assert [round(p.t, 3) for p in sent] == [0.0, 0.066, 0.1] and [p.seq for p in sent] == [0, 2, 3]
    # a pose whose t is not after the last one sent (however it got there) is not published either
    pipe.publish_q.put((PoseEstimate(9, 0.05, True, np.zeros(22), np.zeros((14, 3))), 0.0))
    pipe._publish_step()
    assert len(sent) == 3 and pipe.stale == 2


class InitialisingTracker(WorkTracker):
    """TEST DOUBLE: the first step is an initialisation taking ``first_s`` (counted as one)."""

    def estimate(self, cloud):
        if self.steps == 0:
            self.initialisations += 1
        return super().estimate(cloud)


class SearchingTracker(InitialisingTracker):
    """TEST DOUBLE: says the work of its last step in tracked frames, as AnytimeTracker does: the
    first step's search did ``search_frames`` tracked frames' work."""

    def __init__(self, search_frames, **kw):
        super().__init__(**kw)
        self.search_frames = search_frames
        self.step_frames = 1.0

    def estimate(self, cloud):
        self.step_frames = 1.0 + (self.search_frames if self.steps == 0 else 0.0)
        return super().estimate(cloud)


def _two_steps(tracker):
    from mdcad.fusion.cloud import PointCloud
    from mdcad.server.pipeline import Pipeline

    pipe = Pipeline([], ScriptedGrouper([]), None, tracker, lambda p: None,
                    PipelineConfig(startup_wait_s=0.0))  # fmt: skip
    seen = []
    for seq in range(2):
        pipe.track_q.put(PointCloud(np.zeros((7, 3), np.float32), np.zeros(7, np.uint8), 0.1 * seq, seq))
        pipe._track_step()
        seen.append((pipe.budget.frames, pipe.budget.level, pipe.budget.status().get("frame_ms")))
    return pipe, seen


def test_an_initialisation_is_not_taken_for_a_tracked_frame_by_the_budget():
    """The first frame's initialisation (here 0.3 s, nine budgets) does not count as a frame's time:
    a tracker that does not say its step's work is not measured on it; the frame after it is the
    first the budget measures."""
    tracker = InitialisingTracker(first_s=0.3)
    pipe, seen = _two_steps(tracker)
    assert seen[0] == (0, 0, None) and tracker.initialisations == 1 and pipe.budget.frames == 1


def test_a_step_that_searched_is_measured_per_tracked_frame_of_its_work():
    """A tracker that says its step's work in tracked frames (AnytimeTracker.step_frames): the
    budget takes the step's time divided by it (a 0.3 s search of 29 frames' work: about 10 ms a
    frame, within the budget: the work is not cut)."""
    tracker = SearchingTracker(search_frames=29.0, first_s=0.3)
    pipe, seen = _two_steps(tracker)
    step_s = pipe.duration["track"].values()[0] + pipe.duration["finish"].values()[0]
    assert seen[0][0] == 1 and seen[0][2] == pytest.approx(1e3 * step_s / 30.0, abs=0.06)
    assert seen[0][2] >= 10.0
    if step_s / 30.0 <= 0.85 / 30:  # (a machine so loaded that 10 ms took three times longer cuts it)
        assert seen[0][1] == 0
    assert seen[1][0] == 2


def _published(parts, count):
    """Run the daemon on ``parts``; every POSE it published, as sent (decoded datagrams)."""
    import json

    from mdcad.server import protocol as P
    from mdcad.server.daemon import Daemon

    d = Daemon(default_config(), host="127.0.0.1", port=0, parts=parts)
    sent = []
    inner = d.server.publish

    def publish(pose):
        sent.append(json.loads(P.encode_pose(pose.to_message())))
        return inner(pose)

    d.server.publish = publish  # the pipeline is built with it
    d.start()
    try:
        end = time.monotonic() + 60
        while len(sent) < count and time.monotonic() < end:
            time.sleep(0.05)
        st = d.status()
    finally:
        d.stop()
    assert len(sent) >= count, f"{len(sent)} poses in 60 s"
    return sent, st


def test_lost_poses_carry_no_positions_and_a_track_is_confirmed_first():
    from protocol_check import VALIDATOR

    parts = fake_parts()
    parts.tracker = WorkTracker(lost_at={10})
    poses, _ = _published(parts, count=30)
    for p in poses:
        VALIDATOR.validate(p)
        assert p["lost"] == ("markers" not in p) == ("joints" not in p) == ("dof" not in p)
    # steps 1-3 (after start) and 11-13 (after the lost step 10) went out as lost, confirming
    stepped = [p for p in poses if p.get("reason") != "re-initialising"]  # (groups passed over meanwhile)
    reasons = [p.get("reason") for p in stepped[:16]]
    assert reasons == ["confirming"] * 3 + [None] * 6 + ["track lost"] + ["confirming"] * 3 + [None] * 3
    pelvis = [p["joints"]["pelvis"][0] for p in poses if not p["lost"]]
    assert pelvis[:7] == [4, 5, 6, 7, 8, 9, 14]


def test_a_long_step_on_a_lost_track_does_not_stop_the_stream():
    """While the tracker re-initialises (here: a 1 s finish after the lost step 5), the groups
    that arrive are published as lost poses: the stream keeps the camera rate."""
    parts = fake_parts()
    parts.tracker = WorkTracker(lost_at={5}, finish_s=1.0)
    poses, st = _published(parts, count=50)
    busy = [p for p in poses if p.get("reason") == "re-initialising"]
    assert len(busy) >= 15 and all("markers" not in p for p in busy)
    assert st["work"]["busy_lost"] >= len(busy)
    ts = [p["t"] for p in poses]
    assert all(b > a for a, b in zip(ts[:-1], ts[1:], strict=True))
    gaps = np.diff([p["t"] for p in poses])
    assert gaps.max() < 0.5  # no second-long hole in the stream


class UnsureWorkTracker(WorkTracker):
    """TEST DOUBLE: the lost steps are poses tracked but too unsure to publish (the track goes
    on), and the finish after each takes ``finish_s`` (a slow limb search, no re-initialisation)."""

    def estimate(self, cloud):
        pose = super().estimate(cloud)
        if pose.lost:
            pose.extra = {"reason": LOW_SCORE}
        return pose


def test_the_groups_after_an_unsure_pose_are_not_said_to_be_re_initialising():
    """After a pose reported lost as too unsure (tracker.publish_score) the track goes on, and a
    slow finish is no re-initialisation: the groups arriving meanwhile are passed over as after
    any tracked step, none published with reason re-initialising."""
    parts = fake_parts()
    parts.tracker = UnsureWorkTracker(lost_at={5}, finish_s=1.0)
    poses, st = _published(parts, count=30)
    assert [p.get("reason") for p in poses].count(LOW_SCORE) == 1
    assert not [p for p in poses if p.get("reason") == "re-initialising"]
    assert st["work"]["busy_lost"] == 0 and st["work"]["low_score"] == 1


def test_levels_that_thin_a_small_cloud_no_further_are_no_step_down():
    """A cloud of 700 points is never thinned to 1875 or 1250: the levels that differ only in
    points do the same work on it, so the controller passes over them both ways."""

    def cost(w):
        return 0.010 + 0.040 * w.particles * w.layers / 4000

    ctrl = BudgetController(CEILING, 1 / 30)
    same = [i for i, w in enumerate(ctrl.levels) if w.particles == 1000 and w.layers == 2 and w.points < 2500]
    assert len(same) == 2
    visited = set()
    for _ in range(60):
        visited.add(ctrl.level)
        ctrl.observe(cost(ctrl.work), cloud_points=700)
    # 2000 x 2: 50 ms; 1500 x 2: 40 ms; 1000 x 2: 30 ms > 28.3 ms; 1000 x 1: 20 ms fits
    assert ctrl.work.particles == 1000 and ctrl.work.layers == 1
    assert not visited & set(same)
    for _ in range(400):  # the load gone: back to the ceiling, again past those levels
        visited.add(ctrl.level)
        ctrl.observe(cost(ctrl.work) / 3, cloud_points=700)
    assert ctrl.level == 0 and not visited & set(same)


# ------------------------------------------------------------------------------ re-initialisation
def _unrecoverable(x, seq, rng):
    """The body's cloud beside a wall of four times as many points that no pose explains: every
    frame is lost, and no re-initialisation can change that."""
    from synth import opposed_cameras, synthetic_cloud

    from mdcad.fusion.cloud import PointCloud
    from mdcad.model import BodyDimensions

    pts, ids = synthetic_cloud(x, BodyDimensions.standard(1.75), opposed_cameras(), step=5)
    wall = np.column_stack([rng.uniform(2.0, 2.1, 4 * len(pts)), rng.uniform(-1, 1, 4 * len(pts)),
                            rng.uniform(0, 2, 4 * len(pts))]).astype(np.float32)  # fmt: skip
    return PointCloud(np.concatenate([pts, wall]), np.zeros(5 * len(pts), np.uint8), t=seq / 30, seq=seq)


def test_no_storm_of_reinitialisations_on_a_track_that_cannot_be_recovered():
    """Issue 19 item 5: the plain tracker re-initialises on every lost frame (each costing some
    twenty tracked frames); the daemon's tracker waits, after a re-initialisation that did not
    recover the track, until the frames after it have paid off its cost beyond a tracked frame: a
    few re-initialisations in 40 frames."""
    from synth import opposed_cameras

    from mdcad.model import BodyDimensions, rest_pose
    from mdcad.tracker.anytime import AnytimeTracker
    from mdcad.tracker.tracker import Tracker

    dims = BodyDimensions.standard(1.75)
    x = rest_pose((0.0, 0.0, dims.upper_leg + dims.lower_leg + 0.039 * dims.height), yaw=0.5)
    cfg = TrackerConfig(particles=150, max_points=700, init_layers=4, layers=2, seed=3)
    rng = np.random.default_rng(0)
    clouds = [_unrecoverable(x, i, rng) for i in range(40)]
    plain = Tracker(cfg, opposed_cameras(), subject=dims)
    for c in clouds[:10]:
        assert plain.step(c).lost
    assert plain.initialisations >= 7  # 1 + one per lost frame from the third on
    tr = AnytimeTracker(cfg, opposed_cameras(), subject=dims)
    inits, frames = [], []
    for c in clouds:
        assert tr.step(c).lost
        inits.append(tr.initialisations)
        frames.append(tr.step_frames)
    # the first re-initialisation at the third lost frame, then one every R - 1 frames
    r = tr.reinit_frames(clouds[0].points)
    assert r == 2 * 19 * 4 / (5 * 2)  # two heading candidates: 15.2 tracked frames
    # 14.2 frames of debt (more while a heading race tracks a rival too): 14 frames waited at least
    assert inits[:4] == [1, 1, 2, 2] and inits[16] == 2, inits
    assert inits[-1] <= 4 and tr.reinit_skipped >= 30, (inits, tr.reinit_skipped)
    assert tr.low >= cfg.lost_frames  # still lost: nothing recovered it (the test's premise)
    # the work of each step in tracked frames (what the daemon's budget divides its time by): the
    # first frame's initialisation searched two (or, on a round trunk, four) headings
    assert frames[0] in (1 + r, 1 + 2 * r), frames[0]
    searched = np.diff([0, *inits]) > 0
    assert all(f >= 1 + r / 2 for f, s in zip(frames, searched, strict=True) if s)  # a heading at least
    assert min(frames) >= 1.0 and any(f in (1.0, 2.0) for f in frames)  # tracked, a rival beside it


def test_set_work_resizes_the_particle_sets_and_keeps_tracking():
    from synth import opposed_cameras, synthetic_cloud

    from mdcad.fusion.cloud import PointCloud
    from mdcad.model import BodyDimensions, forward_kinematics, rest_pose
    from mdcad.tracker.anytime import AnytimeTracker

    dims = BodyDimensions.standard(1.75)
    cams = opposed_cameras()
    tr = AnytimeTracker(TrackerConfig(particles=300, max_points=700, init_layers=4, layers=2, seed=3),
                        cams, subject=dims)  # fmt: skip
    x = rest_pose((0.1, 0.0, dims.upper_leg + dims.lower_leg + 0.039 * dims.height), yaw=0.4)
    x[6], x[9] = 0.7, 0.9
    errs = []
    for i, work in enumerate([Work(300, 2, 700)] * 3 + [Work(120, 1, 400)] * 4 + [Work(5000, 9, 9000)] * 3):
        tr.set_work(work)
        x = x.copy()
        x[0] += 0.015
        pts, ids = synthetic_cloud(x, dims, cams, step=5)
        pose = tr.step(PointCloud(pts, ids, t=i / 30, seq=i))
        assert {len(P) for P in tr.particles.values()} == {tr.work.particles}
        assert tr.work_done["particles"] == tr.work.particles and tr.work_done["points"] <= tr.work.points
        errs.append(np.linalg.norm(pose.joints - forward_kinematics(x, dims).joints[0], axis=1).max())
    assert tr.work == Work(300, 2, 700)  # never above the configured ceiling
    assert tr.work_done["points"] <= 700 and max(errs[2:]) < 0.15, errs


def test_when_no_level_fits_the_work_is_cut_only_while_it_buys_time():
    def cost(w):  # 80 ms that no level removes: nothing fits a 33 ms budget
        return 0.080 + 0.010 * w.units() / CEILING.units()

    ctrl = BudgetController(CEILING, 1 / 30)
    done = _run(ctrl, cost, 40)
    assert ctrl.fixed == pytest.approx(0.8 / 0.9, abs=0.01)  # fitted from the frames of two levels
    # the first frame (90 ms) cut the work by the default fixed part's prediction; once the fit
    # shows that less work buys little, the work is cut no further, and never raised again
    # while every frame is over the budget (a frame over it is no evidence that more is cheap)
    levels = [ctrl.levels.index(w) for w in done]
    assert levels[0] == 0 and levels[1] > 0
    assert all(b >= a for a, b in zip(levels[1:], levels[2:])), levels
    assert set(done[-20:]) == {ctrl.work} and ctrl.level < len(ctrl.levels) - 1
    assert "buys little" in ctrl.status()["reason"]


def test_a_long_first_step_does_not_hold_the_stream_back():
    """The first step (an initialisation, seconds on a loaded machine) goes out lost anyway (the
    track is not confirmed): the groups arriving meanwhile go out at once as lost poses."""
    parts = fake_parts()
    parts.tracker = WorkTracker(first_s=1.0)
    poses, _ = _published(parts, count=40)
    busy = [p for p in poses if p.get("reason") == "re-initialising"]
    assert len(busy) >= 15 and all("markers" not in p for p in busy)
    ts = [p["t"] for p in poses]
    assert all(b > a for a, b in zip(ts[:-1], ts[1:], strict=True)) and np.diff(ts).max() < 0.5
    tracked = [p for p in poses if not p["lost"]]
    assert tracked and tracked[0]["joints"]["pelvis"][0] == 4  # steps 1-3 confirmed the track
