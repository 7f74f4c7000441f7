#!/usr/bin/env python3
"""Sensor nodes against local cameras, on loopback: bytes per second per camera, added latency
(p50 / p99) and accuracy of the same recording tracked by ``mdcad run`` with local recording
cameras and by ``mdcad run`` fed by one ``mdcad node`` process per camera (docs/distributed.md).

    tools/distributed_bench.py --cameras 2,4 --seconds 20 [--mode default,fixed] [--repeat 3]
                               [--payload cloud,depth] [--json FILE]

Per camera count N: a simulated recording of N cameras (``mdcad simulate``, seed 1) is played in
real time (1) by one ``mdcad run`` with N ``recording`` cameras and (2) by N ``mdcad node``
processes (one camera each, the same recording, its t = 0 at one agreed wall-clock time) and one
``mdcad run`` with N ``zenoh`` cameras, all over ``tcp/127.0.0.1``; ``--repeat`` times each,
local and nodes in turn. Each run's first pass through the recording is collected from the UDP
pose stream; latency is the p50 / p99 of the poses' ``age_ms`` (capture host time -> datagram
sent, as STATUS ``latency_ms``; for a node's camera the capture is stamped on the node) over the
pass; accuracy is ``mdcad eval``'s mean marker error over the tracked poses.

Modes (``--mode``): ``default`` runs the daemon as configured out of the box, which adapts its
work per frame to the time it has (``pipeline.anytime``) and skips groups that arrive while the
tracker is busy, so two runs of one recording are not the same computation even both local: the
local runs' spread is reported beside the nodes' difference. ``fixed`` gives both runs a fixed
amount of work per frame (anytime off, ``--particles`` per partition) and skips no group
(fusion does not wait for the tracker, the queues are long enough for the whole pass, and the
grouping window is wide enough, ``--tolerance``, that the cameras' phases decide each group rather
than the jitter of their arrival), so that what differs is the transport's.
Traffic goes to loopback addresses only.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mdcad.distributed.session import free_tcp_port  # noqa: E402
from mdcad.errors import MdcadError  # noqa: E402
from mdcad.server.client import PoseClient, free_udp_port, query_status  # noqa: E402

ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def mdcad(*args, log=None, **kw):
    return subprocess.Popen([sys.executable, "-m", "mdcad", *args], stdout=log or subprocess.DEVNULL,
                            stderr=subprocess.STDOUT, env=ENV, cwd=ROOT, **kw)  # fmt: skip


def stop(p, timeout=20):
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
    return p.returncode


def wait_status(port, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            return query_status("127.0.0.1", port, 1.0)
        except (MdcadError, OSError):
            time.sleep(0.3)
    raise SystemExit(f"no daemon answered on udp 127.0.0.1:{port} within {timeout} s")


def collect(port, t_end, wall_limit):
    """Poses of the first pass (until t reaches t_end or goes back), and the STATUS then."""
    poses = []
    with PoseClient("127.0.0.1", port, timeout=2.0) as c:
        c.subscribe()
        end = time.monotonic() + wall_limit
        try:
            for p in c.poses(idle_timeout=60):
                if poses and p["t"] < poses[-1]["t"] - 1.0:
                    break  # the recording started over
                poses.append(p)
                if p["t"] >= t_end or time.monotonic() > end:
                    break
        except MdcadError as exc:
            print(f"  pose stream ended: {exc}", file=sys.stderr)
    for _ in range(5):  # a daemon on a loaded machine may take seconds to answer
        try:
            return poses, query_status("127.0.0.1", port, 5.0)
        except MdcadError:
            continue
    return poses, {}


def evaluate(rec, poses, out):
    f = out.with_suffix(".jsonl")
    f.write_text("".join(json.dumps(p) + "\n" for p in poses))
    j = out.with_suffix(".eval.json")
    r = subprocess.run([sys.executable, "-m", "mdcad", "eval", str(rec), str(f), "--json", str(j)], env=ENV,
                       cwd=ROOT, capture_output=True, text=True, timeout=600)  # fmt: skip
    if r.returncode != 0:
        raise SystemExit(f"mdcad eval failed: {r.stderr.strip()[-400:]}")
    return json.loads(j.read_text())


def mean_error(ev):
    """Mean marker error over the tracked samples (m), ``mdcad eval``'s Avg row (None: none tracked)."""
    m = ev["markers"]["Avg"]["mean"]
    return None if m is None else float(m)


def rec_span(rec):
    import csv

    with open(rec / "groundtruth.csv") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    ts = [float(r[0]) for r in rows if re.match(r"^-?[0-9.]+$", r[0])]
    return min(ts), max(ts)


# Sections both daemons of a run get, per mode. ``stall_s``: a fusion node's camera waiting for
# its node's first frame (played from ``start_at``, 12 s after the fusion node answers) is not
# reopened meanwhile (after 3 x stall_s), which missed the first frames; the local run gets the same.
def daemon_sections(mode, particles=500, tolerance=0.025, speed=1.0):
    """The config lines (YAML) the local run and the fusion node share in ``mode``; ``speed``:
    the recording's playback speed (fixed mode), the grouping's times scaled to it."""
    if mode == "default":
        return ["pipeline: {stall_s: 5.0}"]
    if mode != "fixed":
        raise ValueError(f"mode must be default or fixed, got {mode!r}")
    return [
        # no anytime: the same work every frame; fusion does not wait for the tracker (no group
        # skipped while it is busy) and the queues hold the whole pass (none dropped)
        "pipeline: {stall_s: 5.0, anytime: false, just_in_time: false, track_queue: 100000,"
        " publish_queue: 100000}",
        # a window wide enough that each group is the cameras' frames of one period, whatever the
        # jitter of their arrival, and a deadline long enough that a frame delayed by the load
        # still joins its group; finished groups wait for fusion, none dropped
        f"grouping: {{rate_hz: {30.0 * speed:g}, tolerance: {tolerance / speed:g}, "
        f"deadline: {max(0.4, 2 * tolerance / speed):g}, dead_after: {max(0.5, 4 * tolerance / speed):g}, "
        "max_ready: 100000, max_pending: 64}",
        f"tracker: {{particles: {int(particles)}}}",
    ]


def run_local(rec, cams, work, seconds, sections=(), tag="local", speed=1.0):
    port = free_udp_port()
    cfg = work / f"{tag}.yaml"
    lines = [f"rig: {rec / 'rig.yaml'}", f"subject: {rec / 'subject.yaml'}", *sections, "cameras:"]
    lines += [f"  - {{name: {c}, source: recording, path: {rec}, options: {{speed: {speed:g}}}}}"
              for c in cams]  # fmt: skip
    cfg.write_text("\n".join(lines) + "\n")
    log = open(work / f"{tag}.log", "w")
    p = mdcad("run", "--config", str(cfg), "--port", str(port), log=log)
    try:
        wait_status(port, 180)
        t0, t1 = rec_span(rec)
        poses, st = collect(port, t1 - 0.2, seconds / speed + 120)
    finally:
        stop(p)
        log.close()
    return poses, st


def start_node(stem, rec, cam, payload, start_at, ep, procs, logs, speed=1.0):
    """Start ``mdcad node`` for camera ``cam`` of ``rec`` (config ``stem``.yaml, log ``stem``.log),
    connected to ``ep``; appends its process and log to ``procs`` and ``logs``."""
    nf = stem.with_suffix(".yaml")
    nf.write_text(f"node: {{name: node-{cam}, cameras: [{cam}], payload: {payload}, start_at: {start_at}}}\n"
                  f"rig: {rec / 'rig.yaml'}\ncameras: [{{name: {cam}, source: recording, path: {rec}, "
                  f"options: {{speed: {speed:g}}}}}]\n"
                  f"transport: {{connect: [{ep}]}}\n")  # fmt: skip
    logs.append(open(stem.with_suffix(".log"), "w"))
    procs.append(mdcad("node", "--config", str(nf), log=logs[-1]))


def run_nodes(rec, cams, work, seconds, payload, sections=(), tag=None, speed=1.0):
    tag = tag or f"fusion-{payload}"
    zport, port = free_tcp_port(), free_udp_port()
    ep = f"tcp/127.0.0.1:{zport}"
    cfg = work / f"{tag}.yaml"
    lines = [f"rig: {rec / 'rig.yaml'}", f"subject: {rec / 'subject.yaml'}", *sections, "cameras:"]
    lines += [f"  - {{name: {c}, source: zenoh, options: {{node: node-{c}}}}}" for c in cams]
    lines += [f"transport: {{listen: [{ep}]}}"]
    cfg.write_text("\n".join(lines) + "\n")
    logs = [open(work / f"{tag}.log", "w")]
    procs = [mdcad("run", "--config", str(cfg), "--port", str(port), log=logs[0])]
    try:
        wait_status(port, 180)
        start_at = time.time() + 12.0  # the nodes play t = 0 then (a loaded machine starts them slowly)
        for c in cams:
            start_node(work / f"{tag}-node-{c}", rec, c, payload, start_at, ep, procs, logs, speed)
        t0, t1 = rec_span(rec)
        poses, st = collect(port, t1 - 0.2, seconds / speed + 120)
    finally:
        codes = [stop(p) for p in reversed(procs)]
        for f in logs:
            f.close()
    rates = {}
    for c in cams:
        text = (work / f"{tag}-node-{c}.log").read_text()
        m = re.search(rf"camera {c}: (\d+) messages, (\d+) bytes, (\d+) bytes/s, ([0-9.]+) messages/s", text)
        if m:
            rates[c] = {"messages": int(m.group(1)), "bytes": int(m.group(2)), "bytes_per_s": int(m.group(3)),
                        "messages_per_s": float(m.group(4))}  # fmt: skip
    return poses, st, rates, codes


def pose_latency(poses):
    """p50 / p99 (ms) of the poses' ``age_ms`` (capture host time -> datagram sent), all poses of
    the pass; ``n`` poses counted. Empty when none carries it."""
    import numpy as np

    ages = [float(p["age_ms"]) for p in poses if isinstance(p.get("age_ms"), (int, float))]
    if not ages:
        return {}
    return {"p50": round(float(np.percentile(ages, 50)), 2), "p99": round(float(np.percentile(ages, 99)), 2),
            "n": len(ages)}  # fmt: skip


def compare_poses(a, b, same_m=0.001):
    """Two runs' pose streams of one recording, matched by ``t`` (the group's capture time, to
    the microsecond): groups both published, tracked in both, tracked in both with every joint
    within ``same_m`` (the same computation), and the mean / largest joint difference (m)."""
    import numpy as np

    ta = {round(float(p["t"]), 6): p for p in a if p.get("class", "POSE") == "POSE"}
    tb = {round(float(p["t"]), 6): p for p in b if p.get("class", "POSE") == "POSE"}
    common = sorted(set(ta) & set(tb))
    diffs = []
    for t in common:
        ja, jb = ta[t].get("joints"), tb[t].get("joints")
        if ta[t].get("lost") or tb[t].get("lost") or not ja or not jb:
            continue
        names = sorted(set(ja) & set(jb))
        pa, pb = np.array([ja[k] for k in names], float), np.array([jb[k] for k in names], float)
        d = np.linalg.norm(pa - pb, axis=1)
        diffs.append(float(d.max()))
    out = {"groups_a": len(ta), "groups_b": len(tb), "common": len(common), "both_tracked": len(diffs),
           "same": int(sum(d <= same_m for d in diffs))}  # fmt: skip
    if diffs:
        out["joint_diff_mean_m"] = round(float(np.mean(diffs)), 4)
        out["joint_diff_max_m"] = round(float(np.max(diffs)), 4)
    return out


def summarise(rec, poses, st, out):
    """One run's figures: accuracy (``mdcad eval``), latency from the poses, STATUS counters."""
    ev = evaluate(rec, poses, out)
    avg = ev["markers"]["Avg"]
    tracked = [p["t"] for p in poses if not p.get("lost")]
    return {"poses": len(poses), "mean_m": mean_error(ev), "lt_0.10": avg["lt_0.10"],
            "lost_pct": avg["lost_pct"], "latency_ms": pose_latency(poses),
            "status_latency_ms": st.get("latency_ms", {}), "fps": st.get("fps"), "drops": st.get("drops"),
            "work": st.get("work"), "first_tracked_t": tracked[0] if tracked else None}  # fmt: skip


def load_average():
    """``uptime``'s load averages (1, 5, 15 min), recorded beside every timing figure."""
    return [round(x, 2) for x in os.getloadavg()]


def median(xs):
    import numpy as np

    xs = [x for x in xs if x is not None]
    return round(float(np.median(xs)), 4) if xs else None


def aggregate(local_runs, node_runs, local_poses, node_poses):
    """Medians over the repeats, the added latency (median of the nodes' runs minus median of the
    local runs), the accuracy difference beside the local runs' own spread, and the pose streams
    compared: each local run against the first local run, each nodes run against the local run
    of its turn."""
    def lat(runs, q):
        return median([r["latency_ms"].get(q) for r in runs])

    lm = [r["mean_m"] for r in local_runs]
    dm = [r["mean_m"] for r in node_runs]
    out = {
        "runs": len(node_runs),
        "local_p50_ms": lat(local_runs, "p50"), "local_p99_ms": lat(local_runs, "p99"),
        "nodes_p50_ms": lat(node_runs, "p50"), "nodes_p99_ms": lat(node_runs, "p99"),
        "local_mean_m": lm, "nodes_mean_m": dm,
        "local_spread_m": None if None in lm or not lm else round(max(lm) - min(lm), 4),
        "nodes_spread_m": None if None in dm or not dm else round(max(dm) - min(dm), 4),
        "accuracy_delta_m": None if None in (median(dm), median(lm)) else round(median(dm) - median(lm), 4),
        "local_vs_local": [compare_poses(local_poses[0], p) for p in local_poses[1:]],
        "nodes_vs_local": [compare_poses(lp, dp) for lp, dp in zip(local_poses, node_poses, strict=False)],
    }  # fmt: skip
    for q in ("p50", "p99"):
        a, b = out[f"nodes_{q}_ms"], out[f"local_{q}_ms"]
        out[f"added_{q}_ms"] = None if None in (a, b) else round(a - b, 2)
    return out


def offline_check(rec, payloads, max_frames=None, floor_fit=True):
    """The same recording through the sensor-node data path and through local cameras, with no
    timing involved: every frame of every camera is encoded on a node's side (its per-camera
    fusion stage for ``cloud``), decoded as the fusion node does, fused and tracked with the same
    seed; against the local path's clouds and poses. Returns per payload the mean marker error of
    each path, the largest cloud difference, and the message size per camera (bytes per frame).
    ``floor_fit=False``: both sides without the fitted floor plane (``fusion.floor_fit``)."""
    import numpy as np

    from mdcad.distributed import wire as W
    from mdcad.distributed.remote import RemoteFrame
    from mdcad.evaluation import evaluate
    from mdcad.formats.v1 import read_groundtruth
    from mdcad.fusion.fusion import Fusion, FusionConfig
    from mdcad.fusion.grouping import offline_groups
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.tracker import Tracker

    gt = read_groundtruth(rec / "groundtruth.csv")
    out = {}
    for payload in ["local", *payloads]:
        r = open_offline(rec)
        names = [c.name for c in r.cameras]
        cams = {c.name: c for c in r.cameras}
        fcfg = FusionConfig(floor_fit=floor_fit)
        node_fusion = Fusion(r.cameras, fcfg)  # what each node runs (the whole rig's views)
        fusion = Fusion(r.cameras, fcfg)
        tracker = Tracker(TrackerConfig(), r.cameras, subject=r.subject)
        sizes = {c: [] for c in names}

        def through_nodes(frames, payload=payload, cams=cams, node_fusion=node_fusion, sizes=sizes):
            for f in frames:
                if payload == "local":
                    yield f
                    continue
                c = cams[f.camera]
                m = W.CameraMessage("node-" + c.name, c.name, f.seq, f.t, 0.0, 0.0, f.device_ts,
                                    c.width, c.height, (c.fx, c.fy, c.cx, c.cy),
                                    c.T_world_camera)  # fmt: skip
                if payload == "depth":
                    m.kind = W.KIND_DEPTH
                    m.depth_mm = np.clip(np.rint(f.depth_m * 1000.0), 0, 65535).astype(np.uint16)
                else:
                    res = node_fusion.camera_points(c.name, f.depth_m)
                    if res is None:
                        m.kind, m.note = W.KIND_SKIPPED, node_fusion._tables[c.name].last_skip
                    else:
                        m.points = res[0]
                data = W.encode(m)
                sizes[c.name].append(len(data))
                d = W.decode(data)
                depth = d.depth_mm.astype(np.float32) * np.float32(0.001) if d.kind == W.KIND_DEPTH else None
                yield RemoteFrame(f.camera, f.seq, f.t, f.t, f.device_ts,
                                  depth if depth is not None else np.zeros((0, 0), np.float32), None,
                                  d.points if d.kind == W.KIND_CLOUD else None,
                                  d.note if d.kind == W.KIND_SKIPPED else "")  # fmt: skip

        poses, clouds = [], []
        for i, g in enumerate(offline_groups(through_nodes(r.frames()), names)):
            if max_frames is not None and i >= max_frames:
                break
            cloud = fusion.fuse(g.frames, t=g.t, seq=g.seq, missing=g.missing)
            clouds.append(np.sort(cloud.points.view([("", cloud.points.dtype)] * 3), axis=0).view(np.float32))
            poses.append(tracker.step(cloud).to_message())
        ev = evaluate(gt, poses).table()
        out[payload] = {"groups": len(clouds), "mean_m": ev["markers"]["Avg"]["mean"],
                        "lt_0.10": ev["markers"]["Avg"]["lt_0.10"], "clouds": clouds,
                        "bytes_per_frame": {c: round(float(np.mean(v)), 1)
                                            for c, v in sizes.items() if v}}  # fmt: skip
    local = out.pop("local")
    res = {"local": {k: v for k, v in local.items() if k != "clouds"}}
    for payload, o in out.items():
        same = sum(a.shape == b.shape and np.array_equal(a, b)
                   for a, b in zip(local["clouds"], o["clouds"], strict=False))
        res[payload] = {k: v for k, v in o.items() if k != "clouds"}
        res[payload]["identical_clouds"] = f"{same}/{len(o['clouds'])}"
        res[payload]["accuracy_delta_m"] = (None if None in (o["mean_m"], local["mean_m"])
                                            else round(o["mean_m"] - local["mean_m"], 4))
    return res


def transit_check(rec, cams, work, seconds, payload):
    """N node processes publishing to an in-process fusion side (no tracker): per camera the
    transit time node send -> decoded on the fusion side (p50 / p99, ms), bytes/s and messages/s."""
    from mdcad.distributed.config import TransportConfig
    from mdcad.distributed.remote import RemoteSource, Transport
    from mdcad.formats.v1 import load_rig

    zport = free_tcp_port()
    ep = f"tcp/127.0.0.1:{zport}"
    tr = Transport(TransportConfig(listen=[ep]))
    rig = {c.name: c for c in load_rig(rec / "rig.yaml")}
    sources = [RemoteSource(c, rig[c], node=f"node-{c}", transport=tr) for c in cams]
    for src in sources:
        tr.attach(src.name, src.node_name, src.camera)
    procs, logs = [], []
    start_at = time.time() + 6.0
    try:
        for c in cams:
            start_node(work / f"transit-{c}-{payload}", rec, c, payload, start_at, ep, procs, logs)
        end = time.monotonic() + seconds + 30
        while time.monotonic() < end and time.time() < start_at + seconds:
            for src in sources:  # drain as the fusion node's capture threads do
                q = tr.cameras[src.name].queue
                while q:
                    q.popleft()
            time.sleep(0.005)
        st = tr.stats()
    finally:
        for p in procs:
            stop(p)
        for f in logs:
            f.close()
        tr.close()
    keys = ("messages", "bytes_per_s", "transit_p50_ms", "transit_p99_ms")
    return {c: {k: st[c][k] for k in keys} for c in cams}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cameras", default="2,4", help="camera counts to measure (default 2,4)")
    ap.add_argument("--seconds", type=float, default=20.0, help="recording length (default 20)")
    ap.add_argument("--payload", default="cloud", help="node payloads to measure: cloud, depth or both")
    ap.add_argument("--work", help="folder for the recordings, configs and logs (default: a temporary one)")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--transit", action="store_true", help="only the transport: node processes publishing to "
                    "a fusion side without a tracker (transit time, bytes/s per camera)")
    ap.add_argument("--offline", action="store_true", help="only the timing-free check of the data path "
                    "(the same recording tracked through nodes' messages and locally, deterministic)")
    ap.add_argument("--no-floor-fit", action="store_true", help="--offline: both sides without the fitted "
                    "floor plane (fusion.floor_fit: false), the cloud payload's one difference")
    ap.add_argument("--mode", default="default,fixed", help="live runs: default (the daemon as configured "
                    "out of the box, anytime), fixed (a fixed work per frame, no group skipped) or both")
    ap.add_argument("--repeat", type=int, default=3, help="live runs of each kind (default 3; medians)")
    ap.add_argument("--particles", type=int, default=500, help="fixed mode: particles per partition (500)")
    ap.add_argument("--tolerance", type=float, default=0.025, help="fixed mode: grouping window (s)")
    ap.add_argument("--speed", type=float, default=1.0, help="fixed mode: playback speed of the recording "
                    "(1: real time; less where the machine cannot track every frame at 30 Hz)")
    args = ap.parse_args(argv)
    if args.repeat < 1 or args.particles < 1 or not args.tolerance > 0 or not 0 < args.speed <= 4:
        ap.error("--repeat and --particles must be at least 1, --tolerance positive, --speed in (0, 4]")
    for m in args.mode.split(","):
        if m not in ("default", "fixed"):
            ap.error(f"--mode: unknown mode {m!r} (default, fixed)")
    payloads = args.payload.split(",")
    work = Path(args.work or tempfile.mkdtemp(prefix="mdcad-dist-"))
    work.mkdir(parents=True, exist_ok=True)
    results = []
    for n in [int(x) for x in args.cameras.split(",")]:
        rec = work / f"rec{n}"
        if not (rec / "rig.yaml").exists():
            print(f"simulating {n} cameras, {args.seconds:g} s -> {rec}", flush=True)
            subprocess.run([sys.executable, "-m", "mdcad", "simulate", str(rec), "--cameras", str(n),
                            "--seconds", str(args.seconds), "--seed", "1"], env=ENV, cwd=ROOT, check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=1800)  # fmt: skip
        cams = [f"k{i}" for i in range(n)]
        if args.transit:
            print(f"{n} cameras: transport only", flush=True)
            row = {"cameras": n, "transit": {p: transit_check(rec, cams, work, args.seconds, p)
                                             for p in args.payload.split(",")}}  # fmt: skip
            results.append(row)
            print(json.dumps(row, indent=1), flush=True)
            continue
        if args.offline:
            print(f"{n} cameras: offline check of the data path", flush=True)
            row = {"cameras": n, "offline": offline_check(rec, args.payload.split(","),
                                                          floor_fit=not args.no_floor_fit)}
            results.append(row)
            print(json.dumps(row, indent=1), flush=True)
            continue
        row = {"cameras": n}
        results.append(row)
        for mode in args.mode.split(","):
            speed = args.speed if mode == "fixed" else 1.0
            sections = daemon_sections(mode, args.particles, args.tolerance, speed)
            runs = {"local": [], **{p: [] for p in payloads}}
            poses = {"local": [], **{p: [] for p in payloads}}
            for i in range(args.repeat):
                for path in ["local", *payloads]:
                    tag = f"{mode}{n}-{path}-{i + 1}"
                    print(f"{n} cameras, {mode}, run {i + 1}/{args.repeat}: {path}", flush=True)
                    before = load_average()
                    if path == "local":
                        ps, st = run_local(rec, cams, work, args.seconds, sections, tag, speed)
                        r = summarise(rec, ps, st, work / tag)
                    else:
                        ps, st, rates, codes = run_nodes(rec, cams, work, args.seconds, path, sections, tag,
                                                         speed)
                        r = summarise(rec, ps, st, work / tag)
                        r.update({"bytes_per_s_per_camera": {c: v["bytes_per_s"] for c, v in rates.items()},
                                  "messages_per_s": {c: v["messages_per_s"] for c, v in rates.items()},
                                  "transport": st.get("transport"), "exit_codes": codes})  # fmt: skip
                    r["load_before"], r["load_after"] = before, load_average()
                    runs[path].append(r)
                    poses[path].append(ps)
                    keys = ("poses", "mean_m", "lost_pct", "latency_ms", "drops", "load_before", "load_after")
                    print(json.dumps({k: r[k] for k in keys}), flush=True)
            row[mode] = {"sections": sections, "speed": speed, "local": runs["local"]}
            for path in payloads:
                summary = aggregate(runs["local"], runs[path], poses["local"], poses[path])
                row[mode][path] = {"runs": runs[path], "summary": summary}
            if args.json:
                Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
        summaries = {m: {p: row[m][p]["summary"] for p in payloads} for m in args.mode.split(",")}
        print(json.dumps(summaries, indent=1), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    print(f"work folder: {work}")


if __name__ == "__main__":
    main()
