"""The heading race and its judge (tracker.proposals.heading), with a stand-in for the filter
whose costs each test sets (the race's own logic, not the filter's, is under test)."""

import numpy as np
import pytest
from tracking_helpers import DIMS, STAND_Z, cfg

from mdcad.model import forward_kinematics, rest_pose
from mdcad.tracker.config import FeetConfig, HeadingConfig
from mdcad.tracker.proposals.feet import FeetCue
from mdcad.tracker.proposals.heading import HeadingRace, Race
from mdcad.tracker.state import Hypothesis, TrackFrame


class StandInFilter:
    """``track`` leaves a hypothesis where it is; ``cost`` returns ``costs(h)``."""

    def __init__(self, costs, **config):
        self.config = cfg(**config)
        self.dims = DIMS
        self.costs = costs

    def track(self, h, pts, layers=None):
        pass

    def cost(self, h):
        return self.costs(h)


def hyp(position, yaw):
    x = rest_pose(position=position, yaw=yaw)
    return Hypothesis(x, {}, forward_kinematics(x, DIMS).world_to_part()[0])


def make_race(costs, search=None, **config):
    f = StandInFilter(costs, **config)
    feet = FeetCue(FeetConfig(enabled=False), f)
    return HeadingRace(HeadingConfig(), f, feet, None, search or (lambda frame, heading: None))


FRAME = TrackFrame(np.zeros((10, 3), np.float32), 1, 0.0)


def test_walking_forwards_wins_a_heading_race_only_by_a_small_margin():
    """Once the pelvis went walk_evidence_m, the heading that walks forwards wins a race it
    fits up to walk_cost_margin worse; the fit decides beyond that (the joint limits make the
    turned-round pose fit a stride ~10 % worse, whichever way the person walks)."""
    c = HeadingConfig()
    race = make_race(lambda h: 0.0)
    main = hyp((-c.walk_evidence_m - 0.01, 0.0, STAND_Z), 0.0)  # went -x, faces +x
    turned = hyp(tuple(main.x[0:3]), np.pi)
    for worse, leads in ((0.5 * c.walk_cost_margin, True), (2.0 * c.walk_cost_margin, False)):
        state = Race(turned, np.zeros(2), cost=[100.0, 100.0 * (1 + worse)])
        assert race.leads(state, main) is leads
    assert c.walk_cost_margin <= 0.05


def test_a_side_step_is_no_walking_evidence():
    """A step 74 degrees off the heading (a side step with a small forwards part) leaves the
    race to the fit; 17 degrees off straight behind is walking backwards: evidence."""
    race = make_race(lambda h: 0.0)
    main = hyp((-0.046, 0.161, STAND_Z), 0.0)
    state = Race(hyp(tuple(main.x[0:3]), np.pi), np.zeros(2), cost=[100.0, 101.5])
    assert not race.leads(state, main)  # the turned heading "walks forwards" a little: no evidence
    main = hyp((-0.16, 0.05, STAND_Z), 0.0)
    state.rival = hyp(tuple(main.x[0:3]), np.pi)
    assert race.leads(state, main)


def test_a_heading_race_waits_its_minimum_frames_before_switching():
    main = hyp((0.0, 0.0, STAND_Z), 0.0)
    turned = hyp((0.0, 0.0, STAND_Z), np.pi)
    race = make_race(lambda h: 10.0 if np.cos(h.x[3]) > 0 else 5.0)  # the rival fits twice as well
    race.start(turned, main.x[:2], min_frames=3)
    facing = []
    for _ in range(4):
        main = race.step(main, FRAME, main.x.copy())
        facing.append(round(float(np.cos(main.x[3]))))
    assert facing == [1, 1, -1, -1]  # frames 1-2 keep the track; from frame 3 on the rival leads
    assert race.switches == 1 and race.active


def test_a_race_ends_after_verify_frames_and_an_initialisation_offers_only_a_close_turned_rival():
    main = hyp((0.0, 0.0, STAND_Z), 0.0)
    race = make_race(lambda h: 10.0 if np.cos(h.x[3]) > 0 else 11.0, verify_frames=2)
    turned, beside = hyp((0.0, 0.0, STAND_Z), np.pi), hyp((0.0, 0.0, STAND_Z), 0.2)
    race.offer([(-100.0, main), (-110.0, beside), (-124.0, turned)], main)  # within rival_margin 0.25
    assert race.active and race.current.rival.x is turned.x
    for _ in range(2):
        main = race.step(main, FRAME, main.x.copy())
    assert not race.active and race.switches == 0 and np.cos(main.x[3]) > 0
    race.offer([(-100.0, main), (-126.0, turned)], main)  # 26 % worse: not raced
    assert not race.active
    off = make_race(lambda h: 0.0)
    off.enabled = False
    off.offer([(-100.0, main), (-101.0, turned)], main)
    assert not off.active


@pytest.mark.parametrize("found_cost, kept", [(9.0, True), (10.5, False)])
def test_a_step_across_both_headings_is_searched_but_kept_only_when_it_fits_better(found_cost, kept):
    """Both raced headings moving backwards (the pelvis went across both: someone facing 90
    degrees from both, or stepping sideways) searches again facing the way it went; the
    search replaces the two only when it fits better than the better of them."""
    searched = []

    def search(frame, heading):
        searched.append(heading)
        return hyp((0.0, -0.3, STAND_Z), heading)

    race = make_race(lambda h: found_cost if abs(np.sin(h.x[3])) > 0.9 else 10.0, search)
    main = hyp((0.0, -0.3, STAND_Z), 0.1)
    race.start(hyp((0.0, -0.3, STAND_Z), np.pi - 0.1), np.zeros(2))
    out = race.step(main, FRAME, main.x.copy())
    assert searched == [pytest.approx(-np.pi / 2)]  # the way the pelvis went (-y)
    if kept:
        assert not race.active and race.switches == 1 and race.searches_kept == 1
        assert out.x[3] == pytest.approx(-np.pi / 2)
    else:  # both raced headings stay, the walking evidence counted again from here
        assert out is main and race.active and race.switches == 0
        assert np.allclose(race.current.start, main.x[:2])


def test_propose_offers_the_rival_only_when_the_judge_switches():
    """Through the common contract: None while no race runs or the track leads, the rival
    (forced: the judge decided) in the frame it takes over."""
    from mdcad.tracker.proposals.base import accept

    main = hyp((0.0, 0.0, STAND_Z), 0.0)
    race = make_race(lambda h: 10.0 if np.cos(h.x[3]) > 0 else 5.0)
    frame = TrackFrame(np.zeros((10, 3), np.float32), 1, 0.0, before=main.x.copy())
    assert race.propose(main, frame) is None  # no race
    race.start(hyp((0.0, 0.0, STAND_Z), np.pi), main.x[:2], min_frames=2)
    assert race.propose(main, frame) is None  # the first frame: too early to switch
    c = race.propose(main, frame)
    assert c is not None and accept(c) and np.cos(c.hypothesis.x[3]) < 0
    assert race.propose(main, TrackFrame(frame.points, 2, 0.0)) is None  # no last estimate: no step
