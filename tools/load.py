#!/usr/bin/env python3
"""mdcad under a competing load: `mdcad run` on the simulated rig beside busy-loop processes.

A competing load is processes that each keep one core busy (a tight loop in Python, what a game
or a tele-presence client beside mdcad does to it). This script starts them itself, each bounded
in time (it exits on its own after ``--seconds`` plus a margin, whatever happens to this script),
and stops them when it is done.

Usage (from the repository root)::

    tools/load.py run [--loops 2] [--seconds 60] [--budget-ms 0] [--min-particles N] [--json FILE]
        `mdcad run` on the simulated rig beside LOOPS busy loops (0 = quiet), counted from 8 s
        after the first tracked pose: poses/s, age_ms p50/p99, the marker error against the
        simulator's truth (mean, < 0.10 m, >= 0.20 m), the tracker's work (STATUS work); one
        table row (the whole STATUS at the end in --json).
    tools/load.py table [--loops 2] [--seconds 40] [--budgets 33,20,12,6]
        the same for several budgets (pipeline.budget_ms): how accuracy falls as the budget shrinks.
    tools/load.py levels [--seconds 10] [--frames-levels all]
        offline, deterministic: a simulated recording of the same rig tracked at each work level of
        the budget's ladder (the work the daemon's budget steps through): the time a frame takes at
        each level (relative to the ceiling, measured in the same run) and the marker error.
    tools/load.py storm REC [--cameras k0] [--particles N] [--frames N] [--trackers plain,amortised]
        offline: REC tracked by the plain tracker and by the one of `mdcad track` / `mdcad run`
        (re-initialisations amortised): re-initialisations, lost frames, the mean time of a lost
        frame against the median time of a frame without a search from the frame alone (a
        tracked frame), in the same run.
    tools/load.py beside [--loops 2] [--seconds 900] -- CMD ...
        runs CMD (e.g. a pytest command) beside the busy loops; exits with CMD's status.

The figures in docs/reliability.md ("Under load") come from ``tools/load.py run --loops 2`` and
``--loops 0`` and ``tools/load.py table``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: The simulated rig of the figures (the end-to-end test's motion and seed).
MOTION, SEED = "procedural-walk", 0
#: Seconds after the first tracked pose before poses are counted (the track settles, the budget adapts).
WARMUP_S = 8.0
#: Seconds from the first pose (lost ones go out during the first initialisation) that the first
#: tracked pose is waited for at most.
FIRST_TRACKED_S = 120.0

_BUSY = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"


@contextlib.contextmanager
def busy_loops(n: int, seconds: float):
    """``n`` processes that each keep a core busy for at most ``seconds`` (they end on their own)."""
    procs = [subprocess.Popen([sys.executable, "-c", _BUSY.format(s=float(seconds))]) for _ in range(n)]
    try:
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def measure(loops: int, seconds: float, budget_ms: float = 0.0, anytime: bool = True,
            particles: int = 0, min_particles: int = 0, keep_log: Path | None = None,
            render_priority: str = "camera", nice: str = "") -> dict:
    """One run of `mdcad run` on the simulated rig beside ``loops`` busy loops; its figures.

    ``nice``: ``pipeline.nice`` of the daemon ("": the config's default; "null": as started)."""
    from mdcad.errors import MdcadError
    from mdcad.model.kinematics import MARKERS
    from mdcad.server.client import PoseClient, free_udp_port
    from mdcad.sim.rig import SimulatedRig

    tracker = f", particles: {particles}" if particles else ""
    floor = f", min_particles: {min_particles}" if min_particles else ""
    cfg_text = (f"simulation: {{cameras: 2, motion: {MOTION}, seed: {SEED}, render_priority: {render_priority}}}\n"
                f"pipeline: {{anytime: {str(anytime).lower()}, budget_ms: {budget_ms}{floor}"
                f"{f', nice: {nice}' if nice else ''}}}\n"
                f"tracker: {{seed: 0{tracker}}}\n"
                f"logging: {{level: {'info' if keep_log else 'warning'}}}\n")  # fmt: skip
    truth = SimulatedRig(cameras=2, motion=MOTION, seed=SEED)
    total = seconds + WARMUP_S + FIRST_TRACKED_S + 90.0  # start-up (kernels compiling) included
    with tempfile.TemporaryDirectory() as tmp, busy_loops(loops, total + 30):
        cfg = Path(tmp) / "mdcad.yaml"
        cfg.write_text(cfg_text)
        port = free_udp_port()
        log = open(Path(tmp) / "daemon.log", "w+")
        cmd = [sys.executable, "-m", "mdcad", "run", "--config", str(cfg), "--port", str(port)]
        proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=log)
        poses, status = [], {}
        try:
            with PoseClient("127.0.0.1", port, timeout=2.0) as c:
                end = time.monotonic() + 90.0
                while True:  # the daemon answers once bound; poses come once the pipeline is warm
                    if proc.poll() is not None:
                        log.seek(0)
                        raise SystemExit(f"mdcad run exited {proc.returncode}: {log.read()[-2000:]}")
                    try:
                        c.subscribe()
                        break
                    except Exception:
                        if time.monotonic() > end:
                            raise SystemExit("mdcad run did not answer in 90 s") from None
                        time.sleep(0.5)
                first_any = first = None
                stop_at = give_up = None
                try:
                    for msg in c.poses(idle_timeout=60.0):
                        now = time.monotonic()
                        if first_any is None:  # the first pose (lost ones go out while initialising)
                            first_any = now
                            give_up = now + FIRST_TRACKED_S + WARMUP_S + seconds
                        if first is None and not msg["lost"]:  # the window starts at the first tracked pose
                            first = now
                            stop_at = now + WARMUP_S + seconds
                        if first is not None and now >= first + WARMUP_S:
                            poses.append((now, msg))
                        if (stop_at is not None and now >= stop_at) or now >= give_up:
                            break
                except MdcadError as exc:  # no pose for a minute: reported as such
                    print(f"# {exc}", file=sys.stderr)
                status = c.status()
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
            if keep_log:  # the daemon's log (INFO: each re-initialisation, heading switch) kept
                log.seek(0)
                Path(keep_log).write_text(log.read())
            log.close()
    arrived = np.array([p[0] for p in poses])
    msgs = [p[1] for p in poses]
    rate = (len(msgs) - 1) / (arrived[-1] - arrived[0]) if len(msgs) > 1 else 0.0
    ages = np.array([m["age_ms"] for m in msgs if "age_ms" in m])
    tracked = [m for m in msgs if not m["lost"]]
    errs = np.array([np.linalg.norm(np.array([m["markers"][k] for k in MARKERS])
                                    - truth.groundtruth_at(m["t"]), axis=1) for m in tracked])  # fmt: skip
    seqs = [m["seq"] for m in msgs]
    ts = [m["t"] for m in msgs]
    work = status.get("work", {})
    return {
        "loops": loops, "seconds": seconds, "budget_ms": work.get("budget_ms", budget_ms),
        "anytime": anytime, "render_priority": render_priority,
        "nice": status.get("nice"), "poses": len(msgs),
        "first_tracked_s": round(first - first_any, 1) if first is not None else None,
        "poses_per_s": round(rate, 2),
        "tracked_per_s": round(rate * len(tracked) / max(len(msgs), 1), 2),
        "age_p50_ms": round(float(np.percentile(ages, 50)), 1) if len(ages) else None,
        "age_p99_ms": round(float(np.percentile(ages, 99)), 1) if len(ages) else None,
        "lost_pct": round(100.0 * (1 - len(tracked) / max(len(msgs), 1)), 1),
        "mean_m": round(float(errs.mean()), 4) if len(errs) else None,
        "lt10_pct": round(100.0 * float(np.mean(errs < 0.10)), 1) if len(errs) else None,
        "ge20_pct": round(100.0 * float(np.mean(errs >= 0.20)), 1) if len(errs) else None,
        "t_increasing": bool(all(b > a for a, b in zip(ts[:-1], ts[1:], strict=False))),
        "seq_increasing": bool(all(b > a for a, b in zip(seqs[:-1], seqs[1:], strict=False))),
        "lost_with_positions": sum(1 for m in msgs if m["lost"] and "markers" in m),
        "work": {k: work.get(k) for k in ("particles", "layers", "points", "level", "levels", "frame_ms",
                                          "reason", "reduced", "low_score")},  # fmt: skip
        "fps_status": status.get("fps"),
        "camera_fps": {k: v.get("fps") for k, v in status.get("cameras", {}).items()},
        "load_end": os.getloadavg()[0],
        "status": status,  # the whole STATUS at the end (where the time went), in --json only
    }


def levels(seconds: float, which: str = "all", stride: int = 1, recording: Path | None = None,
           config: Path | None = None) -> list[dict]:
    """Track one simulated recording (or ``recording``, a recording directory with its
    groundtruth.csv) at each level of the budget's ladder (offline), every ``stride``-th group;
    per level: its work, the tracker's time per frame and the marker error (``mdcad eval``'s
    table); ``config``: an mdcad config file (its tracker, fusion and grouping sections)."""
    from mdcad.config import default_config, load_config
    from mdcad.evaluation import evaluate
    from mdcad.formats.v1 import read_groundtruth
    from mdcad.sensors.recorded import open_offline
    from mdcad.sim.rig import simulate
    from mdcad.tracker.anytime import AnytimeTracker
    from mdcad.tracker.budget import Work, ladder
    from mdcad.tracker.offline import StageTimes, iter_poses

    cfg = load_config(config) if config is not None else default_config()
    c = cfg.tracker
    steps = ladder(Work(c.particles, c.layers, c.max_points), cfg.pipeline.min_particles)
    chosen = range(len(steps)) if which == "all" else [int(x) for x in which.split(",")]
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        rec_dir = Path(recording) if recording is not None else Path(tmp) / "rec"
        if recording is None:
            simulate(rec_dir, cameras=2, motion=MOTION, seconds=seconds, seed=SEED)
        gt = read_groundtruth(rec_dir / "groundtruth.csv")
        for i in chosen:
            rec = open_offline(rec_dir, None)
            tracker = AnytimeTracker(c, rec.cameras, subject=rec.subject)
            tracker.set_work(steps[i])
            times = StageTimes()
            poses = [p.to_message() for _, p in iter_poses(rec, tracker, cfg.fusion, cfg.grouping, times,
                                                           stride=stride)]  # fmt: skip
            avg = evaluate(gt, poses).table()["markers"]["Avg"]
            out.append({"level": i, "stride": stride, **steps[i].as_dict(), "track_ms": times.per_frame_ms()["track"],
                        "mean_m": avg["mean"], "lt10_pct": avg["lt_0.10"], "ge20_pct": avg["ge_0.20"],
                        "frames": times.frames, "initialisations": tracker.initialisations})  # fmt: skip
            print(json.dumps(out[-1]), flush=True)
    return out


def storm(rec_dir: str, cameras: list[str] | None, particles: int, frames: int,
          which: str = "plain,amortised") -> list[dict]:
    """The plain tracker against the amortised one on one recording (see the module docstring)."""
    import dataclasses

    from mdcad.config import default_config
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.anytime import AnytimeTracker
    from mdcad.tracker.offline import iter_poses
    from mdcad.tracker.tracker import Tracker

    cfg = default_config()
    tcfg = cfg.tracker if not particles else dataclasses.replace(cfg.tracker, particles=particles)
    out = []
    kinds = {"plain": Tracker, "amortised": AnytimeTracker}
    for kind in [kinds[k] for k in which.split(",")]:
        rec = open_offline(rec_dir, cameras)
        tracker = kind(tcfg, rec.cameras, subject=rec.subject)
        times, lost, searched = [], [], []
        t0, inits = time.perf_counter(), 0
        for _, pose in iter_poses(rec, tracker, cfg.fusion, cfg.grouping, max_frames=frames):
            t1 = time.perf_counter()
            times.append(t1 - t0)  # the frame's whole step (estimate and finish)
            lost.append(bool(pose.lost))
            searched.append(tracker.initialisations != inits)
            t0, inits = t1, tracker.initialisations
        times_a, lost_a = np.array(times), np.array(lost)
        tracked = times_a[~np.array(searched)]  # a tracked frame: no search from the frame alone
        r = {"tracker": kind.__name__, "frames": len(times), "lost": int(lost_a.sum()),
             "initialisations": tracker.initialisations,
             "ms_per_frame": round(1e3 * float(times_a.mean()), 1) if len(times) else None,
             "ms_per_tracked_frame": round(1e3 * float(np.median(tracked)), 1) if len(tracked) else None,
             "ms_per_lost_frame": round(1e3 * float(times_a[lost_a].mean()), 1) if lost_a.any() else None}
        if r["ms_per_lost_frame"] and r["ms_per_tracked_frame"]:
            r["lost_over_tracked"] = round(r["ms_per_lost_frame"] / r["ms_per_tracked_frame"], 2)
        print(json.dumps(r), flush=True)
        out.append(r)
    return out


HEADER = ("| busy loops | budget ms | poses/s | age p50 / p99 ms | lost % | mean m | < 0.10 m | >= 0.20 m "
          "| work at the end (particles, layers, points; level) |\n| --- | --- | --- | --- | --- | --- | --- "
          "| --- | --- |")  # fmt: skip


def row(r: dict) -> str:
    w = r["work"]
    work = "-"
    if w.get("particles"):
        work = f"{w['particles']}, {w['layers']}, {w['points']}; {w['level']}/{w['levels']}"
    budget = r["budget_ms"] if r["anytime"] else "off"
    return (f"| {r['loops']} | {budget} | {r['poses_per_s']} | {r['age_p50_ms']} / {r['age_p99_ms']} | "
            f"{r['lost_pct']} | {r['mean_m']} | {r['lt10_pct']} % | {r['ge20_pct']} % | "
            f"{work} |")  # fmt: skip


def main(argv=None) -> int:
    from mdcad.sensors.simulated import PRIORITIES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="one run beside busy loops")
    r.add_argument("--loops", type=int, default=2)
    r.add_argument("--seconds", type=float, default=60.0)
    r.add_argument("--budget-ms", type=float, default=0.0)
    r.add_argument("--no-anytime", action="store_true", help="the tracker at its configured work")
    r.add_argument("--min-particles", type=int, default=0, help="pipeline.min_particles (0: the config)")
    r.add_argument("--json", type=Path)
    r.add_argument("--log", type=Path, help="keep the daemon's log (INFO level) in this file")
    r.add_argument("--render-priority", default="camera", choices=PRIORITIES,
                   help="simulation.render_priority of the simulated cameras' renderers")
    r.add_argument("--nice", default="", help="pipeline.nice of the daemon (an integer, or null: as started; "
                   "default: the config's, -5 where the system allows it)")
    t = sub.add_parser("table", help="accuracy as the budget shrinks")
    t.add_argument("--loops", type=int, default=2)
    t.add_argument("--seconds", type=float, default=40.0)
    t.add_argument("--budgets", default="33,20,12,6")
    t.add_argument("--json", type=Path)
    lv = sub.add_parser("levels", help="offline accuracy and time per frame at each work level")
    lv.add_argument("--seconds", type=float, default=10.0)
    lv.add_argument("--levels", default="all", help="comma-separated level numbers (default all)")
    lv.add_argument("--json", type=Path)
    lv.add_argument("--config", type=Path, help="an mdcad config file (e.g. a tracker key changed)")
    lv.add_argument("--stride", type=int, default=1, help="track every this many-th group (frames skipped)")
    lv.add_argument("--recording", type=Path, help="a recording directory with groundtruth.csv (default: "
                    "a procedural walk of --seconds)")
    st = sub.add_parser("storm", help="re-initialisations of the plain and the amortised tracker")
    st.add_argument("recording")
    st.add_argument("--cameras", help="comma-separated camera names (default all)")
    st.add_argument("--particles", type=int, default=0, help="particles (default: the config's)")
    st.add_argument("--frames", type=int, default=None, help="at most this many frames")
    st.add_argument("--trackers", default="plain,amortised", help="plain, amortised or both (default)")
    b = sub.add_parser("beside", help="run a command beside busy loops")
    b.add_argument("--loops", type=int, default=2)
    b.add_argument("--seconds", type=float, default=900.0, help="the loops end after this long at the latest")
    b.add_argument("command", nargs=argparse.REMAINDER)
    a = ap.parse_args(argv)
    if a.cmd == "beside":
        cmd = a.command[1:] if a.command[:1] == ["--"] else a.command
        if not cmd:
            ap.error("beside: no command given")
        with busy_loops(a.loops, a.seconds):
            return subprocess.call(cmd)
    if a.cmd == "storm":
        storm(a.recording, a.cameras.split(",") if a.cameras else None, a.particles, a.frames, a.trackers)
        print(f"# load average at the end {os.getloadavg()[0]:.2f}")
        return 0
    if a.cmd == "levels":
        res = levels(a.seconds, a.levels, a.stride, a.recording, a.config)
        top = res[0]["track_ms"] if res and res[0]["level"] == 0 else None
        print(f"# host: {socket.gethostname()}, {os.cpu_count()} cores, load average at the end "
              f"{os.getloadavg()[0]:.2f}")  # fmt: skip
        print("| level | particles | layers | points | ms a frame (tracker) | of the ceiling's | mean m | "
              "< 0.10 m | >= 0.20 m |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |")  # fmt: skip
        for r in res:
            share = f"{r['track_ms'] / top:.2f}" if top else "-"
            print(f"| {r['level']} | {r['particles']} | {r['layers']} | {r['points']} | "
                  f"{r['track_ms']:.1f} | {share} | {r['mean_m']} | {r['lt10_pct']} % | "
                  f"{r['ge20_pct']} % |")  # fmt: skip
        if a.json:
            a.json.write_text(json.dumps(res, indent=1) + "\n")
        return 0
    if a.cmd == "run":
        results = [measure(a.loops, a.seconds, a.budget_ms, not a.no_anytime, min_particles=a.min_particles,
                           keep_log=a.log, render_priority=a.render_priority, nice=a.nice)]
    else:
        results = [measure(a.loops, a.seconds, float(x)) for x in a.budgets.split(",")]
    print(f"# host: {socket.gethostname()}, {os.cpu_count()} cores, load average at the end "
          f"{results[-1]['load_end']:.2f}")  # fmt: skip
    print(HEADER)
    for res in results:
        print(row(res))
    for res in results:
        print(json.dumps({k: res[k] for k in ("first_tracked_s", "t_increasing", "seq_increasing",
                                                "lost_with_positions",
                                                "tracked_per_s", "fps_status", "camera_fps",
                                                "nice")}))  # fmt: skip
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
