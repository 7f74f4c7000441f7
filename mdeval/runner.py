"""``mdeval run``: build the worlds of a part, track them with ``mdcad track``, score them with
``mdcad eval`` (both as subprocesses, the product path a user runs) and summarise.

Layout of ``--out DIR``::

    DIR/worlds/<world>/            the recording (format v1), reused when complete
    DIR/runs/<case>__<config>/     poses.jsonl, eval.json, track.log
    DIR/summary.json, summary.md   per case and overall, per configuration

A configuration is cameras (2: k0 and k1; 1: k0 alone) x subject (given: the recording's
subject.yaml with the body's true joint-to-joint lengths; estimated: ``--no-subject``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import yaml

from mdeval.errors import EXIT_FAILED, EvalError
from mdeval.split import Case
from mdeval.views import CLASSES, class_figures, marker_views, read_samples, view_classes

__all__ = ["run_cases", "summarise", "config_name"]


def _pname(particles) -> str:
    return f"_p{particles}" if particles else ""


def config_name(cameras: int, subject: str) -> str:
    return f"c{cameras}_{subject}"


def _world_dir(out: Path, case: Case, seconds: float) -> Path:
    return out / "worlds" / f"{case.world_name}_{seconds:g}s"


def ensure_world(case: Case, out: Path, seconds: float, passers, mocap_dir) -> Path:
    d = _world_dir(out, case, seconds)
    if (d / ".complete").is_file():
        return d
    cmd = [
        sys.executable,
        "-m",
        "mdeval",
        "render",
        str(d),
        "--motion",
        "+".join(case.motion),
        "--seed",
        str(case.world_seed),
        "--body",
        case.body,
        "--seconds",
        str(seconds),
    ]
    if passers:
        cmd += ["--passers", ",".join(passers)]
    if case.ideal:
        cmd += ["--ideal", ",".join(case.ideal)]
    if mocap_dir:
        cmd += ["--mocap", str(mocap_dir)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise EvalError(
            f"rendering {case.world_name} failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}",
            EXIT_FAILED,
        )
    return d


def world_clothing(world: Path) -> str | None:
    """The clothing of a rendered world's body (its ``simulation.yaml``), or None if unreadable."""
    try:
        meta = yaml.safe_load((Path(world) / "simulation.yaml").read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return None
    value = meta.get("clothing") if isinstance(meta, dict) else None
    return str(value) if value is not None else None


def _mdcad(*args) -> list[str]:
    return [sys.executable, "-m", "mdcad", *args]


def track_case(case: Case, rec: Path, out: Path, cameras: int, subject: str, particles, timeout,
               seconds: float, track_config=None) -> dict:
    run = out / "runs" / f"{case.name}_{seconds:g}s__{config_name(cameras, subject)}{_pname(particles)}"
    run.mkdir(parents=True, exist_ok=True)
    result = {
        "part": case.part,
        "seconds": seconds,
        "case": case.name,
        "config": config_name(cameras, subject),
        "motion": case.motion_label,
        "world_seed": case.world_seed,
        "tracker_seed": case.tracker_seed,
        "body": case.body,
    }
    clothing = world_clothing(rec)
    if clothing is not None:
        result["clothing"] = clothing
    if (run / "result.json").is_file():
        cached = json.loads((run / "result.json").read_text())
        changed = "clothing" not in cached and clothing is not None
        if changed:
            cached["clothing"] = clothing  # a run from before the clothing was recorded
        if "views" not in cached and "error" not in cached and (run / "poses.jsonl").is_file():
            cached.update(_score(run, rec, cameras))  # a run scored before the view split: scored again
            changed = True
        if changed:
            (run / "result.json").write_text(json.dumps(cached, indent=1))
        return cached
    cmd = _mdcad(
        "track", str(rec), "--out", str(run / "poses.jsonl"), "--seed", str(case.tracker_seed)
    )  # not --quiet: it would hide the summary line kept as track_line (no progress line off a terminal)
    if cameras == 1:
        cmd += ["--cameras", "k0"]
    if subject == "estimated":
        cmd += ["--no-subject"]
    if particles:
        cmd += ["--particles", str(particles)]
    if track_config:
        cmd += ["--config", str(track_config)]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        (run / "track.log").write_text(r.stdout + r.stderr)
        result["track_rc"] = r.returncode
    except subprocess.TimeoutExpired:
        result["track_rc"] = "timeout"
    result["track_s"] = round(time.monotonic() - t0, 1)
    if result["track_rc"] != 0:
        result["error"] = f"mdcad track exited {result['track_rc']}"
        return result
    result.update(_score(run, rec, cameras))
    if "error" in result:
        return result
    log = (run / "track.log").read_text()
    for line in log.splitlines():
        if line.startswith("frames "):
            result["track_line"] = line.strip()
    (run / "result.json").write_text(json.dumps(result, indent=1))
    return result


def _score(run: Path, rec: Path, cameras: int) -> dict:
    """``mdcad eval`` of a run's poses (the table and each sample's errors) and the figures per
    view class (``mdeval/views.py``) over the cameras the run used."""
    r = subprocess.run(
        _mdcad("eval", str(rec), str(run / "poses.jsonl"), "--json", str(run / "eval.json"),
               "--samples", str(run / "samples.csv")),
        capture_output=True,
        text=True,
    )  # fmt: skip
    if r.returncode != 0:
        return {"error": f"mdcad eval exited {r.returncode}: {r.stderr.strip()[-200:]}"}
    table = json.loads((run / "eval.json").read_text())
    avg = table["markers"]["Avg"]
    out = {"samples": table["samples"], "mean": avg["mean"], "mean_all": avg["mean_all"],
           "lt_0.10": avg["lt_0.10"], "ge_0.20": avg["ge_0.20"], "lost_pct": avg["lost_pct"],
           "markers": {k: v["mean"] for k, v in table["markers"].items() if k != "Avg"}}  # fmt: skip
    _, errors = read_samples(run / "samples.csv")
    _, seen = marker_views(rec, ["k0"] if cameras == 1 else None)
    n = min(len(errors), len(seen))
    out["views"] = class_figures(errors[:n], view_classes(seen[:n]))
    return out


def case_seconds(case: Case, seconds: float, circle_seconds: float) -> float:
    return circle_seconds if len(case.motion) > 1 else seconds


def run_cases(
    cases: list[Case],
    out: Path,
    configs: list[tuple[int, str]],
    seconds: float,
    jobs: int,
    passers_of,
    particles=None,
    timeout=3600,
    mocap_dir=None,
    log=print,
    circle_seconds: float | None = None,
    on_result=None,
    track_config=None,
) -> list[dict]:
    """Every case in every configuration, configuration by configuration (the first one
    complete before the next starts), ``jobs`` cases at a time; ``on_result(results)`` after
    each finished run (the summary is rewritten as the runs come in). ``track_config``: an mdcad
    config file every ``mdcad track`` runs with (``--config``; e.g. a mechanism switched off)."""
    out.mkdir(parents=True, exist_ok=True)
    results: list[dict] = []
    circle_seconds = circle_seconds or seconds

    def one(case: Case, cams: int, subj: str) -> dict:
        secs = case_seconds(case, seconds, circle_seconds)
        t0 = time.monotonic()
        rec = ensure_world(case, out, secs, passers_of(case), mocap_dir)
        t_render = time.monotonic() - t0
        r = track_case(case, rec, out, cams, subj, particles, timeout, secs, track_config)
        r["render_s"] = round(t_render, 1)
        m = "failed: " + r["error"] if "error" in r else f"mean {r['mean']} m, <0.10 {r['lt_0.10']} %"
        log(f"{case.name} {config_name(cams, subj)}: {m}")
        return r

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        for cams, subj in configs:
            futures = [pool.submit(one, case, cams, subj) for case in cases]
            for f in futures:
                results.append(f.result())
                if on_result:
                    on_result(results)
    return results


def _pool(items: list[dict]) -> dict:
    """Sample-weighted figures of ``items`` (each with ``samples``, ``mean``, ``lt_0.10``,
    ``ge_0.20``, ``lost_pct``): the mean weighted by the samples with a pose, the shares by all."""
    n = np.array([g["samples"] for g in items], dtype=float)
    valid = n * (1 - np.array([g["lost_pct"] for g in items]) / 100.0)
    means = np.array([g["mean"] if g["mean"] is not None else np.nan for g in items])
    have = np.isfinite(means) & (valid > 0)
    mean = float(np.sum(means[have] * valid[have]) / np.sum(valid[have])) if have.any() else None
    return {"samples": int(n.sum()), "mean": None if mean is None else round(mean, 4),
            **{k: round(float(np.sum(np.array([g[k] for g in items]) * n) / n.sum()), 2)
               for k in ("lt_0.10", "ge_0.20", "lost_pct")}}  # fmt: skip


def _pooled(rows: list[dict]) -> dict:
    """Sample-weighted figures over runs (the whole set as one recording)."""
    ok = [r for r in rows if "error" not in r and r.get("samples")]
    if not ok:
        return {"runs": 0, "failed": len(rows)}
    n = np.array([r["samples"] for r in ok], dtype=float)
    means = np.array([r["mean"] if r["mean"] is not None else np.nan for r in ok])
    have = np.isfinite(means)
    return {
        "runs": len(ok), "failed": len(rows) - len(ok), **_pool(ok),
        "mean_all": round(float(np.sum(np.array([r["mean_all"] for r in ok]) * n) / n.sum()), 4),
        "run_mean_sd": round(float(np.nanstd(means)), 4) if len(ok) > 1 else 0.0,
        "run_mean_min": round(float(np.nanmin(means)), 4) if have.any() else None,
        "run_mean_max": round(float(np.nanmax(means)), 4) if have.any() else None,
    }  # fmt: skip


def _pooled_views(rows: list[dict]) -> dict:
    """Per view class (``mdeval/views.py``), the class's samples of every run pooled."""
    ok = [r for r in rows if "error" not in r and r.get("views")]
    out = {}
    for cls in CLASSES:
        got = [r["views"][cls] for r in ok if r["views"][cls]["samples"]]
        out[cls] = _pool(got) if got else {"samples": 0}
    return out


def summarise(results: list[dict], meta: dict) -> dict:
    configs = sorted({r["config"] for r in results}, key=lambda c: (-int(c[1]), c))
    overall = {c: _pooled([r for r in results if r["config"] == c]) for c in configs}
    by_motion = {}
    for r in results:
        by_motion.setdefault(r["motion"], {}).setdefault(r["config"], []).append(r)
    motions = {m: {c: _pooled(v) for c, v in d.items()} for m, d in by_motion.items()}
    by_tseed = {}
    for r in results:
        by_tseed.setdefault(r["config"], {}).setdefault(str(r["tracker_seed"]), []).append(r)
    seeds = {c: {s: _pooled(v) for s, v in d.items()} for c, d in by_tseed.items()}
    views = {c: _pooled_views([r for r in results if r["config"] == c]) for c in configs}
    clothing = {}
    for c in configs:
        rows = [r for r in results if r["config"] == c and r.get("clothing")]
        for kind in sorted({r["clothing"] for r in rows}):
            mine = [r for r in rows if r["clothing"] == kind]
            clothing.setdefault(c, {})[kind] = {**_pooled(mine), "every_camera": _pooled_views(mine)["all"]}
    return {
        "meta": meta,
        "configs": configs,
        "overall": overall,
        "by_view": views,
        "by_clothing": clothing,
        "by_motion": motions,
        "by_tracker_seed": seeds,
        "runs": results,
    }


def _fmt(v, pct=False):
    if v is None:
        return "n/a"
    return f"{v:.1f}" if pct else f"{v:.3f}"


def _failed(o: dict) -> str:
    return f" (+{o['failed']} failed)" if o.get("failed") else ""


def summary_markdown(s: dict) -> str:
    meta = s["meta"]
    lines = [f"# mdeval {meta['part']} part", "", f"command: `{meta['command']}`", "",
             f"{meta['cases']} cases, clips at most {meta['seconds']} s, circles at most "
             f"{meta.get('circle_seconds', meta['seconds'])} s, mdcad {meta.get('mdcad_commit', '')}"
             + ("" if meta.get("complete", True) else " (INCOMPLETE: runs still going or stopped)"), "",
             "## Overall (every sample of every case; cameras: 2 = k0+k1, 1 = k0)", "",
             "| configuration | runs | samples | mean [m] | < 0.10 m [%] | >= 0.20 m [%] | lost [%] | "
             "mean, lost as 0.20 m | spread of run means (sd; min-max) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for c in s["configs"]:
        o = s["overall"][c]
        if not o.get("runs"):
            lines.append(f"| {c} | 0 | | | | | | | ({o.get('failed', 0)} failed) |")
            continue
        lines.append(
            f"| {c} | {o['runs']}{_failed(o)} | {o['samples']} | "
            f"{_fmt(o['mean'])} | {_fmt(o['lt_0.10'], 1)} | {_fmt(o['ge_0.20'], 1)} | "
            f"{_fmt(o['lost_pct'], 1)} | {_fmt(o['mean_all'])} | {_fmt(o['run_mean_sd'])}; "
            f"{_fmt(o['run_mean_min'])}-{_fmt(o['run_mean_max'])} |"
        )
    if any(d.get("all", {}).get("samples") is not None for d in s.get("by_view", {}).values()):
        lines += [
            "",
            "## By what the rig saw (mdeval/views.py: the cameras a run used with all four markers in view, "
            "occlusion not counted)",
            "",
            "| configuration | in view of | samples [%] | mean [m] | < 0.10 m [%] | >= 0.20 m [%] "
            "| lost [%] |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        names = {"all": "every camera", "some": "some camera, not all", "partly": "some markers only",
                 "none": "no camera"}  # fmt: skip
        for c, d in s["by_view"].items():
            total = sum(v.get("samples", 0) for v in d.values()) or 1
            for cls, o in d.items():
                if o.get("samples"):
                    lines.append(
                        f"| {c} | {names[cls]} | {100.0 * o['samples'] / total:.1f} | {_fmt(o['mean'])} | "
                        f"{_fmt(o['lt_0.10'], 1)} | {_fmt(o['ge_0.20'], 1)} | {_fmt(o['lost_pct'], 1)} |"
                    )
    if s.get("by_clothing"):
        lines += [
            "",
            "## By clothing (mdeval/body.py; the samples of every camera in view beside all of them)",
            "",
            "| configuration | clothing | runs | samples | mean [m] | < 0.10 m [%] | >= 0.20 m [%] "
            "| lost [%] | every camera in view: samples, mean [m], < 0.10 m [%] |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for c, d in s["by_clothing"].items():
            for kind, o in d.items():
                if not o.get("runs"):
                    continue
                a = o["every_camera"]
                seen = (f"{a['samples']}, {_fmt(a['mean'])}, {_fmt(a['lt_0.10'], 1)}" if a.get("samples")
                        else "none")  # fmt: skip
                lines.append(
                    f"| {c} | {kind} | {o['runs']}{_failed(o)} | {o['samples']} | {_fmt(o['mean'])} | "
                    f"{_fmt(o['lt_0.10'], 1)} | {_fmt(o['ge_0.20'], 1)} | {_fmt(o['lost_pct'], 1)} | {seen} |"
                )
    if any(len(v) > 1 for v in s["by_tracker_seed"].values()):
        lines += [
            "",
            "## By tracker seed",
            "",
            "| configuration | tracker seed | runs | mean [m] | < 0.10 m [%] | >= 0.20 m [%] |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for c, d in s["by_tracker_seed"].items():
            for seed, o in d.items():
                if o.get("runs"):
                    lines.append(
                        f"| {c} | {seed} | {o['runs']} | {_fmt(o['mean'])} | {_fmt(o['lt_0.10'], 1)} | "
                        f"{_fmt(o['ge_0.20'], 1)} |"
                    )
    lines += [
        "",
        "## Per motion (mean [m] / < 0.10 m [%] / >= 0.20 m [%])",
        "",
        "| motion | " + " | ".join(s["configs"]) + " |",
        "| --- |" + " --- |" * len(s["configs"]),
    ]
    for m, d in s["by_motion"].items():
        cells = []
        for c in s["configs"]:
            o = d.get(c)
            cells.append(
                ""
                if not o or not o.get("runs")
                else f"{_fmt(o['mean'])} / {_fmt(o['lt_0.10'], 1)} / {_fmt(o['ge_0.20'], 1)}"
                + (f" (sd {o['run_mean_sd']:.3f}, {o['runs']} runs)" if o["runs"] > 1 else "")
            )
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Per case",
        "",
        "| case | configuration | mean [m] | < 0.10 m [%] | >= 0.20 m [%] | lost [%] | track time [s] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in s["runs"]:
        if "error" in r:
            lines.append(f"| {r['case']} | {r['config']} | {r['error']} | | | | {r.get('track_s', '')} |")
        else:
            lines.append(
                f"| {r['case']} | {r['config']} | {_fmt(r['mean'])} | {_fmt(r['lt_0.10'], 1)} | "
                f"{_fmt(r['ge_0.20'], 1)} | {_fmt(r['lost_pct'], 1)} | {r.get('track_s', '')} |"
            )
    return "\n".join(lines) + "\n"


def write_summary(out: Path, s: dict) -> None:
    for name, text in (("summary.json", json.dumps(s, indent=1)), ("summary.md", summary_markdown(s))):
        tmp = out / (name + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, out / name)


def mdcad_commit() -> str:
    try:
        r = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parents[1],
            timeout=10,
        )
        return r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
