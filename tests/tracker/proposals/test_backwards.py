"""The walking-backwards check (tracker.proposals.backwards) with a stand-in search."""

import numpy as np
import pytest
from tracking_helpers import DIMS, STAND_Z

from mdcad.model import forward_kinematics, rest_pose
from mdcad.tracker.config import BackwardsConfig, FeetConfig, HeadingConfig
from mdcad.tracker.proposals.backwards import WalkingBackwards
from mdcad.tracker.proposals.feet import FeetCue
from mdcad.tracker.proposals.heading import HeadingRace
from mdcad.tracker.state import Hypothesis, TrackFrame


def hyp(position, yaw):
    x = rest_pose(position=position, yaw=yaw)
    return Hypothesis(x, {}, forward_kinematics(x, DIMS).world_to_part()[0])


def make_check(searched, **config):
    def search(frame, heading):
        searched.append((heading, frame.t))
        return hyp((0.0, 0.0, STAND_Z), heading)

    race = HeadingRace(HeadingConfig(), None, FeetCue(FeetConfig(), None), None, search)
    return WalkingBackwards(BackwardsConfig(**config), race, search), race


def walk(check, h, direction_deg, frames, t0=0, speed=0.5):
    u = np.array([np.cos(np.radians(direction_deg)), np.sin(np.radians(direction_deg))])
    for k in range(t0, t0 + frames):
        h.x[0:2] = speed * (k / 30) * u
        assert check.propose(h, TrackFrame(np.zeros((10, 3), np.float32), k + 1, k / 30)) is None


def test_walking_backwards_check_leaves_side_steps_alone():
    """A track whose pelvis goes 0.4 m in 0.8 s straight behind its heading is searched again
    facing the way it went; a step 130 degrees off the heading (a side step, a sideways sway
    while running) is not walking backwards and leaves the track as it is."""
    for direction, expected in ((130.0, False), (180.0, True)):
        searched = []
        check, race = make_check(searched)
        walk(check, hyp((0.0, 0.0, STAND_Z), 0.0), direction, 25)
        assert bool(searched) is expected and race.active is expected
        if expected:
            assert abs(np.cos(searched[0][0]) + 1.0) < 1e-9  # facing the way it went: 180 degrees
    searched = []
    check, race = make_check(searched, cos=-0.5)  # configurable: 130 degrees is then backwards
    walk(check, hyp((0.0, 0.0, STAND_Z), 0.0), 130.0, 25)
    assert searched


def test_walking_backwards_starts_a_race_instead_of_turning_the_track():
    """The search facing the way the pelvis went does not replace the track: it becomes the
    rival of a heading race that may not take over for race_frames frames, and the check
    waits retry_s before it searches again (someone who walks backwards for long is not
    searched every second)."""
    c = BackwardsConfig()
    searched = []
    check, race = make_check(searched)
    h = hyp((0.0, 0.0, STAND_Z), 0.0)
    walk(check, h, 180.0, 25)
    assert len(searched) == 1 and abs(np.cos(searched[0][0]) + 1.0) < 1e-9
    assert abs(np.cos(h.x[3]) - 1.0) < 1e-9  # the track still faces +x
    assert check.searches == 1
    state = race.current
    assert abs(np.cos(state.rival.x[3]) + 1.0) < 1e-9 and state.min_frames == c.race_frames
    race.current = None  # the race is over, the track kept: walking on backwards
    walk(check, h, 180.0, 175, t0=25)
    assert len(searched) > 1 and searched[1][1] - searched[0][1] == pytest.approx(c.retry_s, abs=0.04)


def test_a_track_that_keeps_walking_backwards_is_raced_with_a_growing_margin():
    """Each check that fires again with no heading switch since the last (within repeat_s)
    races with the last walking margin doubled, up to max_margin; a switch or a new track start
    again from walk_cost_margin; escalate 1 leaves the race its own margin (None)."""
    base = HeadingConfig().walk_cost_margin
    searched = []
    check, race = make_check(searched)
    h = hyp((0.0, 0.0, STAND_Z), 0.0)
    margins, t0 = [], 0
    for _ in range(5):
        walk(check, h, 180.0, 100, t0=t0)  # 3.3 s: one check each (retry_s 3 s)
        t0 += 100
        margins.append(race.current.walk_margin)
        race.current = None  # the race is over, the track kept
    assert margins == pytest.approx([base, 2 * base, 4 * base, 8 * base, 0.25])
    race.switches += 1  # the heading switched: the next check starts again
    walk(check, h, 180.0, 100, t0=t0)
    assert race.current.walk_margin == pytest.approx(base)
    race.current = None
    check.restart()  # a new track
    walk(check, h, 180.0, 100, t0=t0 + 100)
    assert race.current.walk_margin == pytest.approx(base)
    flat, race = make_check([], escalate=1.0)  # off: the heading race's own margin, as before
    got = []
    for k in range(3):
        walk(flat, h, 180.0, 100, t0=600 + 100 * k)
        got.append(race.current.walk_margin)
        race.current = None
    assert got == [None] * 3


def test_the_walking_margin_of_a_race_decides_the_walking_evidence():
    """The judge takes the race's own walking margin: a rival that walks forwards but fits 5 %
    worse loses at the default 3 % and wins at 6 %."""
    race = HeadingRace(HeadingConfig(), None, FeetCue(FeetConfig(), None), None, lambda f, hd: None)
    main = hyp((0.5, 0.0, STAND_Z), 0.0)  # walked 0.5 m along -x facing +x: backwards
    rival = hyp((0.5, 0.0, STAND_Z), np.pi)
    for margin, wins in ((None, False), (0.06, True)):
        race.start(rival, np.array([1.0, 0.0]), walk_margin=margin)
        race.current.cost = [100.0, 105.0]
        assert race.leads(race.current, main) is wins


def test_a_walking_backwards_race_ends_when_the_heading_switches():
    """A race the walking-backwards check started ends at its switch: the heading that walks
    forwards is the track, no rival is left to turn it back."""
    race = HeadingRace(HeadingConfig(), None, FeetCue(FeetConfig(), None), None, lambda f, hd: None)

    class Filt:  # tracks nothing, costs as set
        config = type("C", (), {"verify_frames": 30})()
        costs = {}

        def cost(self, h):
            return self.costs[id(h)]

        def track(self, h, pts):
            pass

    filt = race.filt = Filt()
    race.feet.observe = lambda *a, **k: None
    main = hyp((0.5, 0.0, STAND_Z), 0.0)  # walked 0.5 m along -x facing +x
    rival = hyp((0.5, 0.0, STAND_Z), np.pi)
    filt.costs = {id(main): 100.0, id(rival): 104.0}
    race.start(rival, np.array([1.0, 0.0]), walk_margin=0.06)
    frame = TrackFrame(np.zeros((10, 3), np.float32), 1, 0.0)
    out = race.step(main, frame, main.x.copy())
    assert out is rival and race.current is None and race.switches == 1
