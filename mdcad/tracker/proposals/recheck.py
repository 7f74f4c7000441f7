"""The heading recheck: the track's heading is put to the test again, now and then, whatever the
person does.

The heading race after an initialisation (:mod:`mdcad.tracker.proposals.heading`) decides on its
first ``tracker.verify_frames`` frames; a person who stood still then (a wave, a bow: both
headings fit alike) may be tracked turned round for the rest of the track, since the
walking-backwards check (:mod:`mdcad.tracker.proposals.backwards`) tests only a track that walks.
Every ``every_s`` seconds of tracking without a race, the person is searched facing the other way
and that search races the track (:meth:`~mdcad.tracker.proposals.heading.HeadingRace.start`): it
may lead only after ``race_frames`` frames (a fresh search fits its first frames better than a
track does, whichever way it faces), and on the fits alone only where it fits better by more
than ``margin`` (the race's ``switch_margin``): the heading the track holds is kept unless the
clouds speak against it, so a tie does not turn a track round. The judge's other evidence (a
walk, the feet, the facing cue) weighs as in any race.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from mdcad.tracker.config import RecheckConfig
from mdcad.tracker.proposals.base import Candidate, Proposal
from mdcad.tracker.proposals.heading import HeadingRace
from mdcad.tracker.state import Hypothesis, TrackFrame

__all__ = ["HeadingRecheck"]

log = logging.getLogger("mdcad.tracker")


class HeadingRecheck(Proposal):
    """``tracker.proposals.recheck`` (:class:`~mdcad.tracker.config.RecheckConfig`).
    ``search(frame, heading)``: a fresh search facing ``heading``; ``race``: the heading race
    its search is offered to. ``searches``: searches run so far."""

    name = "recheck"

    def __init__(self, config: RecheckConfig, race: HeadingRace,
                 search: Callable[[TrackFrame, float], Hypothesis]):  # fmt: skip
        super().__init__(config.enabled)
        self.config = config
        self.race = race
        self.search = search
        self.searches = 0
        self._next: float | None = None  # time of the next recheck

    def restart(self) -> None:
        """A new track: its first recheck comes ``every_s`` after it."""
        self._next = None

    def propose(self, h: Hypothesis, frame: TrackFrame) -> Candidate | None:
        """When ``every_s`` has passed without a race, start one of ``h`` against a search facing
        the other way. Returns None: the race judges the search."""
        c, t = self.config, frame.t
        if self.race.active:
            self._next = None  # counted from the end of the race
            return None
        if self._next is None:
            self._next = t + c.every_s
            return None
        if t < self._next:
            return None
        heading = float(np.angle(np.exp(1j * (h.x[3] + np.pi))))
        found = self.search(frame, heading)
        self.searches += 1
        self.race.start(found, h.x[:2].copy(), min_frames=c.race_frames, switch_margin=c.margin)
        self._next = None
        log.info("frame %d: rechecking the heading: racing the track against a search facing %.0f deg",
                 frame.index, np.degrees(heading))  # fmt: skip
        return None
