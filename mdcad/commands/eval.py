"""``mdcad eval REC poses.jsonl [--json FILE] [--samples FILE.csv] [--plot FILE.png]
[--truth-at pose|sample]``: Table I."""

from __future__ import annotations

import json
from pathlib import Path

from mdcad.errors import RecordingError


def add_arguments(p):
    p.add_argument("recording", help="recording with groundtruth.csv (v1 or ONI directory)")
    p.add_argument("poses", help="poses.jsonl written by 'mdcad track'")
    p.add_argument("--json", metavar="FILE", help="also write the table as JSON")
    p.add_argument("--samples", metavar="FILE.csv",
                   help="also write each ground-truth sample's marker errors (m; empty = lost)")
    p.add_argument("--plot", metavar="FILE.png", help="plot the error over time per marker (Fig. 12)")
    from mdcad.commands.args import number

    p.add_argument("--max-dt", type=number(0, low_open=True), default=0.020,
                   help="pose-to-ground-truth time tolerance (s, > 0)")  # fmt: skip
    p.add_argument("--truth-at", choices=("pose", "sample"), default="pose",
                   help="compare a pose with the markers interpolated at its own time (default) or with "
                        "the nearest ground-truth sample's markers (the earlier rule)")


def run(args) -> int:
    from mdcad.evaluation import evaluate, format_table, load_poses, plot_errors
    from mdcad.formats.v1 import read_groundtruth
    from mdcad.log import say
    from mdcad.outputs import OutputFile, write_text

    for target in (args.json, args.samples, args.plot):  # a bad output path is refused before any work
        if target:
            OutputFile(target)
    rec_path = Path(args.recording)
    gt_file = rec_path / "groundtruth.csv"
    if not gt_file.is_file():
        raise RecordingError(str(rec_path), "no groundtruth.csv: nothing to evaluate against")
    gt = read_groundtruth(gt_file)
    poses = load_poses(args.poses)
    ev = evaluate(gt, poses, max_dt=args.max_dt, truth_at=args.truth_at)
    table = ev.table()
    say(format_table(table))
    if args.json:
        write_text(args.json, json.dumps(table, indent=2) + "\n")
    if args.samples:
        write_text(args.samples, ev.samples_csv())
    if args.plot:
        plot_errors(ev, args.plot, title=f"{rec_path.name}: marker error")
    return 0
