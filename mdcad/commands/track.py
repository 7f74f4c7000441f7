"""``mdcad track REC --out poses.jsonl``: track a recording offline as fast as possible.

Writes one JSON object per fused frame: the ``POSE`` object of protocol v1.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

log = logging.getLogger("mdcad.track")


def add_arguments(p):
    p.add_argument("recording", help="v1 recording directory or ONI directory (rig.yaml + <cam>.oni)")
    p.add_argument("--out", required=True, metavar="poses.jsonl", help="where to write the poses")
    p.add_argument("--cameras", metavar="k0,k1", help="use only these cameras (comma-separated names)")
    p.add_argument("--particles", type=int, help="particles per partition (default from config: 2000)")
    p.add_argument("--seed", type=int, help="seed of the tracker's random generator")
    p.add_argument("--config", metavar="FILE", help="mdcad YAML config (tracker, fusion, grouping)")
    p.add_argument("--device", help="OpenCL device ('gpu', 'cpu', 'P:D', a name) or 'numpy'")
    p.add_argument("--no-subject", action="store_true",
                   help="ignore the recording's subject.yaml and estimate the body dimensions")
    p.add_argument("--max-frames", type=int, help="stop after this many fused frames")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    from mdcad.export import add_track_arguments

    add_track_arguments(p)  # --bvh FILE.bvh, --bvh-units, --preview FILE.mp4|.png


def run(args) -> int:
    from mdcad.config import load_config
    from mdcad.fusion.fusion import FusionConfig
    from mdcad.fusion.grouping import GroupingConfig
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.offline import StageTimes, iter_poses
    from mdcad.tracker.tracker import Tracker

    cfg = load_config(args.config) if args.config else None
    tcfg = (cfg.tracker if cfg and cfg.tracker else None) or TrackerConfig()
    overrides = {}
    if args.particles is not None:
        overrides["particles"] = args.particles
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.device is not None:
        overrides["device"] = args.device
    if overrides:
        tcfg = replace(tcfg, **overrides)
    fcfg = (cfg.fusion if cfg and cfg.fusion else None) or FusionConfig()
    gcfg = (cfg.grouping if cfg and cfg.grouping else None) or GroupingConfig()
    cams = [c.strip() for c in args.cameras.split(",") if c.strip()] if args.cameras else None
    rec = open_offline(args.recording, cams)
    subject = None if args.no_subject else rec.subject
    tracker = Tracker(tcfg, rec.cameras, subject=subject)

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    times = StageTimes()
    progress = sys.stderr.isatty() and not args.quiet
    total = max(len(rec) // max(len(rec.cameras), 1), 1)
    lost = 0
    from mdcad.export import TrackExports

    exports = TrackExports.from_args(args, tracker.dims, tracker.shape)  # checks the output paths now
    t_start = time.perf_counter()
    write_s = 0.0
    with out.open("w") as fh:
        for i, (cloud, pose) in enumerate(iter_poses(rec, tracker, fcfg, gcfg, times, args.max_frames), 1):
            tw = time.perf_counter()
            fh.write(json.dumps(pose.to_message(), separators=(",", ":")) + "\n")
            write_s += time.perf_counter() - tw
            lost += bool(pose.lost)
            if exports.active:
                exports.add(cloud, pose, tracker.dims, tracker.shape)
            if progress and (i % 5 == 0):
                el = time.perf_counter() - t_start
                sys.stderr.write(f"\rframe {i}/~{total}  {i / el:5.1f} fps  lost {lost}   ")
                sys.stderr.flush()
    elapsed = time.perf_counter() - t_start
    if progress:
        sys.stderr.write("\n")
    n = times.frames
    ms = times.per_frame_ms()
    lik_ms = 1000.0 * tracker.timing["likelihood"] / max(n, 1)
    device = getattr(tracker.lik, "device_name", getattr(tracker.lik, "name", "?"))
    print(f"frames {n}  time {elapsed:.1f} s  {n / max(elapsed, 1e-9):.1f} fps  lost {lost} "
          f"({100.0 * lost / max(n, 1):.1f}%)  initialisations {tracker.initialisations}  "
          f"limb re-detections {tracker.redetections}  heading switches {tracker.heading_switches}  "
          f"legs uncrossed {tracker.uncrossings}")
    print(f"per frame: read {ms['read']:.1f} ms, fusion {ms['fusion']:.1f} ms (its own thread), "
          f"likelihood {lik_ms:.1f} ms, rest of filter {ms['track'] - lik_ms:.1f} ms, "
          f"writing {1000 * write_s / max(n, 1):.2f} ms; likelihood device: {device}")
    body = tracker.body_report
    if body.get("source") == "estimated":
        dims = ", ".join(f"{k} {v:.3f}" for k, v in body.items() if isinstance(v, float))
        print(f"body dimensions estimated over {body.get('frames')} frames: {dims}")
    else:
        print(f"body dimensions from {body.get('source')}")
    for kind, frames in exports.close(tracker.dims).items():
        print(f"{kind}: {frames} frames written to {args.bvh if kind == 'bvh' else args.preview}")
    return 0
