#!/usr/bin/env python3
"""Per-frame cost of the generalisation mechanisms (docs/tracking.md, "Generalisation").

    python3 tools/bench_generalisation.py [--repeats 50]

Times, median of the repeats on one synthetic frame (a standing model's surface, 2500 points,
and 20000 room points outside the person): one observation of the body fit
(``BodyFit.observe``, default parameters), the static map's update and lookup
(``StaticMap``), and the clutter term's share of ``prepare`` (floors given vs not). Prints one
line per item in milliseconds.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mdcad.fusion.static import StaticMap  # noqa: E402
from mdcad.likelihood.reference import LikelihoodParams, NumpyLikelihood  # noqa: E402
from mdcad.model.kinematics import rest_pose  # noqa: E402
from mdcad.model.subject import BodyDimensions  # noqa: E402
from mdcad.tracker.bodyfit import BodyFit, BodyFitConfig, body_shape  # noqa: E402


def _median_ms(fn, repeats: int) -> float:
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=50)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "tests" / "tracker"))
    from test_bodyfit import surface_cloud  # the synthetic surface of the body-fit tests

    dims = BodyDimensions.standard(1.75)
    x = rest_pose()
    pts = surface_cloud(dims, body_shape(dims, 0.18), x, per_part=250)[:2500].astype(np.float32)
    fit = BodyFit(BodyFitConfig(every=1, update_every=10**9), dims, subject_given=True)
    obs = _median_ms(lambda: fit.observe(pts, x, 1.0, 1.0, 0.35), args.repeats)
    rng = np.random.default_rng(0)
    room = rng.uniform([-3, -3, 0.05], [3, 3, 2.5], (20000, 3))
    sm = StaticMap()
    t = [0.0]

    def update():
        t[0] += 1 / 30
        sm.update(room, t[0])

    upd = _median_ms(update, args.repeats)
    look = _median_ms(lambda: sm.lookup(pts, t[0]), args.repeats)
    lik = NumpyLikelihood(body_shape(dims), LikelihoodParams())
    floors = np.where(rng.random(len(pts)) < 0.1, 0.1, 1.0).astype(np.float32)
    idx = rng.choice(len(pts), 500, replace=False)
    base = rng.uniform(0, 1, 500)
    lik.set_points(pts)
    plain = _median_ms(lambda: lik.prepare(idx, base), args.repeats)
    lik.set_points(pts, floors)
    floored = _median_ms(lambda: lik.prepare(idx, base), args.repeats)
    print(f"body fit, one observation (every {BodyFitConfig().every} frames): {obs:.2f} ms")
    print(f"static map update, 20000 room points: {upd:.2f} ms")
    print(f"static map lookup, 2500 person points: {look:.3f} ms")
    print(f"prepare of 500 points: {plain:.3f} ms without floors, {floored:.3f} ms with")
    return 0


if __name__ == "__main__":
    sys.exit(main())
