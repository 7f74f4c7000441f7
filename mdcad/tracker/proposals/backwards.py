"""The walking-backwards check: a track turned by 180 degrees is raced against a search
facing the way the pelvis went.

When the pelvis went ``window_m`` or more within the last ``window_s`` seconds (seen over at
least ``min_span_s``) while the track faces backwards (the direction within ~37 degrees of
straight behind the heading: cosine below ``cos``; a side step, or a sideways sway while
running, is not walking backwards), the person is searched again facing the way the pelvis
went, and that search is offered to the heading race as its rival
(:meth:`~mdcad.tracker.proposals.heading.HeadingRace.start`), which it may win only after
``race_frames`` frames (a fresh search fits its first frames better than a track does, it is
a wider search, whichever way it faces): the heading that walks forwards wins unless its fit
is worse by more than the race's ``walk_cost_margin``, so someone who really walks backwards
stays so. After a race, the check waits ``retry_s`` seconds. Each check that fires again while
the track has kept its heading since the last (no switch, within ``repeat_s`` of it) is more
evidence that the track, not the person, faces backwards: its race's margin is the last one
times ``escalate`` (at most ``max_margin``); a switch, or ``repeat_s`` without a check, starts
again from ``walk_cost_margin``. Without it, a track that began the wrong way round under
little work (the daemon's least anytime level, 100 particles and 1 layer) was raced every
``retry_s`` for a whole 30 s run and never switched (``tools/load.py``).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable

import numpy as np

from mdcad.tracker.config import BackwardsConfig
from mdcad.tracker.proposals.base import Candidate, Proposal
from mdcad.tracker.proposals.feet import along
from mdcad.tracker.proposals.heading import HeadingRace
from mdcad.tracker.state import Hypothesis, TrackFrame

__all__ = ["WalkingBackwards"]

log = logging.getLogger("mdcad.tracker")


class WalkingBackwards(Proposal):
    """``tracker.proposals.backwards`` (:class:`~mdcad.tracker.config.BackwardsConfig`).
    ``search(frame, heading)``: a fresh search facing ``heading``; ``race``: the heading race
    its search is offered to. ``searches``: searches run so far."""

    name = "backwards"

    def __init__(self, config: BackwardsConfig, race: HeadingRace,
                 search: Callable[[TrackFrame, float], Hypothesis]):  # fmt: skip
        super().__init__(config.enabled)
        self.config = config
        self.race = race
        self.search = search
        self.searches = 0
        self._walk: deque = deque()  # (t, pelvis x, y) of the last window_s
        self._retry = -np.inf  # time before which the check waits
        self._last = None  # (time, race switches, margin) of the last check that fired

    def restart(self) -> None:
        """A new track (an initialisation): the pelvis's path starts again from its first pose;
        the path of the track before it (another cluster, or the same person lost) would
        otherwise be taken for its walk until it has left the window."""
        self._walk.clear()
        self._last = None

    def propose(self, h: Hypothesis, frame: TrackFrame) -> Candidate | None:
        """Record the pelvis; when the track walked backwards, start a heading race of ``h``
        against a search facing the way it went. Returns None: the race judges the search."""
        c, t = self.config, frame.t
        hist = self._walk
        hist.append((t, h.x[0], h.x[1]))
        while hist and t - hist[0][0] > c.window_s:
            hist.popleft()
        if self.race.active or t < self._retry or len(hist) < 2 or t - hist[0][0] < c.min_span_s:
            return None
        step = np.array([hist[-1][1] - hist[0][1], hist[-1][2] - hist[0][2]])
        dist = float(np.linalg.norm(step))
        if dist < c.window_m:
            return None
        if along(h.x, step) / dist > c.cos:
            return None
        heading = float(np.arctan2(step[1], step[0]))
        found = self.search(frame, heading)
        self.searches += 1
        base = self.race.config.walk_cost_margin
        margin = base
        if self._last is not None:
            when, switches, last = self._last
            if t - when <= c.repeat_s and self.race.switches == switches:
                margin = min(max(last, base) * c.escalate, max(c.max_margin, base))
        self._last = (t, self.race.switches, margin)
        # escalate 1 (margin stays walk_cost_margin): the race as before the escalation, with the
        # heading race's own margin and raced on after a switch
        self.race.start(found, h.x[:2].copy(), min_frames=c.race_frames,
                        walk_margin=margin if c.escalate > 1.0 else None)  # fmt: skip
        hist.clear()
        self._retry = t + c.retry_s
        log.info("frame %d: the track walked backwards for %.2f m; racing it against a search facing "
                 "%.0f deg (walking margin %.2f)", frame.index, dist, np.degrees(heading),
                 margin)  # fmt: skip
        return None
