"""``mdcad track REC --out poses.jsonl``: track a recording offline as fast as possible.

Writes one JSON object per fused frame: the ``POSE`` object of protocol v1. The outputs (poses,
``--bvh``, ``--preview``) are written under temporary names and renamed when complete: a failed
run leaves existing files as they were; Ctrl-C stops the tracking and writes the outputs of the
frames done (exit status 130, and a line that says so).
"""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger("mdcad.track")

#: Exit status after Ctrl-C (128 + SIGINT), the outputs of the frames done written.
EXIT_INTERRUPTED = 130


def add_arguments(p):
    from mdcad.commands.args import integer, names

    p.add_argument("recording", help="v1 recording directory or ONI directory (rig.yaml + <cam>.oni)")
    p.add_argument("--out", required=True, metavar="poses.jsonl", help="where to write the poses")
    p.add_argument("--cameras", type=names, metavar="k0,k1",
                   help="use only these cameras (comma-separated names)")  # fmt: skip
    p.add_argument("--particles", type=integer(10),
                   help="particles per partition, >= 10 (default from config: 2000)")  # fmt: skip
    p.add_argument("--seed", type=integer(0), help="seed of the tracker's random generator (>= 0)")
    p.add_argument("--config", metavar="FILE", help="mdcad YAML config (tracker, fusion, grouping)")
    p.add_argument("--device", help="OpenCL device ('gpu', 'cpu', 'P:D', a name) or 'numpy'")
    p.add_argument("--no-subject", action="store_true",
                   help="ignore the recording's subject.yaml and estimate the body dimensions")
    p.add_argument("--max-frames", type=integer(1), metavar="N", help="stop after N (>= 1) fused frames")
    from mdcad.export import add_track_arguments

    add_track_arguments(p)  # --bvh FILE.bvh, --bvh-units, --preview FILE.mp4|.png


def run(args) -> int:
    from mdcad.config import load_config
    from mdcad.export import TrackExports
    from mdcad.log import ProgressLine, say
    from mdcad.outputs import OutputFile
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.anytime import AnytimeTracker
    from mdcad.tracker.offline import offline_configs, track_to_file

    cfg = load_config(args.config) if args.config else None
    tcfg, fcfg, gcfg = offline_configs(cfg, args.particles, args.seed, args.device)
    rec = open_offline(args.recording, args.cameras)
    subject = None if args.no_subject else rec.subject
    # the full configured work on every frame (nothing sets a budget); re-initialisations of a
    # track that cannot be recovered amortised (mdcad/tracker/anytime.py)
    tracker = AnytimeTracker(tcfg, rec.cameras, subject=subject)

    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    out = OutputFile(args.out)
    progress = ProgressLine()
    total = max(len(rec) // max(len(rec.cameras), 1), 1)
    exports = TrackExports.from_args(args, tracker.dims, tracker.shape)  # checks the output paths now

    def show(i: int, elapsed: float, lost: int) -> None:
        progress.update(f"frame {i}/~{total}  {i / elapsed:5.1f} fps  lost {lost}   ")

    try:
        result = track_to_file(rec, tracker, out, exports, fcfg, gcfg, args.max_frames, show)
    finally:
        progress.end()
    times, n, lost, elapsed = result.times, result.times.frames, result.lost, result.elapsed_s
    written_n, write_s, interrupted = result.written, result.write_s, result.interrupted
    if interrupted and written_n == 0:
        log.warning("interrupted before the first frame: nothing written")
        return EXIT_INTERRUPTED
    ms = times.per_frame_ms()
    lik_ms = 1000.0 * tracker.timing["likelihood"] / max(n, 1)
    device = getattr(tracker.lik, "device_name", getattr(tracker.lik, "name", "?"))
    unsure = f", {result.low_score} of them too unsure" if result.low_score else ""
    say(f"frames {n}  time {elapsed:.1f} s  {n / max(elapsed, 1e-9):.1f} fps  lost {lost} "
        f"({100.0 * lost / max(n, 1):.1f}%{unsure})  initialisations {tracker.initialisations}  "
        f"limb re-detections {tracker.redetections}  heading switches {tracker.heading_switches}  "
        f"legs uncrossed {tracker.uncrossings}")  # fmt: skip
    say(f"per frame: read {ms['read']:.1f} ms, fusion {ms['fusion']:.1f} ms (its own thread), "
        f"likelihood {lik_ms:.1f} ms, rest of filter {ms['track'] - lik_ms:.1f} ms, "
        f"writing {1000 * write_s / max(n, 1):.2f} ms; likelihood device: {device}")  # fmt: skip
    body = tracker.body_report
    if body.get("source") == "estimated":
        dims = ", ".join(f"{k} {v:.3f}" for k, v in body.items() if isinstance(v, float))
        say(f"body dimensions estimated over {body.get('frames')} frames: {dims}")
    else:
        say(f"body dimensions from {body.get('source')}")
    written = exports.close(tracker.dims)
    say(f"poses: {written_n} frames written to {args.out}")
    for kind, count in written.items():
        say(f"{kind}: {count} frames written to {args.bvh if kind == 'bvh' else args.preview}")
    if interrupted:
        kinds = ["poses", *("BVH" if k == "bvh" else k for k in written)]
        what = kinds[0] if len(kinds) == 1 else ", ".join(kinds[:-1]) + " and " + kinds[-1]
        log.warning("interrupted after %d frames: the %s of those frames are written", written_n, what)
        return EXIT_INTERRUPTED
    return 0
