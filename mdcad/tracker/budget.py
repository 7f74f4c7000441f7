"""Anytime tracking: the tracker's work per frame, and a controller that fits it to a time budget.

The paper's parameters (2000 particles per partition, the configured annealing layers and
points per frame) are the **ceiling**: on a machine that has the time, every frame gets
them. When frames take longer than the budget (one camera period by default, so that the
tracker keeps camera rate), :class:`BudgetController` steps the work down a fixed ladder of
:class:`Work` levels, and back up when there is time again:

* first fewer particles (down to half the ceiling), with the ceiling's layers and points;
* then fewer points per frame (down to ``MIN_POINTS_FRACTION`` of the ceiling) as well;
* then one annealing layer less, and fewer particles again, down to ``min_particles``.

The cost of a level is predicted from the current level's measured time (an exponential
average) scaled by the levels' relative work (particles x layers x points, on the clouds seen)
plus a fixed part that no level removes: ``FIXED_FRACTION`` of the ceiling's time until frames
at two levels have been measured, then fitted to the recent frames (a line through the levels'
median work and time). When no level fits the budget (the fixed part alone is over it), the work
is cut only while that buys time (to within ``LITTLE`` of the lowest level's time), never raised
while frames are over the budget, and frames are skipped.
Going down is immediate (the first frame over the
budget), going up waits ``UP_FRAMES`` frames under the budget and goes one level at a time,
so that the level does not flutter. Pure bookkeeping: no threads, no clock (the caller
measures the frames), so it is tested exactly.

A tracker takes the work through ``Tracker.set_work(work)``; offline tracking (``mdcad track``)
never sets it and runs at the ceiling.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["Work", "ladder", "BudgetController", "UP_FRAMES", "TARGET", "FIXED_FRACTION", "LITTLE"]

#: The controller aims at this fraction of the budget (the rest absorbs a frame's jitter).
TARGET = 0.85
#: Frames in a row predicted to fit the next level up (at TARGET) before the level goes up.
UP_FRAMES = 10
#: Part of the ceiling's time per frame that fewer particles, layers or points do not remove
#: (the host's side: thinning, subsets, transforms), assumed for levels not yet measured.
FIXED_FRACTION = 0.2
#: The lowest levels keep at least this fraction of the ceiling's points per frame.
MIN_POINTS_FRACTION = 0.5
#: Weight of a new measurement in a level's exponential average of its time.
SMOOTHING = 0.3
#: Frames whose (work, time) pairs the fixed part of a frame's time is fitted to.
SAMPLES = 120
#: Frames a level needs among those before its median counts in the fit.
MIN_LEVEL_FRAMES = 3
#: When no level fits the budget, the work is cut no further than to within this fraction of
#: the lowest level's predicted time (less work would buy little rate and cost accuracy).
LITTLE = 0.15


@dataclass(frozen=True)
class Work:
    """The work of one tracker frame: ``particles`` per partition, annealing ``layers`` per
    partition, and the cloud thinned to at most ``points`` points."""

    particles: int
    layers: int
    points: int

    def __post_init__(self):
        if self.particles < 1 or self.layers < 1 or self.points < 1:
            raise ValueError(f"work must be positive, got {self}")

    def units(self) -> float:
        """The work in likelihood evaluations' terms (particles x layers x points)."""
        return float(self.particles) * self.layers * self.points

    def as_dict(self) -> dict:
        return {"particles": self.particles, "layers": self.layers, "points": self.points}


def ladder(ceiling: Work, min_particles: int = 100) -> list[Work]:
    """The levels from ``ceiling`` (first) down, each doing less work than the one before."""
    p0, l0, n0 = ceiling.particles, ceiling.layers, ceiling.points
    floor_p = max(1, min(int(min_particles), p0))
    n_min = max(1, int(round(n0 * MIN_POINTS_FRACTION)))
    levels = [ceiling]

    def add(p: float, layers: int, n: float) -> None:
        w = Work(max(floor_p, int(round(p))), max(1, layers), max(n_min, int(round(n))))
        if w.units() < levels[-1].units():
            levels.append(w)

    for f in (0.75, 0.5):  # fewer particles
        add(p0 * f, l0, n0)
    for g in (0.75, MIN_POINTS_FRACTION):  # and fewer points
        add(p0 * 0.5, l0, n0 * g)
    layers = l0
    while layers > 1:  # one layer less at a time, at the same particles
        layers -= 1
        add(p0 * 0.5, layers, n_min)
    f = 0.5
    while p0 * f > floor_p:  # then fewer particles again, down to the floor
        f *= 0.7
        add(max(p0 * f, floor_p), layers, n_min)
    return levels


class BudgetController:
    """Chooses the :class:`Work` of the next frame from the measured time of the last ones.

    ``ceiling``: the configured work (the most it ever asks for). ``budget_s``: the time a
    whole frame may take (fusion, the tracker's step and the rest of it), e.g. one camera
    period. ``enabled=False``: always the ceiling (STATUS still reports it).
    """

    def __init__(self, ceiling: Work, budget_s: float, min_particles: int = 100, enabled: bool = True):
        if budget_s <= 0:
            raise ValueError("budget must be positive")
        self.levels = ladder(ceiling, min_particles)
        self.budget_s = float(budget_s)
        self.enabled = bool(enabled)
        self.level = 0
        self.reason = "ceiling"
        self.frames = 0
        self.reduced = 0  # frames tracked below the ceiling
        self._time: float | None = None  # exponential average of the current level's frame time (s)
        self._fits_up = 0
        self._up_wait = UP_FRAMES  # doubles after a step up that had to come back down at once
        self._since_change = 0
        self._came_up = False  # the current level was reached by a step up
        self._cloud: int | None = None  # points of the last cloud (before thinning)
        self._samples: deque = deque(maxlen=SAMPLES)  # (level, work / the ceiling's, seconds), recent frames
        self.fixed = FIXED_FRACTION  # the part of a frame's time that less work does not remove

    @property
    def work(self) -> Work:
        """The work to do in the next frame."""
        return self.levels[self.level]

    def _units(self, level: int) -> float:
        """The work of ``level`` on the clouds seen (a cloud smaller than a level's points is
        not thinned: fewer points to keep than it has does not make the level cheaper)."""
        w = self.levels[level]
        n = w.points if self._cloud is None else min(w.points, self._cloud)
        return float(w.particles) * w.layers * max(n, 1)

    def _share(self, level: int) -> float:
        """Time of ``level`` relative to the ceiling's: the fixed part plus the work's."""
        f = self.fixed
        return f + (1.0 - f) * self._units(level) / self._units(0)

    def _refit(self) -> None:
        """The fixed part of a frame's time, from the frames measured at two or more levels: a
        line through each level's median (work, time) by least squares, each level weighted by
        its frames (a loaded machine's frame times scatter several-fold at one level: a line
        through the raw frames followed that scatter, and a few slow frames at one level could
        make the fixed part 0.95, every level "as fast" as the lowest, and the work go back to
        the ceiling); once two levels have ``MIN_LEVEL_FRAMES`` frames among the recent ones,
        levels with fewer do not count. ``FIXED_FRACTION`` until two levels were measured,
        and when the line makes no sense (the load changed more than the level did)."""
        by_level: dict[int, list[tuple[float, float]]] = {}
        for level, u, t in self._samples:
            by_level.setdefault(level, []).append((u, t))
        med = [(float(np.median([u for u, _ in v])), float(np.median([t for _, t in v])), len(v))
               for v in by_level.values()]  # fmt: skip
        settled = [m for m in med if m[2] >= MIN_LEVEL_FRAMES]
        med = settled if len(settled) >= 2 else med  # until then a level's first frames count too
        if len(med) < 2:
            return
        u = np.array([m[0] for m in med])
        t = np.array([m[1] for m in med])
        n = np.array([m[2] for m in med], dtype=float)
        um, tm = float(np.average(u, weights=n)), float(np.average(t, weights=n))
        var = float(np.average((u - um) ** 2, weights=n))
        if var <= 1e-12:
            return
        b = float(np.average((u - um) * (t - tm), weights=n)) / var
        a = tm - b * um
        if b > 0 and a >= 0:
            self.fixed = float(np.clip(a / (a + b), 0.05, 0.95))

    def predict(self, level: int) -> float | None:
        """Predicted seconds per frame at ``level``, from the current level's measured time
        (None before a frame was measured at it)."""
        if self._time is None:
            return None
        return self._time * self._share(level) / self._share(self.level)

    def _move(self, level: int) -> None:
        if level > self.level and self._came_up and self._since_change < 5:
            self._up_wait = min(2 * self._up_wait, 32 * UP_FRAMES)  # the step up did not fit
        self._came_up = level < self.level
        self._time = self.predict(level)
        self.level = level
        self._fits_up = 0
        self._since_change = 0

    def observe(self, seconds: float, level: int | None = None, cloud_points: int | None = None) -> Work:
        """A frame done at ``level`` (default: the current one) on a cloud of ``cloud_points``
        points took ``seconds`` in all; returns the work of the next frame. A frame measured
        at another level than the current one (the level changed meanwhile) only counts."""
        level = self.level if level is None else level
        if cloud_points is not None and cloud_points > 0:
            self._cloud = int(cloud_points)
        self.frames += 1
        if level > 0:
            self.reduced += 1
        if not self.enabled or level != self.level:
            return self.work
        self._since_change += 1
        if self._came_up and self._since_change == 2 * UP_FRAMES:
            self._up_wait = UP_FRAMES  # the step up held
        s = float(seconds)
        old = self._time
        # a frame slower than the average counts at once in good part, a faster one slowly
        self._time = s if old is None else old + (SMOOTHING if s < old else 0.6) * (s - old)
        self._samples.append((level, self._units(level) / self._units(0), s))
        self._refit()
        target = TARGET * self.budget_s
        if self._time > target:
            fits = [i for i in range(len(self.levels)) if self.predict(i) <= target]
            if fits:
                best = min(fits)  # the most work that fits
                self.reason = f"over budget: {1e3 * s:.1f} ms a frame, budget {1e3 * self.budget_s:.1f} ms"
            else:
                # no level fits: less work is done only while it buys time (frames are skipped),
                # and never more work than now: a frame over the budget is no evidence that more
                # work would be cheap (a loaded machine's scatter can make the fitted fixed part
                # nearly all of a frame, every level as fast as the lowest; the work went back to
                # the ceiling there, 2 poses/s)
                floor = self.predict(len(self.levels) - 1)
                best = min(i for i in range(len(self.levels)) if self.predict(i) <= (1 + LITTLE) * floor)
                best = max(best, self.level)
                self.reason = (f"no level fits ({1e3 * s:.1f} ms a frame, budget "
                               f"{1e3 * self.budget_s:.1f} ms): less work buys little")  # fmt: skip
            if best != self.level:
                self._move(best)
            return self.work
        if self.level > 0:
            up = self.level - 1
            while up > 0 and self._units(up) <= self._units(self.level):
                up -= 1  # a level that does no more work on these clouds is no step up
            while up > 0 and self._units(up - 1) <= self._units(up):
                up -= 1  # of levels doing the same work, the one with the most configured
            if self.predict(up) <= target:
                self._fits_up += 1
                if self._fits_up >= self._up_wait:
                    self._move(up)
            else:
                self._fits_up = 0
        if self.level == 0:
            self.reason = "ceiling"
        return self.work

    def status(self) -> dict:
        """The STATUS ``work`` object: the work of the next frame, its level, why reduced."""
        out = {**self.work.as_dict(), "level": self.level, "levels": len(self.levels),
               "budget_ms": round(1e3 * self.budget_s, 1), "reason": self.reason[:80]}  # fmt: skip
        if self._time is not None:
            out["frame_ms"] = round(1e3 * self._time, 1)
        return out
