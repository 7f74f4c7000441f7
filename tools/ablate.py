#!/usr/bin/env python3
"""Each named mechanism of the tracker and the fusion switched off on its own, on an mdeval part:
the table of `docs/tracking.md`, "With and without, test part, at the defaults before the
confirmation by motion" (a run now measures the present defaults).

    python3 tools/ablate.py --out work/ablate                      # the test part, 2 cameras, given
    python3 tools/ablate.py --out work/ablate --only support feet  # some of them
    python3 tools/ablate.py --out work/ablate --table-only         # the table of the runs there

First the defaults (``OUT/defaults``, whose ``worlds/`` are rendered once and shared by every
other run), then for each mechanism ``OUT/<name>`` with ``--track-config OUT/<name>/off.yaml``
(the keys in ``MECHANISMS``), each an ``mdeval run`` with the same part, cameras, subject, clip
lengths and seeds. Run again, each ``mdeval run`` resumes: the cases it finished are not tracked
again (an interrupted run is completed, a complete one only summarised). The table
(``OUT/table.md``, also printed) has each run's pooled figures: mean, < 0.10 m, >= 0.20 m, lost,
the mean with lost samples as 0.20 m, and how many runs' means moved by more than 0.005 m
against the defaults. Exit codes: 0; 2 a bad argument; 1 a run that failed (its log named).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mdcad.outputs import write_text  # noqa: E402

#: name -> (what it is, the configuration that switches it off). Sections as in config/mdcad.yaml.
MECHANISMS: dict[str, tuple[str, dict]] = {
    "heading": ("heading race", {"tracker": {"proposals": {"heading": {"enabled": False}}}}),
    "feet": ("feet cue", {"tracker": {"proposals": {"feet": {"enabled": False}}}}),
    "backwards": ("walking backwards", {"tracker": {"proposals": {"backwards": {"enabled": False}}}}),
    "crossed_legs": ("crossed legs", {"tracker": {"proposals": {"crossed_legs": {"enabled": False}}}}),
    "redetect": ("limb re-detection", {"tracker": {"proposals": {"redetect": {"enabled": False}}}}),
    "unseen": ("unseen limbs to rest", {"tracker": {"proposals": {"unseen": {"enabled": False}}}}),
    "facing": ("facing cue", {"tracker": {"proposals": {"facing": {"enabled": False}}}}),
    "support": ("support prior", {"tracker": {"support": {"enabled": False}}}),
    "clutter": ("clutter term", {"tracker": {"clutter": {"enabled": False}}}),
    "publish_score": ("publish score", {"tracker": {"publish_score": 0.0}}),
    "new_person": ("a cluster taken afresh searched at once", {"tracker": {"new_person": False}}),
    "cloud_anchor": ("cloud anchor", {"tracker": {"cloud_anchor": 0.0}}),
    "still_release": ("still release", {"fusion": {"still_release": False}}),
    "confirm": ("confirmation by motion", {"fusion": {"confirm_moves": 0}}),
    "static_person_max": ("static person-shaped clusters", {"fusion": {"static_person_max": 1.0}}),
    "person_cut_view": ("cut-off people", {"fusion": {"person_cut_view": False}}),
    "hold": ("the person held", {"fusion": {"hold_s": 0.0}}),
    "search_motion": ("searched along their motion", {"fusion": {"search_motion": False}}),
    "follow_nearest": ("the follow's nearest cluster", {"fusion": {"follow_nearest": False}}),
    "floor_fit": ("floor fit", {"fusion": {"floor_fit": False}}),
    "cluster_above": ("clustering above the floor band", {"fusion": {"cluster_above": 0.0}}),
    "candidates": ("candidate clusters", {"fusion": {"candidates": 0}, "tracker": {"candidates": False}}),
    "view_follow": ("the rescue's follow", {"fusion": {"view_follow_s": 0.0}}),
    "static_map": ("static scene and clutter term",
                   {"fusion": {"static_map": False}, "tracker": {"clutter": {"enabled": False}}}),
}
COLUMNS = ("mean", "lt_0.10", "ge_0.20", "lost_pct", "mean_all")


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path, help="work directory (one folder per run)")
    ap.add_argument("--part", default="test", choices=("dev", "test"))
    ap.add_argument("--cameras", type=int, default=2, choices=(1, 2))
    ap.add_argument("--subject", default="given", choices=("given", "estimated"))
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--circle-seconds", type=float, default=10.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", nargs="+", metavar="NAME", help=f"of: {', '.join(MECHANISMS)}")
    ap.add_argument("--table-only", action="store_true", help="only the table of the runs under --out")
    a = ap.parse_args(argv)
    bad = [n for n in a.only or () if n not in MECHANISMS]
    if bad:
        ap.error(f"--only: unknown mechanism {bad[0]!r} (known: {', '.join(MECHANISMS)})")
    if a.jobs < 1 or a.seconds <= 0 or a.circle_seconds <= 0:
        ap.error("--jobs, --seconds and --circle-seconds must be positive")
    return a


def config_name(a) -> str:
    return f"c{a.cameras}_{a.subject}"


def run(a, name: str) -> None:
    """One ``mdeval run`` into ``OUT/name`` (the defaults, or a mechanism off)."""
    out = a.out / name
    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "mdeval", "run", "--part", a.part, "--seconds", str(a.seconds),
           "--circle-seconds", str(a.circle_seconds), "--cameras", str(a.cameras), "--subject", a.subject,
           "--jobs", str(a.jobs), "--out", str(out)]  # fmt: skip
    if name != "defaults":
        worlds = out / "worlds"
        if not worlds.exists():
            worlds.symlink_to((a.out / "defaults" / "worlds").resolve(), target_is_directory=True)
        write_text(out / "off.yaml", yaml.safe_dump(MECHANISMS[name][1], sort_keys=False))
        cmd += ["--track-config", str(out / "off.yaml")]
    log = out.with_suffix(".log")
    print(f"{name}: mdeval run ... --out {out}", flush=True)
    with open(log, "w") as f:
        rc = subprocess.run(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT).returncode
    if rc != 0 or not (out / "summary.json").is_file():
        raise SystemExit(f"ablate: the run of {name} failed (exit {rc}); see {log}")


def _summary(path: Path, config: str):
    d = json.loads(path.read_text())
    return d["overall"].get(config), {r["case"]: r["mean"] for r in d["runs"] if r["config"] == config}


def table(a, names) -> str:
    """The Markdown table of the runs under ``--out`` (those not there are left out)."""
    config = config_name(a)
    base = a.out / "defaults" / "summary.json"
    if not base.is_file():
        raise SystemExit(f"ablate: no defaults run under {a.out} ({base} missing)")
    o0, runs0 = _summary(base, config)
    head = "| mechanism off | runs | mean [m] | < 0.10 m [%] | >= 0.20 m [%] | lost [%] | mean, lost as 0.20 m [m] | runs moved > 0.005 m |"
    rows = [head, "| " + " | ".join(["---"] * 8) + " |"]

    def row(label, o, moved):
        vals = [f"{o[k]:.3f}" if k.startswith("mean") else f"{o[k]:.1f}" for k in COLUMNS]
        rows.append(f"| {label} | {o['runs']} | " + " | ".join(vals) + f" | {moved} |")

    row("none (the defaults)", o0, "")
    for n in names:
        p = a.out / n / "summary.json"
        if not p.is_file():
            continue
        o, runs = _summary(p, config)
        moved = sum(1 for c, m in runs.items() if c in runs0 and m is not None and runs0[c] is not None
                    and abs(m - runs0[c]) > 0.005)  # fmt: skip
        row(f"{MECHANISMS[n][0]} (`{_key(MECHANISMS[n][1])}`)", o, moved)
    return "\n".join(rows) + "\n"


def _key(doc: dict, prefix: str = "") -> str:
    """``fusion.hold_s: 0.0`` from ``{"fusion": {"hold_s": 0.0}}`` (several keys: joined by ", ")."""
    return ", ".join(_key(v, f"{prefix}{k}.") if isinstance(v, dict) else f"{prefix}{k}: {json.dumps(v)}"
                     for k, v in doc.items())


def main(argv=None) -> int:
    a = _args(argv)
    names = a.only or list(MECHANISMS)
    if not a.table_only:
        run(a, "defaults")
        for n in names:
            run(a, n)
    text = table(a, names)
    write_text(a.out / "table.md", text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
