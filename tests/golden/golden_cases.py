"""Golden pose streams: short seeded recordings and the pose streams the tracker makes of them.

Each :class:`Case` names a recording that the seeded simulator makes byte for byte the same
every time (``mdcad simulate ... --seed N``), so only the expected stream is committed
(``tests/golden/streams/NAME.jsonl``, a few kB): the depth recording is made again when needed.
:func:`replay` runs it through ``mdcad track``'s library path (offline recording, fusion,
the tracker with the default configuration and the case's tracker seed, the likelihood on
the configured OpenCL device) and returns the stream as the lines that are stored.

``tools/golden.py --regenerate`` rewrites the streams and ``summary.json`` (per stream the
mean marker error against the simulator's truth and the tracker's counters) and prints the
figures before and after.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
STREAMS = HERE / "streams"
SUMMARY = HERE / "summary.json"

#: The keys of each stored POSE object: the state and what the tracker says about the frame.
#: The markers and joints of the full object follow from ``dof`` and the body (they are
#: recomputed, not stored).
STORED_KEYS = ("seq", "t", "lost", "dof", "score", "points")
#: The tracker's counters that are stored with each stream's figures and compared too.
COUNTERS = ("initialisations", "redetections", "heading_switches", "uncrossings")


def _small_room():
    """The default rig's two opposed Kinect v1 cameras, 2.0 m from the room's centre instead of
    3.6 m: walking the circle, the person passes within about 1.1 m of a camera, whose view
    then loses the legs (and the other camera sees the far side alone)."""
    import numpy as np

    from mdcad.sim.rig import CAMERA_HEIGHT, camera_at

    return [camera_at(f"k{i}", np.deg2rad(225.0) + np.pi * i, 2.0, CAMERA_HEIGHT) for i in range(2)]


@dataclass(frozen=True)
class Case:
    """One golden stream: the simulated recording (``motion``, ``cameras``, ``seconds``,
    ``sim_seed``; ``rig`` builds the cameras instead of the default circle) and the tracker
    seed it is tracked with. ``data``: the motion needs ``../shared/data/mocap``."""

    name: str
    motion: str
    seconds: float
    sim_seed: int
    seed: int
    cameras: int = 2
    rig: Callable | None = field(default=None, compare=False)
    data: bool = False
    what: str = ""

    def simulate(self, out: Path) -> Path:
        from mdcad.sim import simulate

        cams = self.rig() if self.rig is not None else self.cameras
        return simulate(out, motion=self.motion, cameras=cams, seconds=self.seconds, seed=self.sim_seed)


CASES = {c.name: c for c in (
    Case("walk", "procedural-walk", 1.5, 11, 3, what="a walk on the circle, two opposed cameras"),
    Case("run", "run", 1.5, 202, 202, data=True, what="the motion-capture run clip, two opposed cameras"),
    Case("backwards", "procedural-walk-backwards", 2.0, 12, 4,
         what="the circle walked backwards, two opposed cameras"),
    Case("one-camera", "procedural-walk", 1.5, 13, 5, cameras=1, what="a walk seen by camera k0 alone"),
    Case("stand", "stand", 1.0, 15, 7,
         what="standing still, two opposed cameras (the feet tell the heading)"),
    Case("partial-view", "procedural-walk", 1.5, 14, 6, rig=_small_room,
         what="a walk on the circle between two cameras 2.0 m from the centre: near one, the legs "
              "leave its view"),
)}  # fmt: skip


def stored(msg: dict) -> dict:
    """The part of a POSE object that a golden stream keeps."""
    return {k: msg[k] for k in STORED_KEYS if k in msg}


#: Set in the process that replays a case (:func:`replay`): NumPy's dispatch is held there.
PINNED = "MDCAD_GOLDEN_PINNED"


def numpy_pin() -> dict:
    """The environment that holds NumPy's SIMD dispatch at the AVX2 level (x86-64-v3): NumPy's
    AVX-512 paths of ``sin``, ``cos``, ``exp`` and their kin round differently in the last bit,
    and the filter's resampling turns an ulp into other particles, so a stream made on a CPU
    without AVX-512 would not repeat on one with it. Every dispatch target above AVX2 that this
    NumPy knows is disabled (its own names: ``X86_V4``, ``AVX512_ICL``, ... in NumPy 2,
    ``AVX512F``, ``AVX512_SKX``, ... in NumPy 1)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__ as dispatch
    except ImportError:  # NumPy 1
        from numpy.core._multiarray_umath import __cpu_dispatch__ as dispatch
    above = [f for f in dispatch if f.startswith("AVX512") or f == "X86_V4"]
    return {"NPY_DISABLE_CPU_FEATURES": " ".join(above), PINNED: "1"}


def replay(rec_dir: Path, case: Case) -> tuple[list[dict], dict]:
    """Track ``rec_dir`` as ``mdcad track REC --seed case.seed`` does, in a Python process
    whose NumPy dispatch is held at AVX2 (:func:`numpy_pin`); returns the full POSE objects
    and the tracker's counters (:data:`COUNTERS`)."""
    import os
    import subprocess
    import sys

    if os.environ.get(PINNED):
        return _replay(rec_dir, case)
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); import golden_cases as g; "
            "from pathlib import Path; msgs, counters = g.replay(Path(sys.argv[2]), g.CASES[sys.argv[3]]); "
            "print(json.dumps([msgs, counters]))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code, str(HERE), str(rec_dir), case.name],
                         env={**os.environ, **numpy_pin()}, capture_output=True, text=True)  # fmt: skip
    if out.returncode != 0:
        raise RuntimeError(f"the replay of '{case.name}' failed:\n{out.stderr[-4000:]}")
    msgs, counters = json.loads(out.stdout.strip().splitlines()[-1])
    return msgs, counters


def _replay(rec_dir: Path, case: Case) -> tuple[list[dict], dict]:
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.anytime import AnytimeTracker
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.offline import iter_poses

    rec = open_offline(rec_dir)
    # mdcad track's tracker: the configured work on every frame, re-initialisations amortised
    tracker = AnytimeTracker(TrackerConfig(seed=case.seed), rec.cameras, subject=rec.subject)
    msgs = [pose.to_message() for _, pose in iter_poses(rec, tracker)]
    return msgs, {k: int(getattr(tracker, k)) for k in COUNTERS}


def mean_marker_error(rec_dir: Path, msgs: list[dict]) -> float:
    """Mean marker error (m) of the poses against the simulator's truth (``mdcad eval``'s
    Avg. mean, lost samples counted as 0.20 m)."""
    from mdcad.evaluation import evaluate
    from mdcad.formats.v1 import read_groundtruth

    table = evaluate(read_groundtruth(rec_dir / "groundtruth.csv"), msgs).table()
    return float(table["markers"]["Avg"]["mean_all"])


def stream_path(name: str) -> Path:
    return STREAMS / f"{name}.jsonl"


def load_stream(name: str) -> list[dict]:
    return [json.loads(line) for line in stream_path(name).read_text().splitlines() if line.strip()]


def dump_stream(msgs: list[dict]) -> str:
    return "".join(json.dumps(stored(m), separators=(",", ":")) + "\n" for m in msgs)


def load_summary() -> dict:
    return json.loads(SUMMARY.read_text()) if SUMMARY.is_file() else {}


def recording_digest(rec_dir: Path) -> str:
    """SHA-256 over the recording's files (names and bytes, in sorted order): the simulator
    makes the same digest every time for a case, or the stream is not comparable."""
    import hashlib

    h = hashlib.sha256()
    for p in sorted(q for q in Path(rec_dir).rglob("*") if q.is_file()):
        h.update(p.relative_to(rec_dir).as_posix().encode() + b"\0")
        h.update(p.read_bytes())
    return h.hexdigest()


def source_digest() -> str:
    """SHA-256 of the sources a simulated recording depends on (``mdcad/sim``, ``mdcad/model``,
    ``mdcad/geometry.py``, ``mdcad/formats/v1.py``): the key of a cached recording."""
    import hashlib

    root = HERE.parents[1] / "mdcad"
    files = [*sorted((root / "sim").rglob("*.py")), *sorted((root / "model").rglob("*.py")),
             root / "geometry.py", root / "formats" / "v1.py"]  # fmt: skip
    h = hashlib.sha256()
    for p in files:
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def cached_recording(case: Case, cache: Path) -> Path:
    """The case's recording under ``cache``, simulated when it is not there yet (keyed by the
    case and :func:`source_digest`, so a changed simulator simulates again)."""
    key = f"{case.name}-{case.motion}-{case.seconds}-{case.sim_seed}-{case.cameras}-{source_digest()}"
    out = Path(cache) / key
    if not (out / "simulation.yaml").is_file():  # written last: a complete recording
        import shutil

        partial = Path(cache) / (key + ".partial")
        shutil.rmtree(partial, ignore_errors=True)
        case.simulate(partial)
        shutil.rmtree(out, ignore_errors=True)
        partial.rename(out)
    return out
