"""The benchmark behind ``mdcad bench`` (issue 6): speed, latency and accuracy, measured together.

What it measures (``docs/benchmarks.md`` says how to read each figure):

* **End to end** (:func:`track_run`): the loop of ``mdcad track`` (``open_offline`` ->
  ``Tracker`` -> :func:`~mdcad.tracker.offline.iter_poses` -> one JSON line per pose written
  to a file) on a simulated two-camera recording at the default tracker settings, repeated
  ``runs`` times; frames per second as ``mdcad track`` counts them (fused frames / loop wall
  time, start-up excluded), with median and spread, and milliseconds per frame by stage:
  read (decode + grouping), fusion, likelihood (the tracker's ``timing["likelihood"]``:
  ``prepare`` + ``evaluate``), the rest of the filter, publish (``to_message`` + JSON +
  write), and what is left (``other``).
* **OpenCL against NumPy** (:func:`compare_likelihoods`): the ``set_points`` / ``prepare`` /
  ``evaluate`` calls of one tracked frame are captured from a real tracker and replayed on a
  fresh :class:`~mdcad.likelihood.opencl.OpenCLLikelihood` and on the NumPy reference: same
  points, same particles, same parts; time per call and their ratio.
* **Latency** (:func:`measure_latency`): ``mdcad run`` on the simulated rig as a subprocess
  on a free loopback port, subscribed with the documented handshake (padded WATCH ->
  CHALLENGE -> WATCH with the cookie), POSE arrival times recorded for a while, then STATUS,
  then SIGTERM.
* **Sweep** (:func:`sweep`): particles x cameras, the tracker's time per frame, the number of
  point-part evaluations the likelihood really did (:class:`CountingLikelihood`), Table I of
  every configuration, and least-squares fits (:func:`fit_linear`) of the cost.

Recordings are made once with :func:`mdcad.sim.rig.simulate` and cached in the work
directory, keyed by (motion, cameras, seconds, seed) (:func:`ensure_recording`).
Timings are never asserted anywhere: the shared machine is noisy, so every figure comes
with its spread and the load average before and after.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

__all__ = [
    "SCHEMA_ID",
    "CEILING_EVALS_PER_S",
    "ACCURACY_BOUNDS",
    "TARGETS",
    "STAGES",
    "BenchConfig",
    "CountingLikelihood",
    "CapturingLikelihood",
    "stats",
    "fit_linear",
    "fit_lstsq",
    "machine_info",
    "recording_key",
    "ensure_recording",
    "track_run",
    "compare_likelihoods",
    "measure_latency",
    "replay_config",
    "sweep",
    "run_benchmark",
    "evaluate_targets",
    "format_report",
    "format_markdown",
    "result_schema",
]

log = logging.getLogger("mdcad.bench")

SCHEMA_ID = "mdcad-bench/1"
#: Point-part evaluations per second a tuned likelihood-like kernel reached on a 2-vCPU
#: AVX-512 machine with PoCL (../shared/notes/opencl-pocl.md).
CEILING_EVALS_PER_S = 3.1e9
#: The tracking issue's bounds on the two-camera 360-degree walk with subject.yaml:
#: mean marker error, % of frames < 0.10 m, % of frames >= 0.20 m.
ACCURACY_BOUNDS = {"mean_m": 0.05, "lt_0.10_pct": 90.0, "ge_0.20_pct": 1.0}
#: Stages of the per-frame breakdown, in milliseconds per frame.
STAGES = ("read", "fusion", "likelihood", "filter_rest", "publish", "other")
#: Issue 6's targets on a 2-core CPU with PoCL.
TARGETS = {"fps": 30.0, "opencl_over_numpy": 50.0, "latency_p99_ms": 50.0}


# ---------------------------------------------------------------------------------- configuration
@dataclass
class BenchConfig:
    """What one benchmark run does. ``seconds = None``: the motion's whole loop."""

    out: Path = Path("work/bench")
    motion: str = ""  # "" = circle-walk when the motion capture is present, else procedural-walk
    seconds: float | None = None
    seed: int = 0
    runs: int = 3
    particles: int = 2000
    device: str | None = None
    compare: bool = True
    compare_repeats: int = 5  # OpenCL repeats per captured call (median)
    compare_numpy_calls: int | None = None  # captured calls also run on NumPy (None = all)
    compare_frame: int = 6  # the frame whose likelihood calls are captured
    latency: bool = True
    latency_seconds: float = 20.0
    latency_warmup: float = 5.0
    latency_start_timeout: float = 90.0
    run_config: Path | None = None  # config file for the daemon of the latency measurement
    latency_replay: bool = True  # also: the daemon replaying the end-to-end recording in real time
    sweep: bool = True
    sweep_particles: tuple[int, ...] = (500, 1000, 2000, 4000)
    sweep_cameras: tuple[int, ...] = (1, 2, 4)
    sweep_seconds: float = 2.0
    sweep_repeats: int = 3
    quick: bool = False
    command: str = ""

    @classmethod
    def quick_config(cls, **overrides) -> BenchConfig:
        """Short recordings, fewer repeats, a reduced sweep: a smoke run."""
        base = cls(
            seconds=0.5,
            runs=2,
            compare_repeats=3,
            compare_numpy_calls=3,
            compare_frame=3,
            latency_seconds=3.0,
            latency_warmup=1.0,
            sweep_particles=(250, 500),
            sweep_repeats=1,
            latency_replay=False,
            sweep_cameras=(1, 2),
            sweep_seconds=0.4,
            quick=True,
        )
        return replace(base, **overrides)

    def resolved_motion(self) -> str:
        if self.motion:
            return self.motion
        from mdcad.sim.motion import MOTIONS

        mocap = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap"
        if "circle-walk" in MOTIONS and mocap.is_dir():
            return "circle-walk"
        return "procedural-walk"


# ---------------------------------------------------------------------------------- statistics
def stats(values: Iterable[float]) -> dict:
    """Median and spread of ``values``: n, median, mean, min, max, q1, q3, iqr (same unit).

    None and non-finite values are left out; an empty input gives ``{"n": 0}``."""
    v = np.asarray([float(x) for x in values if x is not None], dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"n": 0}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {
        "n": int(len(v)),
        "median": float(med),
        "mean": float(v.mean()),
        "min": float(v.min()),
        "max": float(v.max()),
        "q1": float(q1),
        "q3": float(q3),
        "iqr": float(q3 - q1),
    }


def fit_lstsq(columns: dict[str, Iterable[float]], y: Iterable[float]) -> dict:
    """Least squares ``y = sum_j c_j * column_j`` (include a column of ones for a constant).

    Returns the coefficients by name, R^2 (against the mean of y), the residuals ``y - fit``
    (same unit as y) and the residuals relative to y. Fewer rows than columns gives
    ``{"error": ...}``."""
    names = list(columns)
    A = np.column_stack([np.asarray(list(columns[n]), dtype=np.float64) for n in names])
    yy = np.asarray(list(y), dtype=np.float64)
    if A.shape[0] != len(yy):
        raise ValueError(f"fit: {A.shape[0]} rows of columns but {len(yy)} values")
    if len(yy) < len(names):
        return {"error": f"{len(yy)} points cannot fit {len(names)} coefficients"}
    # scale the columns so that a tiny coefficient (s per evaluation) is not lost to conditioning
    scale = np.where(np.abs(A).max(axis=0) > 0, np.abs(A).max(axis=0), 1.0)
    coef_s, *_ = np.linalg.lstsq(A / scale, yy, rcond=None)
    coef = coef_s / scale
    pred = A @ coef
    res = yy - pred
    ss_tot = float(np.sum((yy - yy.mean()) ** 2))
    r2 = 1.0 - float(np.sum(res**2)) / ss_tot if ss_tot > 0 else 1.0
    rel = np.divide(res, yy, out=np.zeros_like(res), where=yy != 0)
    return {
        "coefficients": {n: float(c) for n, c in zip(names, coef, strict=True)},
        "r2": r2,
        "residuals": [float(r) for r in res],
        "relative_residuals": [float(r) for r in rel],
    }


def fit_linear(x: Iterable[float], y: Iterable[float]) -> dict:
    """Least squares ``y = a + b x``: ``{"a", "b", "r2", "residuals", "relative_residuals"}``."""
    xx = [float(v) for v in x]
    f = fit_lstsq({"a": [1.0] * len(xx), "b": xx}, y)
    if "error" in f:
        return f
    return {
        "a": f["coefficients"]["a"],
        "b": f["coefficients"]["b"],
        "r2": f["r2"],
        "residuals": f["residuals"],
        "relative_residuals": f["relative_residuals"],
    }


# ---------------------------------------------------------------------------------- machine
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(module: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(module)
    except Exception:  # noqa: BLE001 - absent or unreadable metadata: just not reported
        return None


def _opencl_platforms() -> list[str]:
    try:
        import pyopencl as cl

        return [
            f"{p.name.strip()} {p.version.strip()}: " + ", ".join(d.name.strip() for d in p.get_devices())
            for p in cl.get_platforms()
        ]
    except Exception as exc:  # noqa: BLE001 - no platform is a fact to report, not an error here
        return [f"none ({exc})"]


def machine_info() -> dict:
    """CPU model, cores, memory, OS, Python and the numeric stack's versions, OpenCL platforms."""
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    mem = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = round(int(line.split()[1]) / 2**20, 1)
    except (OSError, ValueError, IndexError):
        pass
    import numpy

    try:
        import pyopencl

        pyopencl_version = pyopencl.VERSION_TEXT
    except ImportError:
        pyopencl_version = None
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "memory_gib": mem,
        "os": f"{platform.system()} {platform.release()}",
        "host": platform.node(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pyopencl": pyopencl_version,
        "pocl_binary_distribution": _version("pocl-binary-distribution"),
        "opencl_platforms": _opencl_platforms(),
    }


#: The fixed single-threaded NumPy workload of :func:`machine_speed` (what it took, in ms,
#: on this project's 2-core machine at its usual speed is in docs/benchmarks.md).
SPEED_PROBE = "20 x (sin + sqrt + sort of 200 000 float64, 150 x 150 matmul)"


def machine_speed(repeats: int = 5) -> dict:
    """Milliseconds of a fixed single-threaded NumPy workload (``SPEED_PROBE``), median and
    spread of ``repeats``: the same code runs slower when the machine is (a shared virtual
    machine can run at half its speed for minutes with nothing else running), so figures
    from different runs are compared together with this one."""
    rng = np.random.default_rng(0)
    a = rng.random(200_000)
    m = rng.random((150, 150))
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        for _ in range(20):
            np.sort(np.sqrt(np.sin(a) + 1.0))
            m @ m
        times.append(1e3 * (time.perf_counter() - t0))
    return stats(times)


def _code_version() -> dict:
    """The commit of the checkout the package runs from, and whether its tracked files differ."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=5)  # fmt: skip
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return {}
    if head.returncode != 0:
        return {}
    return {"commit": head.stdout.strip(), "modified": bool(dirty.stdout.strip())}


def _load() -> list[float]:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


# ---------------------------------------------------------------------------------- recordings
def recording_key(motion: str, cameras: int, seconds: float | None, seed: int) -> str:
    """Directory name of a cached recording: ``<motion>_c<cameras>_<seconds>s_seed<seed>``."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", Path(motion).stem if motion.endswith(".bvh") else motion)
    length = "full" if seconds is None else f"{seconds:g}s"
    return f"{safe}_c{int(cameras)}_{length}_seed{int(seed)}"


def ensure_recording(work: Path, motion: str, cameras: int, seconds: float | None, seed: int) -> Path:
    """The simulated recording for this key under ``work/recordings``, made if absent.

    A recording is written to a temporary directory and renamed when complete, so an
    interrupted build is never reused."""
    from mdcad.sim.rig import simulate

    root = Path(work) / "recordings"
    path = root / recording_key(motion, cameras, seconds, seed)
    if (path / "groundtruth.csv").is_file() and (path / ".complete").is_file():
        return path
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / (path.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    t0 = time.perf_counter()
    simulate(tmp, motion=motion, cameras=cameras, seconds=seconds, seed=seed)
    (tmp / ".complete").write_text(f"built in {time.perf_counter() - t0:.1f} s\n")
    shutil.rmtree(path, ignore_errors=True)
    tmp.rename(path)
    log.info("recording %s built in %.1f s", path, time.perf_counter() - t0)
    return path


# ---------------------------------------------------------------------------------- likelihood proxies
class CountingLikelihood:
    """Wraps a likelihood and counts its work; every other attribute is the wrapped object's.

    ``evaluations``: point-part evaluations done by ``evaluate`` (sum of m * s * k over the
    calls: particles x points of the prepared subset x parts scored); ``calls``: evaluate
    calls. The contexts ``prepare`` returns are passed through unchanged.
    """

    def __init__(self, inner):
        self.inner = inner
        self.evaluations = 0
        self.calls = 0
        self._sizes: dict[int, int] = {}
        self._n = 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def set_points(self, points: np.ndarray) -> None:
        self._n = int(len(points))
        self.inner.set_points(points)

    def prepare(self, index=None, base_cost=None):
        ctx = self.inner.prepare(index, base_cost)
        self._sizes[id(ctx)] = self._n if index is None else int(len(index))
        return ctx

    def evaluate(self, ctx, world_to_part: np.ndarray, parts) -> np.ndarray:
        out = self.inner.evaluate(ctx, world_to_part, parts)
        self.calls += 1
        self.evaluations += int(len(world_to_part)) * self._sizes.get(id(ctx), self._n) * len(tuple(parts))
        return out

    def evaluate_limb(self, ctx, name, R_t, root, angles, dims, k=2) -> np.ndarray:
        out = self.inner.evaluate_limb(ctx, name, R_t, root, angles, dims, k)
        self.calls += 1
        self.evaluations += int(len(angles)) * self._sizes.get(id(ctx), self._n) * int(k)
        return out

    def evaluate_limbs(self, ctxs, names, R_t, roots, angles, dims) -> np.ndarray:
        out = self.inner.evaluate_limbs(ctxs, names, R_t, roots, angles, dims)
        self.calls += 1
        m = int(np.shape(angles)[1])
        self.evaluations += sum(m * self._sizes.get(id(c), self._n) * 2 for c in ctxs)
        return out

    def evaluate_torso(self, ctx, torso, rel, parts) -> np.ndarray:
        out = self.inner.evaluate_torso(ctx, torso, rel, parts)
        self.calls += 1
        self.evaluations += int(len(torso)) * self._sizes.get(id(ctx), self._n) * len(tuple(parts))
        return out


@dataclass
class _Call:
    prepare: int  # index into CapturingLikelihood.prepared
    world_to_part: np.ndarray  # (m, k, 4, 4)
    parts: tuple[int, ...]
    limb: tuple | None = None  # evaluate_limb's (name, R_t, root, angles, dims, k)
    torso: tuple | None = None  # evaluate_torso's (torso, rel, parts)


@dataclass
class _Prepared:
    index: np.ndarray | None
    base: np.ndarray | None


class CapturingLikelihood(CountingLikelihood):
    """A counting proxy that, while ``armed``, records copies of the frame's points and of
    every ``prepare`` and ``evaluate`` call, so that the same work can be replayed."""

    def __init__(self, inner):
        super().__init__(inner)
        self.armed = False
        self.points: np.ndarray | None = None
        self.prepared: list[_Prepared] = []
        self.calls_seen: list[_Call] = []
        self._ctx_ids: dict[int, int] = {}

    def set_points(self, points: np.ndarray) -> None:
        if self.armed:
            self.points = np.array(points, dtype=np.float32, copy=True)
        super().set_points(points)

    def prepare(self, index=None, base_cost=None):
        ctx = super().prepare(index, base_cost)
        if self.armed:
            self._ctx_ids[id(ctx)] = len(self.prepared)
            self.prepared.append(
                _Prepared(
                    None if index is None else np.array(index, copy=True),
                    None if base_cost is None else np.array(base_cost, copy=True),
                )
            )
        return ctx

    def evaluate(self, ctx, world_to_part: np.ndarray, parts) -> np.ndarray:
        out = super().evaluate(ctx, world_to_part, parts)
        if self.armed and id(ctx) in self._ctx_ids:
            self.calls_seen.append(
                _Call(
                    self._ctx_ids[id(ctx)], np.array(world_to_part, copy=True), tuple(int(q) for q in parts)
                )
            )
        return out

    def _record_limb(self, ctx, name, R_t, root, angles, dims, k) -> None:
        if self.armed and id(ctx) in self._ctx_ids:
            from mdcad.model.kinematics import PARTITION_PARTS, limb_world_to_part

            limb = (name, np.array(R_t, copy=True), np.array(root, copy=True), np.array(angles, copy=True),
                    dims, int(k))  # fmt: skip
            self.calls_seen.append(_Call(self._ctx_ids[id(ctx)], limb_world_to_part(*limb),
                                         tuple(PARTITION_PARTS[name][:k]), limb))  # fmt: skip

    def evaluate_limb(self, ctx, name, R_t, root, angles, dims, k=2) -> np.ndarray:
        out = super().evaluate_limb(ctx, name, R_t, root, angles, dims, k)
        self._record_limb(ctx, name, R_t, root, angles, dims, k)
        return out

    def evaluate_limbs(self, ctxs, names, R_t, roots, angles, dims) -> np.ndarray:
        out = super().evaluate_limbs(ctxs, names, R_t, roots, angles, dims)
        for c, name, root, a in zip(ctxs, names, roots, angles, strict=True):  # the replay scores each alone
            self._record_limb(c, name, R_t, root, a, dims, 2)
        return out

    def evaluate_torso(self, ctx, torso, rel, parts) -> np.ndarray:
        out = super().evaluate_torso(ctx, torso, rel, parts)
        if self.armed and id(ctx) in self._ctx_ids:
            from mdcad.model.kinematics import torso_world_to_part

            call = (np.array(torso, copy=True), None if rel is None else np.array(rel, copy=True),
                    tuple(int(q) for q in parts))  # fmt: skip
            self.calls_seen.append(_Call(self._ctx_ids[id(ctx)], torso_world_to_part(call[0], call[1]),
                                         call[2], torso=call))  # fmt: skip
        return out


# ---------------------------------------------------------------------------------- end to end
def _tracker_for(rec, particles: int, seed: int, device: str | None, wrap: type = CountingLikelihood):
    """A Tracker at the default settings (but ``particles``/``seed``/``device``) whose
    likelihood is wrapped in ``wrap``."""
    from mdcad.model.shape import ShapeModel
    from mdcad.model.subject import BodyDimensions
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.tracker import Tracker, make_likelihood

    overrides = {"particles": int(particles), "seed": int(seed)}
    if device is not None:
        overrides["device"] = device
    cfg = replace(TrackerConfig(), **overrides)
    shape = ShapeModel.from_dimensions(rec.subject or BodyDimensions.standard())
    lik = wrap(make_likelihood(cfg, shape))
    return Tracker(cfg, rec.cameras, subject=rec.subject, likelihood=lik), lik


def _device_name(lik) -> str:
    inner = getattr(lik, "inner", lik)
    return str(getattr(inner, "device_name", getattr(inner, "name", "?")))


def _accuracy(rec_path: Path, messages: list[dict]) -> dict:
    """Table I summary of ``messages`` against the recording's ground truth."""
    from mdcad.evaluation import evaluate
    from mdcad.recording import read_groundtruth

    table = evaluate(read_groundtruth(Path(rec_path) / "groundtruth.csv"), messages).table()
    avg = table["markers"]["Avg"]
    return {
        "samples": table["samples"],
        "mean_m": avg["mean"],
        "mean_all_m": avg["mean_all"],
        "lt_0.10_pct": avg["lt_0.10"],
        "ge_0.20_pct": avg["ge_0.20"],
        "lost_frames_pct": table["lost_frames_pct"],
        "markers": table["markers"],
    }


def accuracy_met(acc: dict, bounds: dict = ACCURACY_BOUNDS) -> bool:
    """Whether a Table I summary meets the tracking issue's bounds (mean, < 0.10 m, >= 0.20 m)."""
    mean = acc.get("mean_m")
    return (
        mean is not None
        and mean <= bounds["mean_m"]
        and acc["lt_0.10_pct"] >= bounds["lt_0.10_pct"]
        and acc["ge_0.20_pct"] <= bounds["ge_0.20_pct"]
    )


def track_run(
    rec_path: Path,
    particles: int = 2000,
    seed: int = 0,
    device: str | None = None,
    poses_out: Path | None = None,
    cameras: list[str] | None = None,
) -> dict:
    """Track a recording as ``mdcad track`` does and time every stage; returns a dict.

    Figures per frame are in milliseconds; ``fps`` is fused frames / loop wall time (the
    figure ``mdcad track`` prints), ``fps_tracking`` leaves out the frames that ran an
    (re-)initialisation; ``evaluations`` counts point-part evaluations of the likelihood.
    """
    from mdcad.fusion.fusion import FusionConfig
    from mdcad.fusion.grouping import GroupingConfig
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.offline import StageTimes, iter_poses

    t0 = time.perf_counter()
    rec = open_offline(rec_path, cameras)
    tracker, lik = _tracker_for(rec, particles, seed, device)
    startup = time.perf_counter() - t0
    times = StageTimes()
    out = Path(poses_out) if poses_out else Path(rec_path) / f"poses_p{particles}_seed{seed}.jsonl"
    messages: list[dict] = []
    cloud_points: list[int] = []
    # per frame: loop wall, read, fusion, track, likelihood, publish (ms), evaluations, points, init
    rows: list[tuple] = []
    lost = 0
    cpu0 = time.process_time()
    t_start = time.perf_counter()
    last = t_start
    prev = (0.0, 0.0, 0.0, 0.0, 0, tracker.initialisations)
    with out.open("w") as fh:
        for cloud, pose in iter_poses(rec, tracker, FusionConfig(), GroupingConfig(), times):
            tw = time.perf_counter()
            cloud_points.append(len(cloud.points))
            msg = pose.to_message()
            fh.write(json.dumps(msg, separators=(",", ":")) + "\n")
            now = time.perf_counter()
            messages.append(msg)
            lost += bool(pose.lost)
            cur = (
                times.read,
                times.fusion,
                times.track,
                float(tracker.timing.get("likelihood", 0.0)),
                lik.evaluations,
                tracker.initialisations,
            )
            rows.append(
                (
                    1e3 * (now - last),
                    1e3 * (cur[0] - prev[0]),
                    1e3 * (cur[1] - prev[1]),
                    1e3 * (cur[2] - prev[2]),
                    1e3 * (cur[3] - prev[3]),
                    1e3 * (now - tw),
                    cur[4] - prev[4],
                    int(pose.points),
                    cur[5] != prev[5],
                )
            )
            prev, last = cur, now
    elapsed = time.perf_counter() - t_start
    cpu = time.process_time() - cpu0
    n = times.frames
    A = np.array([r[:8] for r in rows], dtype=np.float64).reshape(-1, 8)
    init = np.array([r[8] for r in rows], dtype=bool)

    def in_loop(d: dict) -> float:
        """The stages' sum within the loop's time: fused on its own thread (iter_poses'
        overlap), fusion is not part of it."""
        return sum(v for k, v in d.items() if k != "other" and not (k == "fusion" and times.overlapped))

    def per_stage(sel: np.ndarray) -> dict:
        if not sel.any():
            return {}
        m = A[sel].mean(axis=0)
        d = {"read": m[1], "fusion": m[2], "likelihood": m[4], "filter_rest": m[3] - m[4], "publish": m[5]}
        d["other"] = m[0] - in_loop(d)
        return {k: float(v) for k, v in d.items()}

    allf, steady = np.ones(len(rows), dtype=bool), ~init
    per = per_stage(allf) if len(rows) else {k: 0.0 for k in STAGES}
    # all frames: "other" closes the sum to the loop's wall time per frame (1 / fps), which
    # includes the work after the last pose (the final grouping and the end of the stream)
    per["other"] = 1e3 * elapsed / max(n, 1) - in_loop(per)
    lik_s = 1e-3 * float(A[:, 4].sum())
    lik_steady_s = 1e-3 * float(A[steady, 4].sum())
    return {
        "recording": str(rec_path),
        "cameras": [c.name for c in rec.cameras],
        "particles": int(particles),
        "seed": int(seed),
        "device": _device_name(lik),
        "frames": int(n),
        "elapsed_s": elapsed,
        "startup_s": startup,
        "cpu_s": cpu,
        "cpu_cores": cpu / elapsed if elapsed > 0 else None,
        "cloud_points_mean": float(np.mean(cloud_points)) if cloud_points else 0.0,
        "fps": n / elapsed if elapsed > 0 else 0.0,
        # capture seconds tracked per wall second (>= 1: keeps up with the cameras)
        "realtime_factor": (messages[-1]["t"] - messages[0]["t"]) / elapsed
        if n > 1 and elapsed > 0
        else None,
        "fused_frames_per_capture_s": (n - 1) / (messages[-1]["t"] - messages[0]["t"])
        if n > 1 and messages[-1]["t"] > messages[0]["t"]
        else None,
        "fps_tracking": float(steady.sum() / (1e-3 * A[steady, 0].sum())) if steady.any() else None,
        "init_frames": int(init.sum()),
        "fusion_overlapped": bool(times.overlapped),
        "initialisations": int(tracker.initialisations),
        "lost_frames": int(lost),
        "points_mean": float(A[steady, 7].mean()) if steady.any() else float(A[:, 7].mean()) if n else 0.0,
        "stages_ms": per,
        "stages_ms_tracking": per_stage(steady),
        "frame_ms": stats(A[:, 0]),
        "frame_ms_tracking": stats(A[steady, 0]),
        "track_ms_tracking": stats(A[steady, 3]),
        "likelihood_ms_tracking": stats(A[steady, 4]),
        "evaluations_per_frame": float(A[:, 6].mean()) if n else 0.0,
        "evaluations_per_tracking_frame": float(A[steady, 6].mean()) if steady.any() else None,
        "likelihood_calls_per_frame": lik.calls / max(n, 1),
        "likelihood_evals_per_s": float(A[:, 6].sum()) / lik_s if lik_s > 0 else None,
        "likelihood_evals_per_s_tracking": float(A[steady, 6].sum()) / lik_steady_s
        if lik_steady_s > 0
        else None,
        "accuracy": _accuracy(rec_path, messages),
        "poses": str(out),
    }


# ---------------------------------------------------------------------------------- OpenCL vs NumPy
def compare_likelihoods(
    rec_path: Path,
    particles: int = 2000,
    seed: int = 0,
    device: str | None = None,
    frame: int = 6,
    repeats: int = 5,
    numpy_calls: int | None = None,
) -> dict:
    """The OpenCL likelihood against the NumPy reference on one tracked frame's work.

    The recording is tracked up to ``frame`` (the first frames initialise); the ``frame``-th
    step's ``set_points``/``prepare``/``evaluate`` calls are captured and replayed on a fresh
    OpenCL likelihood (median of ``repeats`` after one warm-up call) and on the NumPy
    reference (one call each; only the first ``numpy_calls`` of each distinct parts tuple when
    given). The ratio is NumPy time / OpenCL time summed over the calls both ran.
    """
    from mdcad.errors import CLError
    from mdcad.fusion.fusion import FusionConfig
    from mdcad.fusion.grouping import GroupingConfig
    from mdcad.likelihood.opencl import OpenCLLikelihood, tolerance_nats
    from mdcad.likelihood.reference import LikelihoodParams, NumpyLikelihood
    from mdcad.sensors.recorded import open_offline
    from mdcad.tracker.offline import iter_poses

    rec = open_offline(rec_path)
    tracker, cap = _tracker_for(rec, particles, seed, device, wrap=CapturingLikelihood)
    captured_frame, inits = None, None
    gen = iter_poses(rec, tracker, FusionConfig(), GroupingConfig())
    for i, _ in enumerate(gen, 1):
        if cap.armed:
            if cap.calls_seen and tracker.initialisations == inits:
                captured_frame = i
                break
            # nothing scored, or an (re-)initialisation ran: capture the next frame instead
            cap.armed, cap.prepared, cap.calls_seen, cap._ctx_ids = False, [], [], {}
        if i >= frame - 1:
            cap.armed, inits = True, tracker.initialisations
    gen.close()
    if captured_frame is None or cap.points is None:
        return {"error": f"no tracked frame to capture within {rec_path} (fewer than {frame} frames?)"}
    params = LikelihoodParams(alpha=tracker.config.alpha, sigma=tracker.config.sigma)
    try:
        cl = OpenCLLikelihood(tracker.shape, params, device=device or tracker.config.device or None)
    except CLError as exc:
        return {"error": f"no OpenCL likelihood to compare: {exc}"}
    ref = NumpyLikelihood(tracker.shape, params)
    cl.set_points(cap.points)
    ref.set_points(cap.points)
    ctx_cl = [cl.prepare(p.index, p.base) for p in cap.prepared]
    ctx_np = [ref.prepare(p.index, p.base) for p in cap.prepared]
    n_points = len(cap.points)
    per_parts: dict[tuple, int] = {}
    rows = []
    for call in cap.calls_seen:
        W, parts = call.world_to_part, call.parts
        c_cl = ctx_cl[call.prepare]
        def run_cl(c_cl=c_cl, W=W, parts=parts, limb=call.limb, torso=call.torso):
            # the call as the tracker made it: partitions build their transforms on the device
            if limb is not None:
                return cl.evaluate_limb(c_cl, *limb)
            if torso is not None:
                return cl.evaluate_torso(c_cl, *torso)
            return cl.evaluate(c_cl, W, parts)

        got = run_cl()  # warm-up (program build on first use)
        wall = []
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            run_cl()
            wall.append(time.perf_counter() - t0)
        p = cap.prepared[call.prepare]
        s = n_points if p.index is None else len(p.index)
        row = {
            "parts": list(parts),
            "particles": int(len(W)),
            "points": int(s),
            "evaluations": int(len(W) * s * len(parts)),
            "opencl_ms": 1e3 * float(np.median(wall)),
            "opencl_min_ms": 1e3 * float(np.min(wall)),
        }
        seen = per_parts.get(parts, 0)
        if numpy_calls is None or seen < numpy_calls:
            per_parts[parts] = seen + 1
            t0 = time.perf_counter()
            want = ref.evaluate(ctx_np[call.prepare], W, parts)
            row["numpy_ms"] = 1e3 * (time.perf_counter() - t0)
            row["ratio"] = row["numpy_ms"] / row["opencl_ms"] if row["opencl_ms"] > 0 else None
            row["max_abs_diff_nats"] = float(np.max(np.abs(got - want))) if len(got) else 0.0
            row["tolerance_nats"] = float(tolerance_nats(s))
        row["opencl_evals_per_s"] = (
            row["evaluations"] / (1e-3 * row["opencl_ms"]) if row["opencl_ms"] else None
        )
        rows.append(row)
    both = [r for r in rows if "numpy_ms" in r]
    cl_sum = sum(r["opencl_ms"] for r in both)
    np_sum = sum(r["numpy_ms"] for r in both)
    ev_all = sum(r["evaluations"] for r in rows)
    cl_all = sum(r["opencl_ms"] for r in rows)
    return {
        "recording": str(rec_path),
        "frame": int(captured_frame),
        "device": cl.device_name,
        "particles": int(particles),
        "frame_points": int(n_points),
        "calls": len(rows),
        "calls_on_numpy": len(both),
        "opencl_repeats": int(max(1, repeats)),
        "opencl_ms_per_frame": cl_all,
        "opencl_ms_compared": cl_sum,
        "numpy_ms_compared": np_sum,
        "ratio": np_sum / cl_sum if cl_sum > 0 else None,
        "ratio_per_call": stats(r["ratio"] for r in both if r.get("ratio")),
        "evaluations_per_frame": int(ev_all),
        "opencl_evals_per_s": ev_all / (1e-3 * cl_all) if cl_all > 0 else None,
        "numpy_evals_per_s": sum(r["evaluations"] for r in both) / (1e-3 * np_sum) if np_sum > 0 else None,
        "ceiling_fraction": ev_all / (1e-3 * cl_all) / CEILING_EVALS_PER_S if cl_all > 0 else None,
        "max_abs_diff_nats": max((r["max_abs_diff_nats"] for r in both), default=None),
        "tolerance_nats": max((r["tolerance_nats"] for r in both), default=None),
        "by_parts": _by_parts(rows),
        "rows": rows,
    }


def _by_parts(rows: list[dict]) -> list[dict]:
    """The replayed calls summed per parts tuple (i.e. per partition): calls, OpenCL ms,
    NumPy ms where run, evaluations and the kernel's evaluations per second."""
    out: dict[tuple, dict] = {}
    for r in rows:
        g = out.setdefault(
            tuple(r["parts"]),
            {
                "parts": list(r["parts"]),
                "calls": 0,
                "opencl_ms": 0.0,
                "evaluations": 0,
                "points": r["points"],
            },
        )
        g["calls"] += 1
        g["opencl_ms"] += r["opencl_ms"]
        g["evaluations"] += r["evaluations"]
        if "numpy_ms" in r:
            g["numpy_ms"] = g.get("numpy_ms", 0.0) + r["numpy_ms"]
    for g in out.values():
        g["opencl_evals_per_s"] = g["evaluations"] / (1e-3 * g["opencl_ms"]) if g["opencl_ms"] > 0 else None
    return list(out.values())


# ---------------------------------------------------------------------------------- latency
def _proc_cpu_s(pid: int) -> float | None:
    """user + system CPU seconds of a process (all threads), from /proc/<pid>/stat."""
    try:
        fields_ = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields_[11]) + int(fields_[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


#: Poses over which the daemon's STATUS latency percentiles are taken (pipeline.LatencyWindow).
STATUS_WINDOW = 600
#: POSE fields the latency measurement uses when the daemon sends them: milliseconds from
#: capture host time to sending, per datagram.
POSE_LATENCY_FIELDS = ("latency_ms", "age_ms")


def measure_latency(
    seconds: float = 20.0,
    warmup: float = 5.0,
    start_timeout: float = 90.0,
    config: Path | None = None,
    python: str = sys.executable,
) -> dict:
    """Capture-to-datagram latency of ``mdcad run`` on the simulated rig (see the module doc).

    Figures (milliseconds):

    * ``status``: the daemon's own STATUS ``latency_ms`` at the end (capture host time of the
      group's first frame -> datagram sent; mean per stage, p50/p99 over its last 600 poses,
      which may include the start-up frames when fewer than that were published after
      ``warmup``);
    * ``client``: from this subscriber's receive times ``r`` (``time.monotonic``) and the POSE
      capture times ``t`` of the poses received after ``warmup``: ``d = r - t`` is latency plus
      a constant clock offset (the rig's clock started at an unknown monotonic instant), so
      ``d - median(d)`` is exact latency minus the median latency; ``anchored_p50/p99`` add
      the daemon's STATUS p50 to it (an estimate, stated as such); ``interarrival`` and
      ``seq_gaps`` (frames dropped before publishing);
    * ``per_datagram``: when POSE carries one of ``POSE_LATENCY_FIELDS``, its p50/p99.
    """
    from mdcad.errors import ProtocolError
    from mdcad.server import protocol as P
    from mdcad.server.client import free_udp_port

    port = free_udp_port()
    cmd = [python, "-m", "mdcad", "run", "--host", "127.0.0.1", "--port", str(port)]
    if config:
        cmd += ["--config", str(config)]
    err_path = Path(os.environ.get("TMPDIR", "/tmp")) / f"mdcad-bench-run-{os.getpid()}-{port}.log"
    err_fh = err_path.open("wb")
    t_launch = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err_fh)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", port)
    result: dict = {"command": " ".join(cmd[1:]), "port": port}
    try:
        cookie, lease = None, 10.0
        deadline = t_launch + start_timeout
        sock.settimeout(0.5)
        while cookie is None:  # the documented handshake: padded WATCH -> VERSION + CHALLENGE
            if proc.poll() is not None:
                raise RuntimeError(f"mdcad run exited with status {proc.returncode} before answering")
            if time.monotonic() > deadline:
                raise RuntimeError(f"mdcad run did not answer the handshake within {start_timeout:g} s")
            sock.sendto(P.watch_request(), addr)
            try:
                while cookie is None:
                    msg = P.decode(sock.recvfrom(65536)[0])
                    if msg.get("class") == "VERSION":
                        lease = float(msg.get("lease_s", lease))
                    elif msg.get("class") == "CHALLENGE":
                        cookie = str(msg["cookie"])
            except (TimeoutError, ConnectionRefusedError):
                time.sleep(0.2)
        result["handshake_s"] = time.monotonic() - t_launch
        watch = P.watch_request(cookie=cookie)
        sock.sendto(watch, addr)
        renew = time.monotonic() + lease / 3
        recv: list[tuple[float, float, int, bool, float | None]] = []
        first_pose = None
        measure_from = None
        end = None
        cpu_from = None
        status = None
        sock.settimeout(0.2)
        while True:
            now = time.monotonic()
            if end is None and now - t_launch > start_timeout:
                raise RuntimeError(f"no POSE from mdcad run within {start_timeout:g} s")
            if end is not None and now >= end:
                break
            if now >= renew:
                sock.sendto(watch, addr)
                renew = now + lease / 3
            try:
                data = sock.recvfrom(65536)[0]
            except (TimeoutError, ConnectionRefusedError):
                if proc.poll() is not None:
                    raise RuntimeError(
                        f"mdcad run exited with status {proc.returncode} while streaming"
                    ) from None
                continue
            r = time.monotonic()
            try:
                msg = P.decode(data)
            except ProtocolError:
                result["bad_datagrams"] = result.get("bad_datagrams", 0) + 1
                continue
            if msg.get("class") == "STATUS" and "status_at_start" not in result:
                result["status_at_start"] = {k: msg.get(k) for k in ("published", "latency_ms", "fps")}
                continue
            if msg.get("class") != "POSE" or not isinstance(msg.get("t"), (int, float)):
                continue
            if first_pose is None:
                first_pose = r
                measure_from, end = r + warmup, r + warmup + seconds
                result["first_pose_s"] = r - t_launch
            if r >= measure_from:
                if cpu_from is None:
                    cpu_from = (r, _proc_cpu_s(proc.pid))
                    # what the daemon had published when the window opened: tells whether its
                    # STATUS percentiles (last 600 poses) at the end still include the start-up
                    sock.sendto(P.encode({"class": "STATUS", "cookie": cookie}), addr)
                extra = next((float(msg[k]) for k in POSE_LATENCY_FIELDS if k in msg), None)
                recv.append((r, float(msg["t"]), int(msg["seq"]), bool(msg.get("lost")), extra))
        cpu_to = (time.monotonic(), _proc_cpu_s(proc.pid))
        sock.sendto(P.encode({"class": "STATUS", "cookie": cookie}), addr)
        t_end = time.monotonic() + 2.0
        while status is None and time.monotonic() < t_end:
            try:
                msg = P.decode(sock.recvfrom(65536)[0])
            except (TimeoutError, ConnectionRefusedError):
                continue
            if msg.get("class") == "STATUS":
                status = msg
        sock.sendto(P.watch_request(enable=False), addr)
        result.update(_latency_figures(recv, status))
        pub0 = (result.get("status_at_start") or {}).get("published")
        pub1 = (status or {}).get("published")
        if isinstance(pub0, int) and isinstance(pub1, int):
            result["status_window_includes_startup"] = pub1 - STATUS_WINDOW < pub0
        result["warmup_s"], result["seconds"] = warmup, seconds
        if cpu_from and cpu_from[1] is not None and cpu_to[1] is not None and cpu_to[0] > cpu_from[0]:
            result["daemon_cpu_cores"] = (cpu_to[1] - cpu_from[1]) / (cpu_to[0] - cpu_from[0])
    except RuntimeError as exc:
        result["error"] = str(exc)
    finally:
        sock.close()
        t_stop = time.monotonic()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        result["stop_s"] = time.monotonic() - t_stop
        result["exit_status"] = proc.returncode
        err_fh.close()
        tail = err_path.read_text(errors="replace").splitlines()[-8:]
        err_path.unlink(missing_ok=True)
        if "error" in result or proc.returncode not in (0, -signal.SIGTERM):
            result["stderr_tail"] = tail
    return result


def replay_config(recording: Path, path: Path) -> Path:
    """Write a daemon config that plays every camera of a v1 ``recording`` in real time, looped.

    The daemon then does what it does on a real rig (decode, group, fuse, track, publish)
    without rendering the simulated cameras in its own process."""
    from mdcad.recording import load_rig

    rec = Path(recording).resolve()
    names = [c.name for c in load_rig(rec / "rig.yaml")]
    lines = [f"rig: {json.dumps(str(rec / 'rig.yaml'))}"]
    if (rec / "subject.yaml").is_file():
        lines.append(f"subject: {json.dumps(str(rec / 'subject.yaml'))}")
    lines.append("cameras:")
    for n in names:
        lines.append(
            f"  - {{name: {json.dumps(n)}, source: recording, path: {json.dumps(str(rec))}, "
            "options: {loop: true}}"
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _latency_figures(recv: list[tuple], status: dict | None) -> dict:
    """The figures of :func:`measure_latency` from ``(recv_time, t, seq, lost, field)`` rows."""
    out: dict = {"poses": len(recv)}
    if status is not None:
        out["status"] = {
            k: status.get(k)
            for k in ("latency_ms", "stage_ms", "latency_p99_ms", "stage_p99_ms", "group_span_ms", "fps",
                      "drops", "published", "state")
            if k in status
        }
    if len(recv) < 2:
        return out
    r = np.array([x[0] for x in recv])
    t = np.array([x[1] for x in recv])
    seq = np.array([x[2] for x in recv])
    d = 1e3 * (r - t)
    rel = d - np.median(d)
    span = r[-1] - r[0]
    client = {
        "rate_hz": (len(r) - 1) / span if span > 0 else None,
        "lost_pct": 100.0 * float(np.mean([x[3] for x in recv])),
        "seq_gaps": int(np.sum(np.maximum(np.diff(seq) - 1, 0))),
        "interarrival_ms": stats(1e3 * np.diff(r)),
        "relative_p50_ms": float(np.percentile(rel, 50)),
        "relative_p90_ms": float(np.percentile(rel, 90)),
        "relative_p99_ms": float(np.percentile(rel, 99)),
        "relative_max_ms": float(rel.max()),
        "relative_min_ms": float(rel.min()),
    }
    lat = (status or {}).get("latency_ms") or {}
    if lat.get("p50") is not None:
        client["anchored_p50_ms"] = float(lat["p50"])
        client["anchored_p90_ms"] = float(lat["p50"]) + client["relative_p90_ms"]
        client["anchored_p99_ms"] = float(lat["p50"]) + client["relative_p99_ms"]
    out["client"] = client
    fields_ = [x[4] for x in recv if x[4] is not None]
    if fields_:
        out["per_datagram"] = {
            "p50_ms": float(np.percentile(fields_, 50)),
            "p99_ms": float(np.percentile(fields_, 99)),
            "n": len(fields_),
        }
    return out


# ---------------------------------------------------------------------------------- sweep
def sweep(cfg: BenchConfig, motion: str, progress: Callable[[str], None] = lambda s: None) -> dict:
    """Particles x cameras: tracker time per frame, work, accuracy, and fits of the cost.

    Each configuration is tracked ``cfg.sweep_repeats`` times (all configurations once, then
    again, so that a burst of load on the shared machine does not hit every repeat of one
    configuration). Per configuration: the median time per frame over the frames that did
    not run an (re-)initialisation, of the tracker (``track_ms``) and of its likelihood
    (``likelihood_ms``), the lowest over the repeats (the least disturbed); the means are
    kept beside them. A seeded run repeats exactly, so the accuracy is that of every repeat.
    Fits:

    * ``particles_points``: ``track_ms = a + b * particles * points`` (points = the thinned
      cloud per frame, the brief's model);
    * ``three_term``: ``track_ms = a + b * particles * points + c * particles`` (per-particle
      host work that does not depend on the points: kinematics, resampling, transforms);
    * ``likelihood_evaluations``: ``likelihood_ms = a + b * evaluations`` with the point-part
      evaluations the likelihood really did (torso subset, limb neighbourhoods, parts scored).
    """
    recs = {
        cams: ensure_recording(cfg.out, motion, cams, cfg.sweep_seconds, cfg.seed)
        for cams in cfg.sweep_cameras
    }
    runs: dict[tuple[int, int], list[dict]] = {}
    repeats = max(1, cfg.sweep_repeats)
    for rep in range(repeats):
        for cams in cfg.sweep_cameras:
            for m in cfg.sweep_particles:
                progress(f"sweep {rep + 1}/{repeats}: {cams} camera(s), {m} particles")
                r = track_run(
                    recs[cams],
                    particles=m,
                    seed=cfg.seed,
                    device=cfg.device,
                    poses_out=cfg.out / f"sweep_c{cams}_p{m}.jsonl",
                )
                runs.setdefault((cams, m), []).append(r)
    rows = []
    for (cams, m), rr in runs.items():
        r = rr[0]

        def lowest(key: str, stat: str, rr=rr) -> float | None:
            v = [x[key].get(stat) for x in rr if x[key].get(stat) is not None]
            return min(v) if v else None

        track = lowest("track_ms_tracking", "median")
        lik = lowest("likelihood_ms_tracking", "median")
        rows.append(
            {
                "cameras": int(cams),
                "particles": int(m),
                "repeats": len(rr),
                "frames": r["frames"],
                "tracking_frames": r["track_ms_tracking"].get("n", 0),
                "init_frames": r["init_frames"],
                "points": r["points_mean"],
                "cloud_points": r["cloud_points_mean"],
                "track_ms": track,
                "track_ms_each": [x["track_ms_tracking"].get("median") for x in rr],
                "track_ms_mean": lowest("track_ms_tracking", "mean"),
                "likelihood_ms": lik,
                "filter_rest_ms": None if track is None or lik is None else track - lik,
                "evaluations_per_frame": r["evaluations_per_tracking_frame"],
                "likelihood_evals_per_s": max(
                    (
                        x["likelihood_evals_per_s_tracking"]
                        for x in rr
                        if x["likelihood_evals_per_s_tracking"]
                    ),
                    default=None,
                ),
                "fps": max(x["fps"] for x in rr),
                "fps_tracking": max((x["fps_tracking"] for x in rr if x["fps_tracking"]), default=None),
                "accuracy": _short_acc(r["accuracy"]),
            }
        )
    ok = [x for x in rows if x["track_ms"] is not None and x["likelihood_ms"] is not None]
    fits: dict = {}
    if len(ok) >= 3:
        pn = [x["particles"] * x["points"] for x in ok]
        y = [x["track_ms"] for x in ok]
        fits["particles_points"] = fit_linear(pn, y)
        fits["three_term"] = fit_lstsq({"a": [1.0] * len(ok), "b": pn, "c": [x["particles"] for x in ok]}, y)
        fits["likelihood_evaluations"] = fit_linear(
            [x["evaluations_per_frame"] for x in ok], [x["likelihood_ms"] for x in ok]
        )
    return {"seconds": cfg.sweep_seconds, "motion": motion, "repeats": repeats, "rows": rows, "fits": fits}


def _short_acc(acc: dict) -> dict:
    return {k: acc[k] for k in ("mean_m", "mean_all_m", "lt_0.10_pct", "ge_0.20_pct", "lost_frames_pct")}


# ---------------------------------------------------------------------------------- the whole run
def run_benchmark(cfg: BenchConfig, progress: Callable[[str], None] = lambda s: None) -> dict:
    """Everything :class:`BenchConfig` asks for; returns the JSON-ready result."""
    cfg.out = Path(cfg.out)
    cfg.out.mkdir(parents=True, exist_ok=True)
    motion = cfg.resolved_motion()
    started = datetime.now(UTC)
    result: dict = {
        "schema": SCHEMA_ID,
        "date": started.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": cfg.command,
        "config": _config_dict(cfg, motion),
        "machine": machine_info(),
        "code": _code_version(),
        "load": {"before": _load()},
        "speed_probe_ms": {"before": machine_speed()},
        "skipped": [],
    }
    t_all = time.perf_counter()
    progress(f"recording: {motion}, 2 cameras, {cfg.seconds or 'full'} s")
    rec = ensure_recording(cfg.out, motion, 2, cfg.seconds, cfg.seed)
    runs = []
    for i in range(max(1, cfg.runs)):
        progress(f"end to end: run {i + 1}/{cfg.runs}")
        runs.append(
            track_run(
                rec,
                particles=cfg.particles,
                seed=cfg.seed,
                device=cfg.device,
                poses_out=cfg.out / f"e2e_run{i + 1}.jsonl",
            )
        )
    result["end_to_end"] = _summarise_runs(runs)
    result["load"]["after_end_to_end"] = _load()
    if cfg.compare:
        progress("OpenCL vs NumPy on one frame's work")
        result["likelihood_ratio"] = compare_likelihoods(
            rec,
            cfg.particles,
            cfg.seed,
            cfg.device,
            cfg.compare_frame,
            cfg.compare_repeats,
            cfg.compare_numpy_calls,
        )
    else:
        result["skipped"].append("likelihood_ratio")
    if cfg.latency:
        progress(f"latency: mdcad run for {cfg.latency_warmup + cfg.latency_seconds:g} s")
        result["latency"] = measure_latency(
            cfg.latency_seconds, cfg.latency_warmup, cfg.latency_start_timeout, config=cfg.run_config
        )
        if cfg.latency_replay:
            progress("latency: mdcad run replaying the end-to-end recording (no rendering in the daemon)")
            conf = replay_config(rec, cfg.out / "latency-replay.yaml")
            result["latency_replay"] = measure_latency(
                cfg.latency_seconds, cfg.latency_warmup, cfg.latency_start_timeout, config=conf
            )
            result["latency_replay"]["recording"] = str(rec)
    else:
        result["skipped"].append("latency")
    if cfg.sweep:
        result["sweep"] = sweep(cfg, motion, progress)
    else:
        result["skipped"].append("sweep")
    result["load"]["after"] = _load()
    result["speed_probe_ms"]["after"] = machine_speed()
    result["wall_s"] = time.perf_counter() - t_all
    result["targets"] = evaluate_targets(result)
    return result


def _config_dict(cfg: BenchConfig, motion: str) -> dict:
    d = asdict(cfg)
    d["out"] = str(cfg.out)
    d["run_config"] = None if cfg.run_config is None else str(cfg.run_config)
    d["motion"] = motion
    d["sweep_particles"] = list(cfg.sweep_particles)
    d["sweep_cameras"] = list(cfg.sweep_cameras)
    return d


def _summarise_runs(runs: list[dict]) -> dict:
    def spread(key: str) -> dict:
        return stats(r[key] for r in runs if r.get(key) is not None)

    return {
        "recording": runs[0]["recording"],
        "cameras": runs[0]["cameras"],
        "particles": runs[0]["particles"],
        "device": runs[0]["device"],
        "frames": runs[0]["frames"],
        "init_frames": [r["init_frames"] for r in runs],
        "fusion_overlapped": all(r.get("fusion_overlapped", False) for r in runs),
        "fps": spread("fps"),
        "fps_tracking": spread("fps_tracking"),
        "realtime_factor": spread("realtime_factor"),
        "fused_frames_per_capture_s": runs[0].get("fused_frames_per_capture_s"),
        "stages_ms": {k: stats(r["stages_ms"].get(k) for r in runs) for k in STAGES},
        "stages_ms_tracking": {
            k: stats((r["stages_ms_tracking"] or {}).get(k) for r in runs if r["stages_ms_tracking"])
            for k in STAGES
        },
        "points_mean": spread("points_mean"),
        "cloud_points_mean": spread("cloud_points_mean"),
        "cpu_cores": spread("cpu_cores"),
        "evaluations_per_frame": spread("evaluations_per_frame"),
        "evaluations_per_tracking_frame": spread("evaluations_per_tracking_frame"),
        "likelihood_evals_per_s": spread("likelihood_evals_per_s"),
        "likelihood_evals_per_s_tracking": spread("likelihood_evals_per_s_tracking"),
        "accuracy": runs[0]["accuracy"],
        "accuracy_runs": [_short_acc(r["accuracy"]) for r in runs],
        "runs": [{k: v for k, v in r.items() if k != "accuracy"} for r in runs],
    }


def evaluate_targets(result: dict) -> list[dict]:
    """Issue 6's targets, each met or not with the measurement that shows it."""
    out = []
    e2e = result.get("end_to_end")
    if e2e:
        fps = e2e["fps"].get("median")
        accs = e2e.get("accuracy_runs", [])
        acc_ok = bool(accs) and all(accuracy_met(a) for a in accs)
        out.append(
            {
                "target": f">= {TARGETS['fps']:g} frames/s end to end, 2 cameras, "
                f"{e2e['particles']} particles,"
                " accuracy bounds met",
                "measured": fps,
                "unit": "frames/s",
                "accuracy_met": acc_ok,
                "met": bool(fps is not None and fps >= TARGETS["fps"] and acc_ok),
            }
        )
    lr = result.get("likelihood_ratio")
    if lr and lr.get("ratio") is not None:
        out.append(
            {
                "target": f"OpenCL likelihood >= {TARGETS['opencl_over_numpy']:g}x the NumPy reference",
                "measured": lr["ratio"],
                "unit": "x",
                "met": lr["ratio"] >= TARGETS["opencl_over_numpy"],
            }
        )
    lat = result.get("latency")
    if lat and "error" not in lat:
        pd = lat.get("per_datagram") or {}
        client = lat.get("client") or {}
        status_p99 = ((lat.get("status") or {}).get("latency_ms") or {}).get("p99")
        if pd.get("p99_ms") is not None:
            p99, src = pd["p99_ms"], "the POSE per-datagram latency field"
        else:
            p99, src = (
                client.get("anchored_p99_ms"),
                "client receive times anchored at the daemon's STATUS p50",
            )
        out.append(
            {
                "target": f"p99 capture-to-datagram latency <= {TARGETS['latency_p99_ms']:g} ms",
                "measured": p99,
                "unit": "ms",
                "source": src,
                "status_p99_ms": status_p99,
                "met": p99 is not None and p99 <= TARGETS["latency_p99_ms"],
            }
        )
    return out


# ---------------------------------------------------------------------------------- output
def _f(v, fmt=".1f", none="n/a") -> str:
    return none if v is None else format(v, fmt)


def _latency_lines(lat: dict, title: str) -> list[str]:
    lines = ["", title]
    if "error" in lat:
        lines.append(f"  error: {lat['error']}")
        lines += [f"  | {x}" for x in lat.get("stderr_tail", [])]
    else:
        st = (lat.get("status") or {}).get("latency_ms") or {}
        c = lat.get("client") or {}
        lines.append(
            f"  {lat['poses']} poses in {lat['seconds']:g} s after {lat['warmup_s']:g} s warm-up "
            f"({_f(c.get('rate_hz'), '.1f')} poses/s, {c.get('seq_gaps')} frames dropped before "
            f"publishing, {_f(c.get('lost_pct'), '.0f')}% lost); "
            f"daemon CPU {_f(lat.get('daemon_cpu_cores'), '.2f')} cores"
        )
        status = lat.get("status") or {}
        span, l99 = status.get("group_span_ms") or {}, status.get("latency_p99_ms") or {}
        s99, sm = status.get("stage_p99_ms") or {}, status.get("stage_ms") or {}
        if span or l99:
            lines.append(
                f"  where a pose's age comes from (mean / p99, ms): waiting for a group's last camera "
                f"{_f(span.get('mean'))} / {_f(span.get('p99'))}; capture -> end of fuse "
                f"{_f(st.get('fuse'))} / {_f(l99.get('fuse'))}; tracker step {_f(sm.get('track'))} / "
                f"{_f(s99.get('track'))}; capture -> end of track {_f(st.get('track'))} / "
                f"{_f(l99.get('track'))}"
            )
        lines.append(
            f"  daemon STATUS: p50 {_f(st.get('p50'))} ms, p99 {_f(st.get('p99'))} ms; mean to end of "
            f"fuse {_f(st.get('fuse'))}, track {_f(st.get('track'))}, publish {_f(st.get('publish'))} ms"
            + {True: " (window includes the start-up)", False: " (window after the warm-up)"}.get(
                lat.get("status_window_includes_startup"), ""
            )
        )
        lines.append(
            f"  client: receive - capture around its median: p50 {_f(c.get('relative_p50_ms'))}, p99 "
            f"+{_f(c.get('relative_p99_ms'))} ms; anchored at STATUS p50: "
            f"p90 {_f(c.get('anchored_p90_ms'))}, p99 {_f(c.get('anchored_p99_ms'))} ms"
        )
        if lat.get("per_datagram"):
            pd = lat["per_datagram"]
            lines.append(f"  per datagram: p50 {pd['p50_ms']:.1f} ms, p99 {pd['p99_ms']:.1f} ms")
        lines.append(f"  SIGTERM -> exit {lat.get('exit_status')} in {_f(lat.get('stop_s'), '.2f')} s")
    return lines


def _speed_line(result: dict) -> str:
    sp = result.get("speed_probe_ms") or {}
    parts = [f"{k} {v['median']:.0f} ms" for k, v in sp.items() if isinstance(v, dict) and v.get("median")]
    return f"machine speed probe ({SPEED_PROBE}; lower is faster): " + (", ".join(parts) or "n/a")


def format_report(result: dict) -> str:
    """The result as a plain-text table (what ``mdcad bench`` prints)."""
    m = result["machine"]
    lines = [
        f"mdcad bench  {result['date']}  ({result.get('command') or 'mdcad bench'})",
        f"machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), {m['memory_gib']} GiB; "
        f"Python {m['python']}, numpy {m['numpy']}, pyopencl {m['pyopencl']}",
        f"OpenCL: {'; '.join(m['opencl_platforms'])}",
        f"load average (1/5/15 min) before {result['load'].get('before')}, "
        f"after {result['load'].get('after')}",
        _speed_line(result),
    ]
    e = result.get("end_to_end")
    if e:
        fps = e["fps"]
        acc = e["accuracy"]
        lines += [
            "",
            f"END TO END  (mdcad track loop; {Path(e['recording']).name}, {len(e['cameras'])} cameras, "
            f"{e['particles']} particles, {e['frames']} frames, {fps['n']} runs)",
            f"  device: {e['device']}",
            f"  frames/s: median {_f(fps.get('median'), '.2f')}  min {_f(fps.get('min'), '.2f')}  "
            f"max {_f(fps.get('max'), '.2f')}   (frames without initialisation: median "
            f"{_f(e['fps_tracking'].get('median'), '.2f')}); process CPU "
            f"{_f(e['cpu_cores'].get('median'), '.2f')} cores",
            f"  real time: median {_f(e['realtime_factor'].get('median'), '.2f')}x (capture seconds per "
            f"second; {_f(e['fused_frames_per_capture_s'], '.1f')} fused frames per capture second)",
            f"  ms per frame by stage, median over runs [min-max]; all {e['frames']} frames "
            "(what mdcad track "
            f"reports) and the frames without (re-)initialisation (init frames per run: {e['init_frames']})"
            + ("; fusion runs on its own thread beside the tracker, outside the loop's time:"
               if e.get("fusion_overlapped") else ":"),
        ]
        for k in STAGES:
            a, b = e["stages_ms"][k], e["stages_ms_tracking"].get(k, {})
            lines.append(
                f"    {k:<12}{_f(a.get('median'), '8.2f')}  "
                f"[{_f(a.get('min'), '.2f')}-{_f(a.get('max'), '.2f')}]"
                f"   {_f(b.get('median'), '8.2f')}  [{_f(b.get('min'), '.2f')}-{_f(b.get('max'), '.2f')}]"
            )
        ev = e["evaluations_per_tracking_frame"].get("median")
        rate = e["likelihood_evals_per_s_tracking"].get("median")
        lines.append(
            f"  likelihood work per tracking frame: {_f(ev and ev / 1e6, '.1f')} M point-part evaluations "
            f"on {_f(e['points_mean'].get('median'), '.0f')} points, {_f(rate and rate / 1e9, '.2f')} G/s "
            f"inside the tracker ({_f(rate and 100 * rate / CEILING_EVALS_PER_S, '.0f')}% of the "
            "3.1 G/s ceiling)"
        )
        lines.append(
            f"  accuracy (Table I, run 1): mean {_f(acc['mean_m'], '.3f')} m, "
            f"< 0.10 m {acc['lt_0.10_pct']:.1f}%,"
            f" >= 0.20 m {acc['ge_0.20_pct']:.1f}%, frames lost {acc['lost_frames_pct']:.1f}%"
        )
    lr = result.get("likelihood_ratio")
    if lr:
        lines += ["", "OPENCL vs NUMPY  (one tracked frame's likelihood calls, replayed on both)"]
        if "error" in lr:
            lines.append(f"  {lr['error']}")
        else:
            lines.append(
                f"  frame {lr['frame']}, {lr['frame_points']} points, {lr['calls']} evaluate calls "
                f"({lr['calls_on_numpy']} also on NumPy); device {lr['device']}"
            )
            lines.append(
                f"  {'parts':<16}{'m':>6}{'s':>6}{'OpenCL ms':>11}{'NumPy ms':>10}{'ratio':>8}"
                f"{'G eval/s':>10}{'diff nats':>11}"
            )
            for r in lr["rows"]:
                lines.append(
                    f"  {','.join(map(str, r['parts'])):<16}{r['particles']:>6}{r['points']:>6}"
                    f"{r['opencl_ms']:>11.3f}{_f(r.get('numpy_ms'), '.1f', '-'):>10}"
                    f"{_f(r.get('ratio'), '.0f', '-'):>7}x{_f(r['opencl_evals_per_s'] / 1e9, '.2f'):>10}"
                    f"{_f(r.get('max_abs_diff_nats'), '.2g', '-'):>11}"
                )
            per = ", ".join(
                f"{','.join(map(str, g['parts']))}: {g['opencl_ms']:.2f} ms "
                f"({_f(g['opencl_evals_per_s'] and g['opencl_evals_per_s'] / 1e9, '.2f')} G/s)"
                for g in lr.get("by_parts", [])
            )
            lines.append(f"  OpenCL per partition (sum of its calls): {per}")
            lines.append(
                f"  ratio NumPy/OpenCL over the compared calls: {_f(lr['ratio'], '.0f')}x; OpenCL "
                f"{_f(lr['opencl_ms_per_frame'], '.2f')} ms per frame of calls, "
                f"{_f(lr['opencl_evals_per_s'] and lr['opencl_evals_per_s'] / 1e9, '.2f')} G eval/s = "
                f"{_f(lr['ceiling_fraction'] and 100 * lr['ceiling_fraction'], '.0f')}% of the ceiling"
            )
    if result.get("latency"):
        lines += _latency_lines(
            result["latency"], "LATENCY  (mdcad run, simulated rig; capture host time -> datagram)"
        )
    if result.get("latency_replay"):
        lines += _latency_lines(
            result["latency_replay"],
            "LATENCY, REPLAY  (mdcad run playing the end-to-end recording in real time)",
        )
    sw = result.get("sweep")
    if sw:
        lines += [
            "",
            f"SWEEP  ({sw['motion']}, {sw['seconds']:g} s per recording; median ms per frame without "
            f"initialisation, lowest of {sw.get('repeats', 1)} repeats)",
            f"  {'cams':>4}{'m':>6}{'cloud':>7}{'points':>8}{'track ms':>10}{'lik ms':>8}{'rest ms':>9}"
            f"{'M eval':>8}"
            f"{'G/s':>6}{'mean m':>8}{'<0.10%':>8}{'>=0.20%':>8}",
        ]
        for r in sw["rows"]:
            a = r["accuracy"]
            lines.append(
                f"  {r['cameras']:>4}{r['particles']:>6}{r['cloud_points']:>7.0f}{r['points']:>8.0f}"
                f"{_f(r['track_ms']):>10}"
                f"{_f(r['likelihood_ms']):>8}{_f(r['filter_rest_ms']):>9}"
                f"{_f(r['evaluations_per_frame'] and r['evaluations_per_frame'] / 1e6, '.2f'):>8}"
                f"{_f(r['likelihood_evals_per_s'] and r['likelihood_evals_per_s'] / 1e9, '.2f'):>6}"
                f"{_f(a['mean_m'], '.3f'):>8}{a['lt_0.10_pct']:>8.1f}{a['ge_0.20_pct']:>8.1f}"
            )
        f = sw["fits"]
        if "particles_points" in f and "error" not in f["particles_points"]:
            p = f["particles_points"]
            lines.append(
                f"  fit track_ms = a + b*particles*points: a {p['a']:.2f} ms, b {p['b'] * 1e6:.3f} ms per "
                f"M particle-points, R^2 {p['r2']:.3f}; residuals "
                + " ".join(f"{100 * v:+.0f}%" for v in p["relative_residuals"])
            )
        if "three_term" in f and "error" not in f["three_term"]:
            c = f["three_term"]["coefficients"]
            lines.append(
                f"  fit + c*particles: a {c['a']:.2f} ms, b {c['b'] * 1e6:.3f} ms/M, "
                f"c {c['c'] * 1e3:.3f} ms per 1000 particles, R^2 {f['three_term']['r2']:.3f}"
            )
        if "likelihood_evaluations" in f and "error" not in f["likelihood_evaluations"]:
            q = f["likelihood_evaluations"]
            lines.append(
                f"  fit likelihood_ms = a + b*evaluations: a {q['a']:.2f} ms, b {q['b'] * 1e6:.3f} ms per "
                f"M evaluations (= {_f(1e-6 / q['b'] if q['b'] > 0 else None, '.2f')} G/s marginal), "
                f"R^2 {q['r2']:.3f}"
            )
    if result.get("targets"):
        lines += ["", "TARGETS"]
        for t in result["targets"]:
            extra = (
                ""
                if "accuracy_met" not in t
                else f", accuracy bounds {'met' if t['accuracy_met'] else 'NOT met'}"
            )
            lines.append(
                f"  {'met    ' if t['met'] else 'NOT MET'}  {t['target']}: {_f(t['measured'], '.1f')} "
                f"{t['unit']}{extra}"
            )
    if result.get("skipped"):
        lines.append(f"skipped: {', '.join(result['skipped'])}")
    lines.append(f"total {result.get('wall_s', 0):.0f} s")
    return "\n".join(lines)


def format_markdown(result: dict) -> str:
    """The main figures of a result as Markdown tables (for ``docs/benchmarks.md``)."""
    m = result["machine"]
    out = [
        f"Measured {result['date']} with `{result.get('command') or 'mdcad bench'}`"
        + (f" at commit {result['code']['commit']}" if result.get("code", {}).get("commit") else "")
        + f" on {m['cpu']} "
        f"({m['cores']} cores, {m['memory_gib']} GiB), {m['os']}, Python {m['python']}, numpy {m['numpy']}, "
        f"pyopencl {m['pyopencl']}; OpenCL: {'; '.join(m['opencl_platforms'])}. Load average (1/5/15 min) "
        f"before {result['load'].get('before')}, after {result['load'].get('after')}; "
        f"{result.get('wall_s', 0):.0f} s "
        f"in all. The {_speed_line(result)}.",
        "",
    ]
    e = result.get("end_to_end")
    if e:
        fps, ft, rt = e["fps"], e["fps_tracking"], e.get("realtime_factor", {})
        out += [
            f"**End to end** ({len(e['cameras'])} cameras, {e['particles']} particles, "
            f"{e['frames']} fused frames, "
            f"{fps['n']} runs, device `{e['device']}`):",
            "",
            "| | median | min | max |",
            "| --- | --- | --- | --- |",
            f"| frames/s (all frames, as `mdcad track` counts) | {_f(fps.get('median'), '.2f')} | "
            f"{_f(fps.get('min'), '.2f')} | {_f(fps.get('max'), '.2f')} |",
            f"| frames/s without (re-)initialisation frames | {_f(ft.get('median'), '.2f')} | "
            f"{_f(ft.get('min'), '.2f')} | {_f(ft.get('max'), '.2f')} |",
            f"| real-time factor (capture s per s) | {_f(rt.get('median'), '.2f')} | "
            f"{_f(rt.get('min'), '.2f')} | "
            f"{_f(rt.get('max'), '.2f')} |",
            f"| process CPU (cores) | {_f(e['cpu_cores'].get('median'), '.2f')} | "
            f"{_f(e['cpu_cores'].get('min'), '.2f')} "
            f"| {_f(e['cpu_cores'].get('max'), '.2f')} |",
            "",
            "| ms per frame | all frames, median [min-max] | without initialisation frames |",
            "| --- | --- | --- |",
        ]
        for k in STAGES:
            a, b = e["stages_ms"][k], e["stages_ms_tracking"].get(k, {})
            name = "fusion (own thread, overlapped)" if k == "fusion" and e.get("fusion_overlapped") else k
            out.append(
                f"| {name} | {_f(a.get('median'), '.2f')} "
                f"[{_f(a.get('min'), '.2f')}-{_f(a.get('max'), '.2f')}] | "
                f"{_f(b.get('median'), '.2f')} [{_f(b.get('min'), '.2f')}-{_f(b.get('max'), '.2f')}] |"
            )
        acc = e["accuracy"]
        ev = e["evaluations_per_tracking_frame"].get("median")
        rate = e["likelihood_evals_per_s_tracking"].get("median")
        out += [
            "",
            f"Likelihood work per tracking frame: {_f(ev and ev / 1e6, '.1f')} M point-part evaluations on "
            f"{_f(e['points_mean'].get('median'), '.0f')} points; {_f(rate and rate / 1e9, '.2f')} "
            "G/s inside the "
            f"tracker ({_f(rate and 100 * rate / CEILING_EVALS_PER_S, '.0f')} % of 3.1 G/s). "
            "Accuracy (Table I, "
            f"identical in every run: {all(a == e['accuracy_runs'][0] for a in e['accuracy_runs'])}): mean "
            f"{_f(acc['mean_m'], '.3f')} m, {acc['lt_0.10_pct']:.1f} % < 0.10 m, "
            f"{acc['ge_0.20_pct']:.1f} % >= 0.20 m, "
            f"{acc['lost_frames_pct']:.1f} % of frames lost.",
            "",
        ]
    lr = result.get("likelihood_ratio")
    if lr and "error" not in lr:
        out += [
            f"**OpenCL vs NumPy** (frame {lr['frame']}, {lr['frame_points']} points, {lr['calls']} "
            "evaluate calls, "
            f"{lr['calls_on_numpy']} on NumPy): ratio **{_f(lr['ratio'], '.0f')}x** (per call: median "
            f"{_f(lr['ratio_per_call'].get('median'), '.0f')}x, min "
            f"{_f(lr['ratio_per_call'].get('min'), '.0f')}x); "
            f"largest difference {_f(lr['max_abs_diff_nats'], '.2g')} nats.",
            "",
            "| partition parts | calls | points | OpenCL ms (sum) | NumPy ms (sum) | OpenCL G eval/s |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for g in lr.get("by_parts", []):
            out.append(
                f"| {','.join(map(str, g['parts']))} | {g['calls']} | {g['points']} | {g['opencl_ms']:.2f} | "
                f"{_f(g.get('numpy_ms'), '.0f')} | "
                f"{_f(g['opencl_evals_per_s'] and g['opencl_evals_per_s'] / 1e9, '.2f')} |"
            )
        out += [
            f"| all | {lr['calls']} | | {lr['opencl_ms_per_frame']:.2f} | {lr['numpy_ms_compared']:.0f} | "
            f"{_f(lr['opencl_evals_per_s'] and lr['opencl_evals_per_s'] / 1e9, '.2f')} "
            f"({_f(lr['ceiling_fraction'] and 100 * lr['ceiling_fraction'], '.0f')} % of 3.1 G/s) |",
            "",
        ]
    rows, ages = [], []
    for key, name in (("latency", "simulated rig"), ("latency_replay", "replaying the recording")):
        lat = result.get(key)
        if not lat or "error" in lat:
            continue
        st = (lat.get("status") or {}).get("latency_ms") or {}
        sm = (lat.get("status") or {}).get("stage_ms") or {}
        span = (lat.get("status") or {}).get("group_span_ms") or {}
        l99 = (lat.get("status") or {}).get("latency_p99_ms") or {}
        s99 = (lat.get("status") or {}).get("stage_p99_ms") or {}
        c = lat.get("client") or {}
        pd = lat.get("per_datagram") or {}
        ages.append(
            f"| {name} | {_f(span.get('mean'), '.0f')} / {_f(span.get('p99'), '.0f')} | "
            f"{_f(st.get('fuse'), '.0f')} / {_f(l99.get('fuse'), '.0f')} | "
            f"{_f(sm.get('track'), '.0f')} / {_f(s99.get('track'), '.0f')} | "
            f"{_f(st.get('track'), '.0f')} / {_f(l99.get('track'), '.0f')} | "
            f"{_f(st.get('publish'), '.0f')} / {_f(l99.get('publish'), '.0f')} |"
        )
        rows.append(
            f"| {name} | {lat['poses']} | {_f(c.get('rate_hz'), '.1f')} | {_f(c.get('lost_pct'), '.0f')} | "
            f"{_f(pd.get('p50_ms'), '.0f')} / {_f(pd.get('p99_ms'), '.0f')} | "
            f"{_f(st.get('p50'), '.0f')} / {_f(st.get('p99'), '.0f')} | {_f(st.get('fuse'), '.0f')} / "
            f"{_f(st.get('track'), '.0f')} / {_f(st.get('publish'), '.0f')} | "
            f"{_f(sm.get('fuse'), '.1f')} / {_f(sm.get('track'), '.1f')} / {_f(sm.get('publish'), '.1f')} | "
            f"{_f(c.get('relative_p90_ms'), '.0f')} / "
            f"{_f(c.get('relative_p99_ms'), '.0f')} | {_f(c.get('anchored_p99_ms'), '.0f')} | "
            f"{_f(lat.get('daemon_cpu_cores'), '.2f')} |"
        )
    if rows:
        lat = result.get("latency") or result.get("latency_replay")
        out += [
            f"**Latency of `mdcad run`** ({lat.get('seconds')} s window after "
            f"{lat.get('warmup_s')} s warm-up; ms):",
            "",
            "| daemon | poses | poses/s | lost % | per datagram p50 / p99 | STATUS p50 / p99 "
            "| STATUS mean to end of fuse / track / publish | STATUS stage ms fuse / track / publish "
            "| client p90 / p99 above its median | anchored p99 | daemon CPU (cores) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            *rows,
            "",
        ]
        if ages:
            out += [
                "Where a pose's age comes from (STATUS; mean / p99, ms): the wait for a group's last "
                "camera (the cameras run unsynchronised), capture to the end of fusion (that wait, the "
                "wait for the tracker to be free, fusion), the tracker's step, capture to the end of "
                "tracking and to the datagram sent:",
                "",
                "| daemon | group's last camera | to end of fuse | tracker step | to end of track "
                "| to datagram |",
                "| --- | --- | --- | --- | --- | --- |",
                *ages,
                "",
            ]
    sw = result.get("sweep")
    if sw:
        out += [
            f"**Sweep** ({sw['motion']}, {sw['seconds']:g} s recordings, lowest median of "
            f"{sw.get('repeats', 1)} "
            "repeats, frames without initialisation):",
            "",
            "| cameras | particles | cloud points | points | track ms | likelihood ms | rest ms | "
            "M evaluations "
            "| G eval/s | mean error m | < 0.10 m % | >= 0.20 m % |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in sw["rows"]:
            a = r["accuracy"]
            out.append(
                f"| {r['cameras']} | {r['particles']} | {r['cloud_points']:.0f} | {r['points']:.0f} | "
                f"{_f(r['track_ms'])} | {_f(r['likelihood_ms'])} | {_f(r['filter_rest_ms'])} | "
                f"{_f(r['evaluations_per_frame'] and r['evaluations_per_frame'] / 1e6, '.1f')} | "
                f"{_f(r['likelihood_evals_per_s'] and r['likelihood_evals_per_s'] / 1e9, '.2f')} | "
                f"{_f(a['mean_m'], '.3f')} | {a['lt_0.10_pct']:.1f} | {a['ge_0.20_pct']:.1f} |"
            )
        f = sw["fits"]
        out.append("")
        if "particles_points" in f and "error" not in f["particles_points"]:
            p = f["particles_points"]
            out.append(
                f"* `track_ms = a + b * particles * points`: a = {p['a']:.2f} ms, b = "
                f"{p['b'] * 1e6:.2f} ms per "
                f"M particle-points, R^2 = {p['r2']:.3f}; residuals "
                + ", ".join(f"{100 * v:+.0f} %" for v in p["relative_residuals"])
            )
        if "three_term" in f and "error" not in f["three_term"]:
            c = f["three_term"]["coefficients"]
            out.append(
                f"* `+ c * particles`: a = {c['a']:.2f} ms, b = {c['b'] * 1e6:.2f} ms per M, c = "
                f"{c['c'] * 1e3:.2f} ms "
                f"per 1000 particles, R^2 = {f['three_term']['r2']:.3f}; residuals "
                + ", ".join(f"{100 * v:+.0f} %" for v in f["three_term"]["relative_residuals"])
            )
        if "likelihood_evaluations" in f and "error" not in f["likelihood_evaluations"]:
            q = f["likelihood_evaluations"]
            out.append(
                f"* `likelihood_ms = a + b * evaluations`: a = {q['a']:.2f} ms, b = "
                f"{q['b'] * 1e6:.3f} ms per M "
                f"evaluations ({_f(1e-6 / q['b'] if q['b'] > 0 else None, '.2f')} G/s marginal), "
                f"R^2 = {q['r2']:.3f}"
            )
        out.append("")
    if result.get("targets"):
        out += ["**Targets**:", "", "| target | measured | met |", "| --- | --- | --- |"]
        for t in result["targets"]:
            extra = (
                ""
                if "accuracy_met" not in t
                else f" (accuracy bounds {'met' if t['accuracy_met'] else 'not met'})"
            )
            out.append(
                f"| {t['target']} | {_f(t['measured'], '.1f')} {t['unit']}{extra} | "
                f"{'yes' if t['met'] else '**no**'} |"
            )
    return "\n".join(out) + "\n"


def result_schema() -> dict:
    """JSON Schema (draft 2020-12) of the benchmark's JSON output (the parts readers rely on)."""
    num = {"type": "number"}
    spread = {
        "type": "object",
        "required": ["n"],
        "properties": {
            "n": {"type": "integer"},
            "median": num,
            "min": num,
            "max": num,
            "q1": num,
            "q3": num,
            "iqr": num,
        },
    }
    acc = {
        "type": "object",
        "required": ["mean_m", "lt_0.10_pct", "ge_0.20_pct", "lost_frames_pct"],
        "properties": {
            "mean_m": {"type": ["number", "null"]},
            "lt_0.10_pct": num,
            "ge_0.20_pct": num,
            "lost_frames_pct": num,
        },
    }
    stage_names = ["read", "fusion", "likelihood", "filter_rest", "publish", "other"]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "type": "object",
        "required": ["schema", "date", "machine", "load", "config", "end_to_end", "targets"],
        "properties": {
            "schema": {"const": SCHEMA_ID},
            "date": {"type": "string", "pattern": r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ$"},
            "machine": {"type": "object", "required": ["cpu", "cores", "python", "numpy", "pyopencl"]},
            "load": {"type": "object", "required": ["before", "after"]},
            "end_to_end": {
                "type": "object",
                "required": ["fps", "stages_ms", "device", "accuracy", "runs"],
                "properties": {
                    "fps": spread,
                    "accuracy": acc,
                    "runs": {"type": "array", "minItems": 1},
                    "stages_ms": {"type": "object", "required": stage_names, "additionalProperties": spread},
                },
            },
            "likelihood_ratio": {
                "type": "object",
                "anyOf": [
                    {"required": ["error"]},
                    {"required": ["ratio", "rows", "device", "max_abs_diff_nats"]},
                ],
            },
            "latency": {
                "type": "object",
                "anyOf": [{"required": ["error"]}, {"required": ["poses", "exit_status"]}],
            },
            "latency_replay": {
                "type": "object",
                "anyOf": [{"required": ["error"]}, {"required": ["poses", "exit_status"]}],
            },
            "sweep": {
                "type": "object",
                "required": ["rows", "fits"],
                "properties": {
                    "rows": {
                        "type": "array",
                        "items": {
                            "type": "object",
                            "required": ["cameras", "particles", "points", "track_ms", "accuracy"],
                            "properties": {"accuracy": acc},
                        },
                    }
                },
            },
            "targets": {
                "type": "array",
                "items": {"type": "object", "required": ["target", "measured", "met"]},
            },
        },
    }
