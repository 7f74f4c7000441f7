"""The heading race: two hypotheses facing opposite ways, tracked side by side, and its judge.

A person seen mostly from one side fits the nearly symmetric model facing either way; one
frame cannot tell, but the joint limits (knees and elbows bend one way) make the wrong heading
fit worse as soon as the person moves. After an initialisation whose best fit facing the
other way is within ``rival_margin`` (:meth:`HeadingRace.offer`), or when the
walking-backwards check offers its search (:meth:`HeadingRace.start`), both are tracked for
``tracker.verify_frames`` frames (:meth:`HeadingRace.step`); whichever has explained the clouds
better so far is the reported track (:meth:`HeadingRace.leads`, the judge), and the other is
dropped at the end.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mdcad.model.kinematics import forward_kinematics
from mdcad.tracker.config import HeadingConfig
from mdcad.tracker.filter import PartitionedFilter
from mdcad.tracker.proposals.base import Candidate, Proposal, keeps
from mdcad.tracker.proposals.feet import FeetCue, along, turned_round
from mdcad.tracker.state import Hypothesis, TrackFrame

__all__ = ["HeadingRace", "Race"]

log = logging.getLogger("mdcad.tracker")


@dataclass
class Race:
    """A race in progress: the ``rival`` hypothesis, the frames raced, the summed costs
    ``cost`` ``[main, rival]``, where the main track's pelvis was at the start (``start``
    ``(2,)``, the walking evidence counts from there), the frames before the rival may take
    over (``min_frames``), the feet seen (``[main, rival, frames]`` or None) and whether each
    faces the cameras (``faces``, the facing cue)."""

    rival: Hypothesis
    start: np.ndarray
    min_frames: int = 0
    frames: int = 0
    cost: list | None = None
    feet: list | None = None
    faces: tuple | None = None  # (main, rival) face the cameras, this frame (FacingCue)
    walk_margin: float | None = None  # the walking evidence's margin (None: walk_cost_margin)

    def __post_init__(self):
        if self.cost is None:
            self.cost = [0.0, 0.0]


class HeadingRace(Proposal):
    """``tracker.proposals.heading`` (:class:`~mdcad.tracker.config.HeadingConfig`); the race
    lasts ``tracker.verify_frames`` frames (0: no race after an initialisation).

    ``feet``: the feet cue that votes in the judge, ``facing`` the facing cue after it (or None);
    ``redetect``: limb re-detection, run on the
    rival too (it has no later frame to re-find its limbs in); ``search(frame, heading)``: a
    fresh search facing ``heading`` (:meth:`mdcad.tracker.init.Initialiser.facing`).
    ``switches``: heading switches so far; ``searches_kept``: searches across both headings
    that replaced the race.
    """

    name = "heading"

    def __init__(self, config: HeadingConfig, filt: PartitionedFilter, feet: FeetCue, redetect,
                 search: Callable[[TrackFrame, float], Hypothesis], facing=None):  # fmt: skip
        super().__init__(config.enabled)
        self.config = config
        self.filt = filt
        self.feet = feet
        self.facing = facing
        self.redetect = redetect
        self.search = search
        self.current: Race | None = None
        self.switches = 0
        self.searches_kept = 0

    @property
    def active(self) -> bool:
        return self.current is not None

    def start(self, rival: Hypothesis, start: np.ndarray, min_frames: int = 0,
              walk_margin: float | None = None) -> None:  # fmt: skip
        """Race ``rival`` against the track from now on (``start``: the track's pelvis;
        ``walk_margin``: the walking evidence's margin in this race, None: ``walk_cost_margin``)."""
        self.current = Race(rival, np.array(start, dtype=np.float64, copy=True), min_frames,
                            walk_margin=walk_margin)  # fmt: skip

    def offer(self, hyps: list[tuple[float, Hypothesis]], main: Hypothesis) -> None:
        """After an initialisation that keeps ``main`` (``hyps``: its hypotheses, best first):
        race the first of the others that faces the other way and fits within
        ``rival_margin`` (or none)."""
        self.current = None
        if not (self.enabled and self.filt.config.verify_frames):
            return
        best = hyps[0][0]
        for total, h in hyps[1:]:
            close = total >= best - self.config.rival_margin * abs(best)
            if turned_round(h.x, main.x) and close:
                W = forward_kinematics(h.x, self.filt.dims).world_to_part()[0]
                self.start(Hypothesis(h.x, h.particles, W), main.x[:2].copy())
                return

    def propose(self, h: Hypothesis, frame: TrackFrame) -> Candidate | None:
        """While a race is on: :meth:`step` with the track's last estimate ``frame.before``;
        the hypothesis to report when it is not ``h`` (forced: the judge, :meth:`leads`, decided
        with the shared rule), else None."""
        if self.current is None or frame.before is None:
            return None
        out = self.step(h, frame, frame.before)
        return None if out is h else Candidate(out, cost=0.0, against=0.0, forced=True)

    def step(self, main: Hypothesis, frame: TrackFrame, before: np.ndarray) -> Hypothesis:
        """One raced frame, after the filter tracked ``main`` (``before``: its estimate of the
        last frame): the rival is tracked too, the costs and the feet are counted, and the
        hypothesis to report is returned (the rival when it leads: the main then races on as
        the rival)."""
        filt, race, pts = self.filt, self.current, frame.points
        rival = race.rival
        rival_before = rival.x.copy()
        main_cost = filt.cost(main)
        filt.track(rival, pts)
        if self.redetect is not None and self.redetect.enabled:
            c = self.redetect.propose(rival, frame)  # the rival has no later frame to re-find its limbs in
            if c is not None:
                rival = race.rival = c.hypothesis
        rival_cost = filt.cost(rival)
        race.cost[0] += main_cost
        race.cost[1] += rival_cost
        race.frames += 1
        self.feet.observe(race, pts, (main.x, before), (rival.x, rival_before))
        if self.facing is not None:
            self.facing.observe(race, pts, main.x, rival.x)
        step = main.x[:2] - race.start
        if np.linalg.norm(step) >= self.config.walk_evidence_m:
            facing = [along(h, step) for h in (main.x, rival.x)]
            if max(facing) < 0:
                # both hypotheses walk backwards: search again facing the way the pelvis went,
                # kept only if it fits better than the better of the two (a person stepping
                # sideways moves the pelvis across both headings too)
                heading = float(np.arctan2(step[1], step[0]))
                found = self.search(frame, heading)
                if keeps(min(main_cost, rival_cost), filt.cost(found), strict=True):
                    log.info("frame %d: both heading hypotheses walk backwards; re-initialised facing "
                             "%.0f deg", frame.index, np.degrees(heading))  # fmt: skip
                    self.switches += 1
                    self.searches_kept += 1
                    self.current = None
                    return found
                race.start = main.x[:2].copy()  # the evidence starts again from here
        if race.frames >= race.min_frames and self.leads(race, main):
            # the rival leads: it becomes the reported track, the other the rival
            log.info("frame %d: the heading turned by %.0f degrees explains the clouds better; switching",
                     frame.index, np.degrees(abs(np.angle(np.exp(1j * (rival.x[3] - main.x[3]))))))  # fmt: skip
            race.rival, main = main, rival
            race.cost.reverse()
            if race.feet is not None:
                race.feet[0:2] = race.feet[1::-1]
            self.switches += 1
            if race.walk_margin is not None:
                # the walking-backwards check's race is decided: the heading that walks forwards
                # is kept (raced on, the summed costs of the fresh search's first frames could
                # turn it back before its own walking evidence counts)
                self.current = None
                return main
        if race.frames >= filt.config.verify_frames:
            log.debug("frame %d: heading race over after %d frames, the track kept (summed costs %.0f, "
                      "the rival %.0f)", frame.index, race.frames, race.cost[0], race.cost[1])  # fmt: skip
            self.current = None
        return main

    def leads(self, race: Race, main: Hypothesis) -> bool:
        """The judge: whether the rival should be the reported track now.

        By the clouds explained so far (the lower summed cost), except that once the pelvis
        has moved ``walk_evidence_m`` since the race began (within ``walk_along_cos`` of the
        headings' axis), a person is taken to walk forwards: the heading that faces the way
        the pelvis went wins unless its fit is worse by more than ``walk_cost_margin``. Else
        the feet cue votes (:meth:`FeetCue.vote`), then the facing cue
        (:meth:`~mdcad.tracker.proposals.facing.FacingCue.vote`). Each comparison is the shared rule
        (:func:`~mdcad.tracker.proposals.base.keeps`)."""
        main_cost, rival_cost = race.cost

        def by_evidence(rival_says: bool, main_says: bool, margin: float) -> bool | None:
            """The hypothesis the evidence points at, unless it fits worse by ``margin``."""
            if rival_says and keeps(main_cost, rival_cost, margin):
                return True
            if main_says and keeps(rival_cost, main_cost, margin):
                return False
            return None

        step = main.x[:2] - race.start
        dist = float(np.linalg.norm(step))
        c = self.config
        if dist >= c.walk_evidence_m:
            facing = [along(h, step) / dist for h in (main.x, race.rival.x)]
            # walking tells the heading only along it: a side step has a small forwards part
            # for one heading or the other, whichever way the person faces
            if max(abs(f) for f in facing) >= c.walk_along_cos:
                margin = c.walk_cost_margin if race.walk_margin is None else race.walk_margin
                walked = by_evidence(facing[0] < 0 < facing[1], facing[1] < 0 < facing[0], margin)
                if walked is not None:
                    return walked
        stood = self.feet.vote(race, by_evidence)
        if stood is not None:
            return stood
        if self.facing is not None:
            faced = self.facing.vote(race, by_evidence)
            if faced is not None:
                return faced
        return keeps(main_cost, rival_cost, strict=True)
