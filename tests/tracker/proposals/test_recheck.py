"""The heading recheck (tracker.proposals.recheck) with a stand-in search."""

import numpy as np
import pytest
from tracking_helpers import DIMS, STAND_Z

from mdcad.config import load_config
from mdcad.errors import ConfigError
from mdcad.model import forward_kinematics, rest_pose
from mdcad.tracker.config import FeetConfig, HeadingConfig, RecheckConfig, TrackerConfig
from mdcad.tracker.proposals.feet import FeetCue
from mdcad.tracker.proposals.heading import HeadingRace
from mdcad.tracker.proposals.recheck import HeadingRecheck
from mdcad.tracker.state import Hypothesis, TrackFrame


def hyp(position, yaw):
    x = rest_pose(position=position, yaw=yaw)
    return Hypothesis(x, {}, forward_kinematics(x, DIMS).world_to_part()[0])


def make_recheck(searched, **config):
    def search(frame, heading):
        searched.append((heading, frame.t))
        return hyp((0.0, 0.0, STAND_Z), heading)

    race = HeadingRace(HeadingConfig(), None, FeetCue(FeetConfig(), None), None, search)
    return HeadingRecheck(RecheckConfig(enabled=True, **config), race, search), race


def stand(check, h, frames, t0=0):
    for k in range(t0, t0 + frames):
        assert check.propose(h, TrackFrame(np.zeros((10, 3), np.float32), k + 1, k / 30)) is None


@pytest.mark.parametrize("every_s", [1.0, 3.0])
def test_a_standing_track_is_raced_against_the_other_heading_every_every_s(every_s):
    """Every every_s seconds without a race, the track races a search facing the other way with
    the recheck's race_frames and margin; the clock starts again when a race ends, and a new
    track waits every_s from its start."""
    c = RecheckConfig(every_s=every_s)
    n = int(round(30 * every_s))
    searched = []
    check, race = make_recheck(searched, every_s=every_s)
    h = hyp((0.0, 0.0, STAND_Z), 0.3)
    stand(check, h, n - 5)
    assert not searched and not race.active
    stand(check, h, 10, t0=n - 5)
    assert len(searched) == 1 and check.searches == 1
    assert np.cos(searched[0][0] - 0.3) == pytest.approx(-1.0)  # facing the other way
    state = race.current
    assert state.min_frames == c.race_frames and state.switch_margin == c.margin
    assert np.cos(state.rival.x[3] - 0.3) == pytest.approx(-1.0) and np.cos(h.x[3] - 0.3) == pytest.approx(1.0)
    stand(check, h, 2 * n, t0=200)  # the race goes on: no other search
    assert len(searched) == 1
    race.current = None  # over
    t1 = 200 + 2 * n
    stand(check, h, n + 3, t0=t1)
    assert len(searched) == 2 and searched[1][1] - t1 / 30 == pytest.approx(every_s, abs=0.04)
    race.current = None
    check.restart()  # a new track
    stand(check, h, n - 2, t0=t1 + 2 * n)
    assert len(searched) == 2


def test_the_switch_margin_keeps_the_track_in_a_tie_and_a_race_without_one_switches_on_any_gain():
    """On the fits alone, the rival of a recheck leads only where it fits better by more than
    the margin; a race without one (after an initialisation) switches on any lower cost."""
    race = HeadingRace(HeadingConfig(), None, FeetCue(FeetConfig(), None), None, lambda f, hd: None)
    race.feet.vote = lambda *a, **k: None
    main = hyp((0.0, 0.0, STAND_Z), 0.0)
    rival = hyp((0.0, 0.0, STAND_Z), np.pi)
    for margin, rival_cost, leads in ((0.03, 98.0, False), (0.03, 96.0, True), (0.0, 99.9, True),
                                      (0.0, 100.0, False)):  # fmt: skip
        race.start(rival, np.zeros(2), switch_margin=margin)
        race.current.cost = [100.0, rival_cost]
        assert race.leads(race.current, main) is leads


def test_the_recheck_is_off_by_default_and_its_keys_are_checked(tmp_path):
    assert TrackerConfig().proposals.recheck.enabled is False
    f = tmp_path / "mdcad.yaml"
    f.write_text("tracker: {proposals: {recheck: {enabled: true, every_s: 2.0}}}\n")
    t = load_config(f).tracker
    assert t.proposals.recheck.enabled and t.proposals.recheck.every_s == 2.0
    f.write_text("tracker: {proposals: {recheck: {every_s: 0}}}\n")
    with pytest.raises(ConfigError) as ei:
        load_config(f)
    assert ei.value.key == "tracker.proposals.recheck.every_s"
