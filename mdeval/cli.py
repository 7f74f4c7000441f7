"""``mdeval`` command line (``python -m mdeval ...`` or the ``mdeval`` console script).

Exit codes: 0 done, 1 a run failed, 2 bad input (one line on stderr naming the problem).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from mdeval.errors import EXIT_USAGE, EvalError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def _positive(kind):
    def parse(s):
        try:
            v = kind(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a positive {kind.__name__}, got {s!r}") from None
        if v <= 0:
            raise argparse.ArgumentTypeError(f"expected a positive {kind.__name__}, got {s!r}")
        return v

    return parse


IDEAL_HELP = (
    "diagnostic worlds without these effects (floor, calibration, distortion, furniture, passer, "
    "carried, clothing, noise: the depth's axial noise and quantisation; comma-separated); never for "
    "the reported figures"
)


def _ideal(text: str) -> tuple[str, ...]:
    from mdeval.world import check_ideal

    return check_ideal([x.strip() for x in text.split(",") if x.strip()])


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mdeval", description="independent evaluation world for mdcad")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    r = sub.add_parser("render", help="render one world to a recording (format v1)")
    r.add_argument("out", help="recording directory to write")
    r.add_argument(
        "--motion",
        required=True,
        metavar="CLIP[+CLIP...]",
        help="a clip name (file stem), or turning clips chained into a 360-degree circle",
    )
    r.add_argument("--seed", type=int, required=True, help="world seed (body, room, rig, noise)")
    r.add_argument("--body", default="drawn", choices=["drawn", "mocap-as-recorded"])
    r.add_argument("--seconds", type=_positive(float), default=12.0, help="length cap (default 12)")
    r.add_argument("--passers", default="", metavar="CLIP,...", help="clips a second person may walk")
    r.add_argument("--mocap", metavar="DIR", help="mocap folder (default ../shared/data/mocap)")
    r.add_argument("--ideal", default="", metavar="EFFECT,...", help=IDEAL_HELP)
    for name, helptext in (
        ("run", "build, track and score the cases of a part"),
        ("cases", "list the cases a run would build"),
    ):
        q = sub.add_parser(name, help=helptext)
        q.add_argument("--part", required=True, choices=["dev", "test"])
        q.add_argument(
            "--seeds", type=int, nargs="+", metavar="N", help="world seeds (default: one per motion)"
        )
        q.add_argument(
            "--tracker-seeds",
            type=int,
            nargs="+",
            metavar="N",
            help="tracker seeds (default: one per motion)",
        )
        q.add_argument("--only", metavar="TEXT", help="only the cases whose name contains TEXT")
        q.add_argument("--skip", metavar="TEXT", help="leave out the cases whose name contains TEXT")
        q.add_argument("--split", metavar="FILE", help="split file (default mdeval/split.yaml)")
        q.add_argument("--ideal", default="", metavar="EFFECT,...", help=IDEAL_HELP)
        if name == "run":
            q.add_argument("--out", required=True, metavar="DIR")
            q.add_argument(
                "--cameras",
                type=int,
                nargs="+",
                choices=[1, 2],
                default=[2],
                help="2 (k0, k1) and/or 1 (k0 alone); default 2",
            )
            q.add_argument(
                "--subject",
                nargs="+",
                choices=["given", "estimated"],
                default=["given"],
                help="given: subject.yaml with the true dimensions; estimated: --no-subject",
            )
            q.add_argument("--jobs", type=_positive(int), default=1, help="cases in parallel (default 1)")
            q.add_argument("--seconds", type=_positive(float), default=10.0, help="length cap (default 10 s)")
            q.add_argument(
                "--circle-seconds",
                type=_positive(float),
                help="length cap of the circles (default 20 s: a full turn)",
            )
            q.add_argument("--particles", type=_positive(int), help="particles (default: mdcad's, 2000)")
            q.add_argument("--track-config", metavar="FILE",
                           help="an mdcad config file for every mdcad track (--config), e.g. a mechanism off")
            q.add_argument(
                "--track-timeout",
                type=_positive(float),
                default=3600.0,
                help="seconds one mdcad track may run (default 3600)",
            )
            q.add_argument("--mocap", metavar="DIR", help="mocap folder (default ../shared/data/mocap)")
    m = sub.add_parser("summary", help="write summary.json / summary.md from the runs already in DIR")
    m.add_argument("--out", required=True, metavar="DIR")
    b = sub.add_parser("body", help="print the body a world seed draws")
    b.add_argument("--seed", type=int, required=True)
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return EXIT_USAGE
    try:
        return _dispatch(args, argv)
    except EvalError as exc:
        print(f"mdeval {args.command}: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        return 130


def _dispatch(args, argv) -> int:
    if args.command == "render":
        return _render(args)
    if args.command == "summary":
        return _summary(args, argv)
    if args.command == "body":
        import json

        from mdeval.world import make_body

        body, prop = make_body(args.seed, "drawn")
        print(
            json.dumps(
                {
                    "body": body.name,
                    "clothing": body.clothing,
                    "hair": body.hair,
                    "proportions": prop.as_dict(),
                },
                indent=1,
            )
        )
        return 0
    from mdeval.split import cases, load_split

    split = load_split(args.split)
    part = split.part(args.part)
    todo = cases(part, args.seeds, args.tracker_seeds, args.only, _ideal(args.ideal))
    if args.skip:
        todo = [c for c in todo if args.skip not in c.name]
        if not todo:
            raise EvalError(f"--skip {args.skip!r} leaves no case")
    if args.command == "cases":
        for c in todo:
            print(c.name)
        return 0
    return _run(args, argv, split, part, todo)


def _summary(args, argv) -> int:
    import json

    from mdeval.runner import mdcad_commit, summarise, world_clothing, write_summary

    out = Path(args.out)
    files = sorted((out / "runs").glob("*/result.json"))
    if not files:
        raise EvalError(f"{out}: no finished runs (runs/*/result.json)")
    results = []
    for f in files:
        r = json.loads(f.read_text())
        if r.get("seconds") is None:  # the length cap is in the run's name: <case>_<S>s__<config>
            r["seconds"] = float(f.parent.name.split("__")[0].rsplit("_", 1)[1].rstrip("s"))
        if "clothing" not in r:  # a run from before the clothing was recorded: its world's
            clothing = world_clothing(out / "worlds" / f"{r['case'].rsplit('_t', 1)[0]}_{r['seconds']:g}s")
            if clothing is not None:
                r["clothing"] = clothing
        results.append(r)
    cases = sorted({r["case"] for r in results})
    circ = [r["seconds"] for r in results if r["case"].startswith("circle_")]
    clip = [r["seconds"] for r in results if not r["case"].startswith("circle_")]
    meta = {"part": "?", "command": "mdeval " + " ".join(shlex.quote(a) for a in argv), "cases": len(cases),
            "seconds": max(clip, default=None), "circle_seconds": max(circ, default=None),
            "mdcad_commit": mdcad_commit(), "complete": True, "from_runs": len(results)}  # fmt: skip
    from mdeval.split import load_split

    split = load_split()
    seeds = {r["world_seed"] for r in results}
    names = [n for n in ("dev", "test") if seeds <= set(split.part(n).world_seeds)]
    meta["part"] = names[0] if names else "dev and test"
    meta["looked_at"] = list(split.looked_at)
    write_summary(out, summarise(results, meta))
    print(f"wrote {out / 'summary.md'} and summary.json from {len(results)} runs of {len(cases)} cases")
    return 0


def _render(args) -> int:
    import shutil

    from mdeval.world import WorldSpec, build_world, default_mocap_dir, find_clip, write_world

    mocap = Path(args.mocap) if args.mocap else default_mocap_dir()
    motion = tuple(m for m in args.motion.split("+") if m)
    passers = tuple(m for m in args.passers.split(",") if m)
    for m in motion + passers:
        find_clip(m, mocap)
    out = Path(args.out)
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    t0 = time.monotonic()
    spec = WorldSpec(motion, args.seed, args.body, args.seconds, passers, _ideal(args.ideal))
    world = build_world(spec, mocap)
    write_world(world, tmp)
    (tmp / ".complete").write_text("")
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    print(
        f"wrote {out} ({len(world.motion.t)} samples, {world.info['body']}, {world.info['clothing']}, "
        f"furniture {','.join(world.info['furniture']) or 'none'}) in {time.monotonic() - t0:.1f} s"
    )
    return 0


def _run(args, argv, split, part, todo) -> int:
    from mdeval.runner import mdcad_commit, run_cases, summarise, write_summary

    out = Path(args.out)
    if args.track_config and not Path(args.track_config).is_file():
        raise EvalError(f"--track-config {args.track_config}: no such file", EXIT_USAGE)
    configs = [(c, s) for c in sorted(set(args.cameras), reverse=True) for s in dict.fromkeys(args.subject)]
    walkers = part.walk_clips()
    t0 = time.monotonic()
    meta = {
        "part": args.part,
        "command": "mdeval " + " ".join(shlex.quote(a) for a in argv),
        "cases": len(todo),
        "seconds": args.seconds,
        "circle_seconds": args.circle_seconds or 20.0,
        "mdcad_commit": mdcad_commit(),
        "track_config": args.track_config,
        "looked_at": list(split.looked_at),
    }

    def partial(results):
        write_summary(
            out, summarise(results, {**meta, "wall_s": round(time.monotonic() - t0, 1), "complete": False})
        )

    results = run_cases(
        todo,
        out,
        configs,
        args.seconds,
        args.jobs,
        lambda case: tuple(w for w in walkers if (w,) != case.motion),
        args.particles,
        args.track_timeout,
        args.mocap,
        log=lambda s: print(s, flush=True),
        circle_seconds=args.circle_seconds or 20.0,
        on_result=partial,
        track_config=args.track_config,
    )
    meta.update(wall_s=round(time.monotonic() - t0, 1), complete=True)
    s = summarise(results, meta)
    write_summary(out, s)
    print(f"wrote {out / 'summary.md'} and summary.json in {meta['wall_s']} s")
    return 1 if any("error" in r for r in results) else 0
