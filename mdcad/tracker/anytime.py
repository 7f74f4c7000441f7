"""The tracker of the daemon: its work per frame set from outside (anytime tracking), and
re-initialisations amortised over the frames of a track that cannot be recovered.

:class:`AnytimeTracker` is a :class:`~mdcad.tracker.tracker.Tracker` with

* :meth:`set_work` — the next frames' particles per partition, annealing layers and points
  (a :class:`~mdcad.tracker.budget.Work`, at most the configured ones: the ceiling). The particle
  sets are resampled to the new size (a random subset, or drawn with replacement when growing:
  the next frame's diffusion spreads the copies), so the filter goes on from where it was.
  ``work_done`` says what the last frame did.
* re-initialisation without storms: a re-initialisation costs some ``R`` tracked frames
  (:meth:`AnytimeTracker.reinit_frames`: the search of each heading candidate over
  ``init_layers`` layers, counted in partition passes, about 23 frames at the defaults with two
  candidates). Its cost beyond a tracked frame, ``R - 1``, is a debt that every frame after it
  pays off by one (a frame that also tracks a heading race's rival adds its work instead); a lost
  track is re-initialised only when no debt is left, so that over any
  stretch of frames the re-initialisations add at most one tracked frame's work per frame: a
  track that cannot be recovered costs at most about twice a tracked frame on average (each frame
  in between is tracked and reported ``lost``), a track that is found and lost again and again
  too, and the first re-initialisation after a long tracked stretch is never delayed. The count is
  of work, not of time, so it is the same on any machine and a seeded run repeats.
  ``reinit_skipped`` counts the frames a re-initialisation waited.
* ``step_frames``: the work of the last step (``estimate`` and ``finish``) in tracked frames of
  its work: 1, plus one for a heading race's rival tracked beside it, plus each search from the
  frame alone (a (re-)initialisation, a heading race's or the walking-backwards check's search)
  at ``INIT_PASSES`` partition passes of ``init_layers`` layers per heading searched. The daemon's
  budget divides a step's time by it: a step that searched tells the time of a tracked frame
  too, instead of passing for one tens of times slower.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from mdcad.tracker.budget import Work
from mdcad.tracker.tracker import Tracker

__all__ = ["AnytimeTracker", "INIT_PASSES", "TRACK_PASSES"]

#: Partition passes of one heading candidate's search in a (re-)initialisation: the trunk, each
#: limb's two searches (upper part, whole limb) and two refinements of all five partitions.
INIT_PASSES = 1 + 4 * 2 + 2 * 5
#: Partition passes of a tracked frame: the trunk and the four limbs.
TRACK_PASSES = 5

log = logging.getLogger("mdcad.tracker")


class AnytimeTracker(Tracker):
    """A :class:`Tracker` whose work per frame the daemon's budget sets (see the module docstring)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.ceiling_config = self.config
        c = self.config
        self.work = Work(c.particles, c.layers, c.max_points)
        self.work_done: dict = {}
        self.reinit_skipped = 0
        self._debt = 0.0  # re-initialisations' cost beyond a tracked frame not yet paid (frames)
        self.step_frames = 1.0  # the last step's work in tracked frames (module docstring)
        self._search = self.initialiser.search
        self.initialiser.search = self._counted_search  # every search goes through it (facing too)

    # ------------------------------------------------------------------ work
    def set_work(self, work: Work) -> None:
        """Do ``work`` from the next frame on (each number at most the configured ceiling)."""
        c = self.ceiling_config
        work = Work(min(work.particles, c.particles), min(work.layers, c.layers),
                    min(work.points, c.max_points))
        if work == self.work:
            return
        self.work = work
        self.config = dataclasses.replace(c, particles=work.particles, layers=work.layers,
                                          max_points=work.points)
        m = work.particles
        if self.h is not None:
            self.h.particles = {k: self._resize(P, m) for k, P in self.h.particles.items()}
        if self.race.current is not None:
            rival = self.race.current.rival
            rival.particles = {k: self._resize(P, m) for k, P in rival.particles.items()}

    def _resize(self, P: np.ndarray, m: int) -> np.ndarray:
        if len(P) == m:
            return P
        idx = self.rng.choice(len(P), m, replace=len(P) < m)
        return np.array(P[np.sort(idx)])

    def _counted_search(self, frame, heading=None):
        hyps = self._search(frame, heading)
        c = self.config  # one search per heading: INIT_PASSES passes of init_layers layers each
        self.step_frames += len(hyps) * INIT_PASSES * c.init_layers / (TRACK_PASSES * c.layers)
        return hyps

    # ------------------------------------------------------------------ per frame
    def estimate(self, cloud):
        if self._unfinished is not None:
            self.finish()  # the last step's rest belongs to the last step
        self.step_frames = 2.0 if self.race.active else 1.0  # a race tracks the rival beside it
        pose = super().estimate(cloud)
        w = self.work
        self.work_done = {"particles": w.particles, "layers": w.layers, "points": int(pose.points)}
        return pose

    def finish(self) -> None:
        if self._unfinished is None:
            return
        # this frame pays one tracked frame of the debt; a heading race after a (re-)initialisation
        # tracks the rival too (a second tracked frame's work) and adds it
        self._debt = max(0.0, self._debt - 1.0 + (1.0 if self.race.active else 0.0))
        due = self.low >= self.config.lost_frames
        if due and self._debt > 0:
            self.reinit_skipped += 1
            low, self.low = self.low, 0  # finish() re-initialises only when low >= lost_frames
            try:
                super().finish()
            finally:
                self.low = low
            return
        frames = self.reinit_frames(self._unfinished[0].points) if due else 0.0
        inits, compared = self._initialisations, self.comparison_searches
        super().finish()
        if self._initialisations != inits:
            # what it cost beyond a tracked frame, paid by the frames after it (module docstring);
            # the searches that compared other clusters (tracker.candidates) cost as much each
            self._debt += max(0.0, frames * (1 + self.comparison_searches - compared) - 1.0)
            if self.low >= self.config.lost_frames:
                log.info("re-initialisation did not recover the track; the next in %.0f frames or more",
                         self._debt)  # fmt: skip

    def reinit_frames(self, pts: np.ndarray) -> float:
        """What a re-initialisation on ``pts`` costs, in tracked frames of the current work:
        per heading candidate, the trunk's search, two searches per limb and two refinement
        passes of the whole body, each over ``init_layers`` layers (``INIT_PASSES`` partition
        passes), against one pass per partition over ``layers`` layers (``TRACK_PASSES``)."""
        if self.dims is None or len(pts) < 20:
            return 0.0
        headings = len(self.initialiser.torso_candidates(pts)[1])
        c = self.config
        return headings * INIT_PASSES * c.init_layers / (TRACK_PASSES * c.layers)
