"""OpenCL against NumPy on one tracked frame's likelihood calls (:func:`compare_likelihoods`)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mdcad.bench.config import CEILING_EVALS_PER_S
from mdcad.bench.likelihoods import CapturingLikelihood
from mdcad.bench.stats import stats
from mdcad.bench.tracking import _tracker_for


def compare_likelihoods(
    rec_path: Path,
    particles: int = 2000,
    seed: int = 0,
    device: str | None = None,
    frame: int = 6,
    repeats: int = 5,
    numpy_calls: int | None = None,
    ceiling: float | None = None,
) -> dict:
    """The OpenCL likelihood against the NumPy reference on one tracked frame's work.

    The recording is tracked up to ``frame`` (the first frames initialise); the ``frame``-th
    step's ``set_points``/``prepare``/``evaluate`` calls are captured and replayed on a fresh
    OpenCL likelihood (median of ``repeats`` after one warm-up call) and on the NumPy
    reference (one call each; only the first ``numpy_calls`` of each distinct parts tuple when
    given). The ratio is NumPy time / OpenCL time summed over the calls both ran.
    """
    from mdcad.errors import CLError
    from mdcad.fusion.fusion import FusionConfig
    from mdcad.fusion.grouping import GroupingConfig
    from mdcad.likelihood.checking import tolerance_nats
    from mdcad.likelihood.opencl import OpenCLLikelihood
    from mdcad.likelihood.reference import LikelihoodParams, NumpyLikelihood
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.offline import iter_poses

    rec = open_offline(rec_path)
    tracker, cap = _tracker_for(rec, particles, seed, device, wrap=CapturingLikelihood)
    captured_frame, inits = None, None
    gen = iter_poses(rec, tracker, FusionConfig(), GroupingConfig())
    for i, _ in enumerate(gen, 1):
        if cap.armed:
            if cap.calls_seen and tracker.initialisations == inits:
                captured_frame = i
                break
            # nothing scored, or an (re-)initialisation ran: capture the next frame instead
            cap.armed, cap.prepared, cap.calls_seen, cap._ctx_ids = False, [], [], {}
        if i >= frame - 1:
            cap.armed, inits = True, tracker.initialisations
    gen.close()
    if captured_frame is None or cap.points is None:
        return {"error": f"no tracked frame to capture within {rec_path} (fewer than {frame} frames?)"}
    params = LikelihoodParams(alpha=tracker.config.alpha, sigma=tracker.config.sigma)
    try:
        cl = OpenCLLikelihood(tracker.shape, params, device=device or tracker.config.device or None)
    except CLError as exc:
        return {"error": f"no OpenCL likelihood to compare: {exc}"}
    ref = NumpyLikelihood(tracker.shape, params)
    cl.set_points(cap.points, cap.clutter_cost)
    ref.set_points(cap.points, cap.clutter_cost)
    ctx_cl = [cl.prepare(p.index, p.base) for p in cap.prepared]
    ctx_np = [ref.prepare(p.index, p.base) for p in cap.prepared]
    n_points = len(cap.points)
    per_parts: dict[tuple, int] = {}
    rows = []
    for call in cap.calls_seen:
        W, parts = call.world_to_part, call.parts
        c_cl = ctx_cl[call.prepare]
        def run_cl(c_cl=c_cl, W=W, parts=parts, limb=call.limb, torso=call.torso):
            # the call as the tracker made it: partitions build their transforms on the device
            if limb is not None:
                return cl.evaluate_limb(c_cl, *limb)
            if torso is not None:
                return cl.evaluate_torso(c_cl, *torso)
            return cl.evaluate(c_cl, W, parts)

        got = run_cl()  # warm-up (program build on first use)
        wall = []
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            run_cl()
            wall.append(time.perf_counter() - t0)
        p = cap.prepared[call.prepare]
        s = n_points if p.index is None else len(p.index)
        row = {
            "parts": list(parts),
            "particles": int(len(W)),
            "points": int(s),
            "evaluations": int(len(W) * s * len(parts)),
            "opencl_ms": 1e3 * float(np.median(wall)),
            "opencl_min_ms": 1e3 * float(np.min(wall)),
        }
        seen = per_parts.get(parts, 0)
        if numpy_calls is None or seen < numpy_calls:
            per_parts[parts] = seen + 1
            t0 = time.perf_counter()
            want = ref.evaluate(ctx_np[call.prepare], W, parts)
            row["numpy_ms"] = 1e3 * (time.perf_counter() - t0)
            row["ratio"] = row["numpy_ms"] / row["opencl_ms"] if row["opencl_ms"] > 0 else None
            row["max_abs_diff_nats"] = float(np.max(np.abs(got - want))) if len(got) else 0.0
            row["tolerance_nats"] = float(tolerance_nats(s))
        row["opencl_evals_per_s"] = (
            row["evaluations"] / (1e-3 * row["opencl_ms"]) if row["opencl_ms"] else None
        )
        rows.append(row)
    both = [r for r in rows if "numpy_ms" in r]
    ceil = ceiling or CEILING_EVALS_PER_S  # this run's probe kernel when measured, else the notes' figure
    cl_sum = sum(r["opencl_ms"] for r in both)
    np_sum = sum(r["numpy_ms"] for r in both)
    ev_all = sum(r["evaluations"] for r in rows)
    cl_all = sum(r["opencl_ms"] for r in rows)
    return {
        "recording": str(rec_path),
        "frame": int(captured_frame),
        "device": cl.device_name,
        "particles": int(particles),
        "frame_points": int(n_points),
        "calls": len(rows),
        "calls_on_numpy": len(both),
        "opencl_repeats": int(max(1, repeats)),
        "opencl_ms_per_frame": cl_all,
        "opencl_ms_compared": cl_sum,
        "numpy_ms_compared": np_sum,
        "ratio": np_sum / cl_sum if cl_sum > 0 else None,
        "ratio_per_call": stats(r["ratio"] for r in both if r.get("ratio")),
        "evaluations_per_frame": int(ev_all),
        "opencl_evals_per_s": ev_all / (1e-3 * cl_all) if cl_all > 0 else None,
        "numpy_evals_per_s": sum(r["evaluations"] for r in both) / (1e-3 * np_sum) if np_sum > 0 else None,
        "ceiling_fraction": ev_all / (1e-3 * cl_all) / ceil if cl_all > 0 else None,
        "ceiling_evals_per_s": ceil,
        "ceiling_measured": ceiling is not None,
        "max_abs_diff_nats": max((r["max_abs_diff_nats"] for r in both), default=None),
        "tolerance_nats": max((r["tolerance_nats"] for r in both), default=None),
        "by_parts": _by_parts(rows),
        "rows": rows,
    }


def _by_parts(rows: list[dict]) -> list[dict]:
    """The replayed calls summed per parts tuple (i.e. per partition): calls, OpenCL ms,
    NumPy ms where run, evaluations and the kernel's evaluations per second."""
    out: dict[tuple, dict] = {}
    for r in rows:
        g = out.setdefault(
            tuple(r["parts"]),
            {
                "parts": list(r["parts"]),
                "calls": 0,
                "opencl_ms": 0.0,
                "evaluations": 0,
                "points": r["points"],
            },
        )
        g["calls"] += 1
        g["opencl_ms"] += r["opencl_ms"]
        g["evaluations"] += r["evaluations"]
        if "numpy_ms" in r:
            g["numpy_ms"] = g.get("numpy_ms", 0.0) + r["numpy_ms"]
    for g in out.values():
        g["opencl_evals_per_s"] = g["evaluations"] / (1e-3 * g["opencl_ms"]) if g["opencl_ms"] > 0 else None
    return list(out.values())
