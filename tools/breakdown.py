#!/usr/bin/env python3
"""Where the errors of an mdeval run are: pooled over the runs in ``DIR/runs/``.

    python3 tools/breakdown.py DIR [--config c2_given] [--json OUT]

``DIR`` is the ``--out`` folder of ``mdeval run`` (``worlds/`` and ``runs/``). For every run of
the configuration (``c2_given`` by default: two cameras, subject.yaml given), each ground-truth
sample is matched with the pose nearest in time (within ``mdcad eval``'s 20 ms; the
markers are taken at the sample's time, where ``mdcad eval`` interpolates them to the pose's, so
the means differ from its by a few millimetres), classed by what the rig saw
(``mdeval/views.py``) and split three ways:

* **gross or near**: a pose whose four markers' centre lies more than 0.5 m (horizontally) from
  the true markers' centre tracks something else (a shelf, a passer-by); the table gives each
  class's samples with a pose, their mean and their share of the sum of the errors (so of the
  part's mean);
* **clothing and range**: the samples with the person whole in a camera's view (all four
  markers), by clothing (``bare``: none or loose trousers; ``dressed``: a skirt or a coat), by
  whether every camera or only some saw them whole, and by the range from the nearest such
  camera to the markers' centre;
* **heading**: of the samples seen whole by every camera, those whose tracked hips' right-to-left
  axis points against the true one (the markers' right-to-left axes, wrists and ankles summed):
  the body tracked turned round; and how often such poses, and the others, lean the trunk back
  by more than 20 degrees or extend a shoulder by more than 50 degrees;
* **sides**: the mean over the samples with a pose if each pair of markers (the wrists, the
  ankles) were scored the nearer way round, its own side or the other's: how much of the error
  is left and right taken for each other (a body turned round, legs crossed) rather than
  markers in the wrong place;
* **time since the start**: the samples by their time since the first ground-truth sample of
  their run (``SINCE_START`` bins): samples, lost, the mean of those with a pose and their share
  of the sum of the errors (the start of a clip, before a person is told from a shelf).

The camera positions are the true ones (``simulation.yaml``). It reads only what mdeval and
``mdcad track`` wrote; it changes nothing. Exit codes: 0, 2 (bad input, one line naming it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mdcad.errors import MdcadError  # noqa: E402
from mdcad.evaluation import MAX_DT, load_poses  # noqa: E402
from mdcad.outputs import write_text  # noqa: E402
from mdeval.views import CLASSES, marker_views, view_classes  # noqa: E402
from mdeval.writer import read_groundtruth  # noqa: E402

MARKERS = ("RW", "LW", "RA", "LA")
GROSS_M = 0.5
RANGES = (0.0, 2.5, 3.0, 3.5, 4.0, 5.0, 9.0)
SINCE_START = (0.0, 0.5, 1.0, 2.0, 4.0, float("inf"))  # s
DRESSED = {"skirt", "coat"}
BARE = {"none", "loose-trousers"}
LEAN_BACK = math.radians(20.0)
SHOULDER_BACK = math.radians(50.0)


def _world_of(run: Path, worlds: Path) -> Path | None:
    """The world a run tracked: its name less ``_t<seed>`` and ``__<config>``."""
    case, _, _ = run.name.partition("__")
    head, _, tail = case.rpartition("_t")
    seconds = tail.split("_", 1)[1] if "_" in tail else ""
    w = worlds / f"{head}_{seconds}"
    return w if w.is_dir() else None


def _poses(path: Path) -> tuple[np.ndarray, list[dict]]:
    """The POSE objects of a run (``mdcad eval``'s reader: a last line cut by a crash is left out)
    and their times."""
    poses = load_poses(path)
    return np.array([p["t"] for p in poses], dtype=np.float64), poses


def breakdown(out: Path, config: str = "c2_given") -> dict:
    """The pooled figures of the runs of ``config`` in ``out`` (see the module's doc)."""
    runs = sorted(r for r in (out / "runs").glob(f"*__{config}") if (r / "poses.jsonl").is_file())
    if not runs:
        raise ValueError(f"no runs of {config} with poses.jsonl under {out / 'runs'}")
    errors: dict[tuple[str, str], list[float]] = {}
    ranges: dict[tuple[str, str, int], list[float]] = {}
    heading = {"right": [], "turned": []}
    sides = []  # each posed sample's error with each marker pair scored the nearer way round
    since: dict[int, list[float]] = {}  # per SINCE_START bin: each sample's error (nan: lost)
    used = 0
    for run in runs:
        world = _world_of(run, out / "worlds")
        if world is None:
            continue
        sim = yaml.safe_load((world / "simulation.yaml").read_text()) or {}
        clothing = sim.get("clothing")
        group = "bare" if clothing in BARE else "dressed" if clothing in DRESSED else "other"
        try:
            eyes = {c["name"]: np.asarray(c["T_world_camera_true"], float)[:3, 3] for c in sim["cameras_true"]}
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ValueError(f"{world / 'simulation.yaml'}: no true camera poses (cameras_true): {exc!r}") from None
        cams = ["k0"] if config.startswith("c1") else [c for c in ("k0", "k1") if c in eyes]
        _, seen = marker_views(world, cams)
        cls = view_classes(seen)
        t_gt, mk = read_groundtruth(world / "groundtruth.csv")
        pt, poses = _poses(run / "poses.jsonl")
        used += 1
        for i, t in enumerate(t_gt):
            j = int(np.argmin(np.abs(pt - t))) if len(pt) else -1
            p = poses[j] if j >= 0 and abs(pt[j] - t) <= MAX_DT else None
            ok = p is not None and not p.get("lost") and "markers" in p
            e = None
            if ok:
                m = np.array([p["markers"][k] for k in MARKERS], dtype=np.float64)
                e = float(np.linalg.norm(m - mk[i], axis=1).mean())
                sides.append(sum(min(np.linalg.norm(m[a] - mk[i][a], axis=1).sum(),
                                     np.linalg.norm(m[a[::-1]] - mk[i][a], axis=1).sum())
                                 for a in ([0, 1], [2, 3])) / 4.0)  # fmt: skip
                off = float(np.hypot(*(m.mean(axis=0)[:2] - mk[i].mean(axis=0)[:2])))
                errors.setdefault((CLASSES[cls[i]], "gross" if off > GROSS_M else "near"), []).append(e)
            b_t = int(np.searchsorted(SINCE_START, t - t_gt[0], side="right") - 1)
            since.setdefault(min(b_t, len(SINCE_START) - 2), []).append(e if e is not None else np.nan)
            whole = [c for k, c in enumerate(cams) if seen[i, k].all()]
            if whole:
                centre = mk[i].mean(axis=0)
                r = min(float(np.linalg.norm(centre - eyes[c])) for c in whole)
                b = int(np.clip(np.searchsorted(RANGES, r, side="right") - 1, 0, len(RANGES) - 2))
                ranges.setdefault((group, "every" if len(whole) == len(cams) else "one", b), []).append(
                    e if e is not None else np.nan)
            if ok and len(whole) == len(cams) and "joints" in p and "dof" in p:
                hips = np.asarray(p["joints"]["rhip"][:2]) - np.asarray(p["joints"]["lhip"][:2])
                true = (mk[i][0, :2] - mk[i][1, :2]) + (mk[i][2, :2] - mk[i][3, :2])
                x = np.asarray(p["dof"], dtype=np.float64)
                heading["turned" if float(hips @ true) < 0 else "right"].append(
                    (x[4] < -LEAN_BACK, min(x[6], x[10]) < -SHOULDER_BACK))
    if not used:
        raise ValueError(f"no run of {config} under {out / 'runs'} has its world under {out / 'worlds'}")
    total = sum(len(v) for v in errors.values())
    esum = sum(float(np.sum(v)) for v in errors.values())
    out_errors = []
    for (c, kind), v in sorted(errors.items(), key=lambda kv: (CLASSES.index(kv[0][0]), kv[0][1])):
        a = np.asarray(v)
        out_errors.append({"view": c, "kind": kind, "samples": len(a), "share_pct": 100.0 * len(a) / total,
                           "mean": float(a.mean()), "error_share_pct": 100.0 * float(a.sum()) / esum})
    out_ranges = []
    for (g, every, b), v in sorted(ranges.items()):
        a = np.asarray(v)
        posed = a[~np.isnan(a)]
        out_ranges.append({"clothing": g, "whole_in": every, "range_m": [RANGES[b], RANGES[b + 1]],
                           "samples": len(a), "lost_pct": 100.0 * float(np.isnan(a).mean()),
                           "median": float(np.median(posed)) if len(posed) else None,
                           "lt_0.10": 100.0 * float(np.sum(posed < 0.10)) / len(a)})
    out_heading = {}
    for k, v in heading.items():
        a = np.asarray(v, dtype=bool).reshape(-1, 2)
        out_heading[k] = {"samples": len(a), "lean_back_pct": 100.0 * float(a[:, 0].mean()) if len(a) else None,
                          "shoulder_back_pct": 100.0 * float(a[:, 1].mean()) if len(a) else None}
    out_since = []
    for b_t, v in sorted(since.items()):
        a = np.asarray(v)
        posed = a[~np.isnan(a)]
        out_since.append({"since_s": [SINCE_START[b_t], SINCE_START[b_t + 1]], "samples": len(a),
                          "lost_pct": 100.0 * float(np.isnan(a).mean()),
                          "mean": float(posed.mean()) if len(posed) else None,
                          "error_share_pct": 100.0 * float(posed.sum()) / esum if esum else None})
    n = sum(h["samples"] for h in out_heading.values())
    return {"config": config, "runs": used, "posed_samples": total, "mean": esum / total if total else None,
            "errors": out_errors, "ranges": out_ranges, "since_start": out_since, "heading": out_heading,
            "sides_swapped_mean": float(np.mean(sides)) if sides else None,
            "turned_pct": 100.0 * out_heading["turned"]["samples"] / n if n else None}


def markdown(b: dict) -> str:
    lines = [f"{b['config']}: {b['runs']} runs, {b['posed_samples']} samples with a pose, mean {b['mean']:.3f} m"
             + ("" if b.get("sides_swapped_mean") is None else
                f" ({b['sides_swapped_mean']:.3f} m with each marker pair scored the nearer way round)"),
             "", "| in view of | pose | samples [%] | mean [m] | share of the error sum [%] |",
             "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in b["errors"]:
        lines.append(f"| {r['view']} | {r['kind']} | {r['share_pct']:.1f} | {r['mean']:.3f} | "
                     f"{r['error_share_pct']:.1f} |")  # fmt: skip
    lines += ["", "| clothing | whole in | range [m] | samples | lost [%] | median [m] | < 0.10 m [%] |",
              "| --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in b["ranges"]:
        med = "-" if r["median"] is None else f"{r['median']:.3f}"
        lines.append(f"| {r['clothing']} | {r['whole_in']} camera | {r['range_m'][0]:g}-{r['range_m'][1]:g} | "
                     f"{r['samples']} | {r['lost_pct']:.1f} | {med} | {r['lt_0.10']:.1f} |")  # fmt: skip
    lines += ["", "| since the start [s] | samples | lost [%] | mean [m] | share of the error sum [%] |",
              "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in b.get("since_start", ()):
        lo, hi = r["since_s"]
        mean = "-" if r["mean"] is None else f"{r['mean']:.3f}"
        share = "-" if r["error_share_pct"] is None else f"{r['error_share_pct']:.1f}"
        lines.append(f"| {lo:g}-{hi:g} | {r['samples']} | {r['lost_pct']:.1f} | {mean} | {share} |")
    h = b["heading"]
    lines += ["", f"seen whole by every camera, with a pose: {h['right']['samples'] + h['turned']['samples']} "
              f"samples, turned round {b['turned_pct']:.1f} %" if b["turned_pct"] is not None else ""]
    for k in ("right", "turned"):
        if h[k]["samples"]:
            lines.append(f"  {k}: {h[k]['samples']} samples, trunk leaning back > 20 deg {h[k]['lean_back_pct']:.1f} %, "
                         f"a shoulder extended > 50 deg {h[k]['shoulder_back_pct']:.1f} %")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="where the errors of an mdeval run are (pooled figures)")
    ap.add_argument("out", type=Path, help="an mdeval run's --out folder (worlds/, runs/)")
    ap.add_argument("--config", default="c2_given", help="the runs' configuration (default c2_given)")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON here")
    args = ap.parse_args(argv)
    try:
        b = breakdown(args.out, args.config)
        if args.json:  # written whole or not at all
            write_text(args.json, json.dumps(b, indent=1))
    except (ValueError, OSError, yaml.YAMLError, MdcadError) as exc:
        print(f"breakdown: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(markdown(b))
    return 0


if __name__ == "__main__":
    sys.exit(main())
