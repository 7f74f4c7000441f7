"""Accuracy evaluation against ground truth: the paper's Table I and Fig. 12.

For every ground-truth sample (time t, markers RW, LW, RA, LA) the pose with the
nearest capture time is looked up. A sample with no pose within ``max_dt`` (20 ms), a
pose flagged ``lost``, or a missing marker counts as an error >= 0.20 m ("lost"). The
pose is compared with the markers where they were at the pose's own time ``t``, linearly
interpolated between the samples (``truth_at="pose"``): the cameras of a rig do not run on
the ground truth's sample clock (the simulator samples it at k / 30 s, its free-running
cameras some milliseconds later), and comparing a pose with the nearest sample instead
(``truth_at="sample"``, the earlier rule) charges the tracker with up to half a sample
period of motion that no estimate could remove (up to 1.9 cm for a wrist at 1.1 m/s). The
table gives, per marker and on average, the percentage of samples with error < 0.10,
< 0.15, < 0.20 and >= 0.20 m, and the mean error. ``mean`` averages the samples that
have a (not lost) pose; ``mean_all`` counts every lost sample as 0.20 m instead, so a
tracker cannot improve its mean by declaring hard frames lost.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mdcad.errors import RecordingError
from mdcad.formats.v1 import GroundTruth
from mdcad.model.kinematics import MARKERS

log = logging.getLogger("mdcad.evaluation")

#: A sample with no pose nearer in capture time than this (s) counts as lost.
MAX_DT = 0.020

__all__ = ["load_poses", "evaluate", "truth_at_times", "TRUTH_AT", "Evaluation", "format_table",
           "plot_errors", "THRESHOLDS"]

THRESHOLDS = (0.10, 0.15, 0.20)


def load_poses(path: str | Path) -> list[dict]:
    """POSE objects of a JSON-lines file (other classes are skipped).

    A last line cut short (no newline after it and not JSON: the writer was killed) is left out
    with a warning; any other line that is not JSON is an error."""
    path = Path(path)
    out = []
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RecordingError(str(path), f"cannot read poses: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise RecordingError(str(path), f"not a JSON-lines file (byte {exc.start} is not UTF-8)") from None
    lines = text.splitlines()
    for lineno, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            if lineno == len(lines) and not text.endswith("\n"):
                log.warning("%s: line %d is cut short (%s); scoring the %d poses before it",
                            path, lineno, exc.msg, len(out))  # fmt: skip
                break
            raise RecordingError(str(path), f"line {lineno}: not JSON ({exc.msg})") from None
        if not isinstance(obj, dict):
            raise RecordingError(str(path), f"line {lineno}: expected a JSON object")
        if obj.get("class") != "POSE":
            continue
        t = obj.get("t")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise RecordingError(str(path), f"line {lineno}: POSE without a finite 't'")
        out.append(obj)
    return out


@dataclass
class Evaluation:
    """``errors``: ``(k, 4)`` metres per ground-truth sample and marker (NaN = lost);
    ``t``: ``(k,)`` sample times."""

    t: np.ndarray
    errors: np.ndarray

    def samples_csv(self) -> str:
        """Each sample's errors as CSV: ``t,RW,LW,RA,LA`` (metres, 0.1 mm; empty = lost)."""
        lines = ["t," + ",".join(MARKERS)]
        for t, row in zip(self.t, self.errors, strict=True):
            cells = ["" if math.isnan(e) else f"{e:.4f}" for e in row]
            lines.append(f"{t:.6f}," + ",".join(cells))
        return "\n".join(lines) + "\n"

    def table(self) -> dict:
        rows = {}
        for j, name in enumerate([*MARKERS, "Avg"]):
            e = self.errors[:, j] if j < 4 else self.errors.reshape(-1)
            rows[name] = _row(e)
        return {"samples": int(len(self.t)), "markers": rows,
                "lost_frames_pct": round(100.0 * float(np.mean(np.isnan(self.errors).any(axis=1))), 2)
                if len(self.t) else 0.0}  # fmt: skip


def _row(e: np.ndarray) -> dict:
    n = len(e)
    ok = ~np.isnan(e)
    filled = np.where(ok, e, np.inf)
    row = {f"lt_{t:.2f}": round(100.0 * float(np.mean(filled < t)), 2) if n else 0.0 for t in THRESHOLDS}
    row["ge_0.20"] = round(100.0 * float(np.mean(filled >= THRESHOLDS[-1])), 2) if n else 0.0
    row["mean"] = round(float(np.mean(e[ok])), 4) if ok.any() else None
    row["mean_all"] = round(float(np.mean(np.where(ok, e, 0.20))), 4) if n else None
    row["lost_pct"] = round(100.0 * float(np.mean(~ok)), 2) if n else 0.0
    return row


TRUTH_AT = ("pose", "sample")


def truth_at_times(gt: GroundTruth, times: np.ndarray) -> np.ndarray:
    """The markers ``(len(times), 4, 3)`` linearly interpolated at ``times`` between the
    two samples around each (the first or last sample outside the samples' span). A marker
    unknown (NaN) at either sample is unknown in between."""
    times = np.asarray(times, dtype=np.float64)
    st = np.asarray(gt.t, dtype=np.float64)
    if len(st) == 1:
        return np.repeat(gt.markers[:1], len(times), axis=0)
    hi = np.clip(np.searchsorted(st, times), 1, len(st) - 1)
    lo = hi - 1
    w = np.clip((times - st[lo]) / np.maximum(st[hi] - st[lo], 1e-12), 0.0, 1.0)[:, None, None]
    a, b = gt.markers[lo], gt.markers[hi]
    out = a + w * (b - a)
    # exactly on a sample: that sample alone (its neighbour may be unknown)
    out = np.where(w == 0.0, a, np.where(w == 1.0, b, out))
    return out


def evaluate(gt: GroundTruth, poses: list[dict], max_dt: float = MAX_DT, truth_at: str = "pose") -> Evaluation:
    """Match poses to ground-truth samples by capture time and compute marker errors.

    ``truth_at``: ``"pose"`` compares each matched pose with the markers interpolated at
    the pose's time (:func:`truth_at_times`); ``"sample"`` with the matched sample's own
    markers."""
    if truth_at not in TRUTH_AT:
        raise ValueError(f"truth_at must be one of {TRUTH_AT}, got {truth_at!r}")
    pt = np.array([float(p["t"]) for p in poses]) if poses else np.zeros(0)
    order = np.argsort(pt, kind="stable")
    pt = pt[order]
    truth_at_pose = truth_at_times(gt, pt) if truth_at == "pose" else None
    errors = np.full((len(gt.t), 4), np.nan)
    for i, t in enumerate(gt.t):
        if len(pt) == 0:
            break
        k = int(np.searchsorted(pt, t))
        cands = [c for c in (k - 1, k) if 0 <= c < len(pt)]
        c = min(cands, key=lambda c: abs(pt[c] - t))
        if abs(pt[c] - t) > max_dt:
            continue
        pose = poses[order[c]]
        if pose.get("lost", False):
            continue
        markers = pose.get("markers") or {}
        at = gt.markers[i] if truth_at_pose is None else truth_at_pose[c]
        for j, name in enumerate(MARKERS):
            v = markers.get(name)
            truth = at[j]
            if v is None or len(v) != 3 or not np.all(np.isfinite(truth)):
                continue
            errors[i, j] = float(np.linalg.norm(np.asarray(v, dtype=np.float64) - truth))
    return Evaluation(t=np.asarray(gt.t), errors=errors)


def format_table(table: dict) -> str:
    """The Table I layout as text."""
    head = (f"{'Marker':<7}{'<0.10m [%]':>12}{'<0.15m [%]':>12}{'<0.20m [%]':>12}"
            f"{'>=0.20m [%]':>13}{'Avg. [m]':>10}")
    lines = [head, "-" * len(head)]
    for name, r in table["markers"].items():
        mean = "   n/a" if r["mean"] is None else f"{r['mean']:.3f}"
        lines.append(f"{name:<7}{r['lt_0.10']:>12.1f}{r['lt_0.15']:>12.1f}{r['lt_0.20']:>12.1f}"
                     f"{r['ge_0.20']:>13.1f}{mean:>10}")  # fmt: skip
    avg = table["markers"]["Avg"]
    lines.append(f"samples: {table['samples']}, frames lost (any marker): {table['lost_frames_pct']:.1f}%, "
                 f"mean with lost samples counted as 0.20 m: {avg['mean_all']}")  # fmt: skip
    return "\n".join(lines)


def plot_errors(ev: Evaluation, path: str | Path, title: str = "") -> None:
    """The paper's Fig. 12: marker error over time, lost samples marked at the top."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise RecordingError(str(path), "plotting needs matplotlib: pip install 'mdcad[plot]'") from exc
    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    t = ev.t - (ev.t[0] if len(ev.t) else 0.0)
    for j, (ax, name) in enumerate(zip(axes, MARKERS, strict=True)):
        e = ev.errors[:, j]
        ax.plot(t, e, lw=0.8, color="tab:blue")
        lost = np.isnan(e)
        if lost.any():
            ax.plot(t[lost], np.full(lost.sum(), 0.4), "|", color="tab:red", ms=6, label="lost")
            ax.legend(loc="upper right", fontsize=7)
        ax.axhline(0.1, color="0.6", lw=0.6, ls="--")
        ax.axhline(0.2, color="0.6", lw=0.6, ls=":")
        ax.set_ylim(0, 0.42)
        ax.set_ylabel(f"{name} [m]")
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    from mdcad.outputs import output_path

    with output_path(path) as tmp:  # an existing plot is replaced only by a whole one
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
