"""Body-dimension estimation from the first frames when no ``subject.yaml`` is given.

The paper leaves the subject's parameters theta to manual calibration or "automatic shape
fitting" (III-B). mdcad estimates the height from the fused cloud of a standing person: the top
of the head is the highest point (the floor is z = 0 in the world frame), taken as a high
percentile, first from one frame and then as the median over several frames so one noisy point
does not decide; with ``in_range`` only frames whose top an adult could have count (a chair or a
wall the cloud held before the person came into view does not). All dimensions then follow from
the standard adult proportions (``mdcad.model.subject.RATIOS``), and the shape model's radii
scale with the height (``mdcad.model.shape.ShapeModel.from_dimensions``).

Fitting the radii to the person's girth was tried and is not done (``CHANGELOG.md``, tracking
history; ``docs/tracking.md``, "What limits it").
"""

from __future__ import annotations

import numpy as np

from mdcad.model.subject import BodyDimensions

__all__ = ["estimate_height", "dimensions_from_height", "HeightEstimator", "HEIGHT_RANGE"]

#: Kinect-class sensors miss the top of the hair by about this much.
HEAD_TOP_MARGIN = 0.015


def estimate_height(points: np.ndarray) -> float:
    """Standing height (m) from one fused cloud ``(n, 3)`` in the world frame (floor z = 0)."""
    if len(points) < 20:
        raise ValueError("too few points to estimate the height")
    return float(np.percentile(points[:, 2], 99.7)) + HEAD_TOP_MARGIN


#: The adult heights (m) an estimate is clipped to.
HEIGHT_RANGE = (1.2, 2.2)


def dimensions_from_height(height: float) -> BodyDimensions:
    return BodyDimensions.standard(float(np.clip(height, *HEIGHT_RANGE)))


class HeightEstimator:
    """Collects per-frame height estimates and reports their median. ``in_range``: a frame
    whose estimate lies outside :data:`HEIGHT_RANGE` is not counted (the cloud was not a
    standing adult: a chair, a table, a wall joined to the person); ``rejected`` counts them."""

    def __init__(self, frames: int = 10, in_range: bool = False):
        self.frames = frames
        self.in_range = in_range
        self.values: list[float] = []
        self.rejected = 0

    def add(self, points: np.ndarray) -> None:
        if len(points) >= 20:
            h = estimate_height(points)
            if self.in_range and not HEIGHT_RANGE[0] <= h <= HEIGHT_RANGE[1]:
                self.rejected += 1
                return
            self.values.append(h)

    @property
    def ready(self) -> bool:
        return len(self.values) >= self.frames

    def dimensions(self) -> BodyDimensions:
        return dimensions_from_height(float(np.median(self.values)))
