"""Writes mdcad's recording format v1 (``docs/recording-format.md``) with mdeval's own code,
so that ``mdcad track`` and ``mdcad eval`` read what mdeval renders:

``rig.yaml`` (the calibrated pinhole cameras; the format has no distortion fields),
``<cam>/depth.txt`` + ``<cam>/depth/NNNNNN.png`` (16-bit millimetres), ``subject.yaml``
(the body's true joint-to-joint lengths), ``groundtruth.csv`` (RW, LW, RA, LA) and
``simulation.yaml`` (how the world was made, true lenses included).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from mdeval.errors import EXIT_FAILED, EvalError

__all__ = ["RecordingWriter", "GT_COLUMNS", "SUBJECT_FIELDS", "read_groundtruth"]

MARKERS = ("RW", "LW", "RA", "LA")
GT_COLUMNS = ["t"] + [f"{m}_{a}" for m in MARKERS for a in "xyz"]
SUBJECT_FIELDS = (
    "height",
    "shoulder_width",
    "hip_width",
    "torso",
    "upper_arm",
    "lower_arm",
    "upper_leg",
    "lower_leg",
)


class RecordingWriter:
    def __init__(self, path: Path):
        self.path = Path(path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise EvalError(f"{self.path}: cannot create ({exc.strerror or exc})", EXIT_FAILED) from None
        self._index: dict[str, list[str]] = {}

    def write_rig(self, cameras) -> None:
        """``cameras``: (name, lens with fx fy cx cy width height, 4x4 camera -> world)."""
        doc = {"cameras": []}
        for name, lens, T in cameras:
            doc["cameras"].append({
                "name": name, "width": int(lens.width), "height": int(lens.height),
                "fx": float(lens.fx), "fy": float(lens.fy), "cx": float(lens.cx), "cy": float(lens.cy),
                "depth_scale": 0.001, "T_world_camera": [[float(v) for v in row] for row in np.asarray(T)],
            })  # fmt: skip
            (self.path / name / "depth").mkdir(parents=True, exist_ok=True)
            self._index[name] = []
        (self.path / "rig.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))

    def write_subject(self, dims: dict) -> None:
        data = {k: round(float(dims[k]), 4) for k in SUBJECT_FIELDS}
        (self.path / "subject.yaml").write_text(yaml.safe_dump({"subject": data}, sort_keys=False))

    def add_frame(self, cam: str, t: float, depth_mm: np.ndarray) -> None:
        n = len(self._index[cam])
        rel = f"depth/{n:06d}.png"
        ok, buf = cv2.imencode(
            ".png", np.ascontiguousarray(depth_mm, dtype=np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, 1]
        )
        if not ok:
            raise EvalError(f"{self.path / cam / rel}: PNG encoding failed", EXIT_FAILED)
        (self.path / cam / rel).write_bytes(buf.tobytes())
        self._index[cam].append(f"{float(t)!r} {rel}")

    def flush(self, cam: str) -> None:
        text = (
            f"# depth images of camera {cam} (recording format v1, written by mdeval)\n# timestamp filename\n"
        )
        (self.path / cam / "depth.txt").write_text(text + "\n".join(self._index[cam]) + "\n")

    def write_groundtruth(self, t: np.ndarray, markers: np.ndarray) -> None:
        rows = [",".join(GT_COLUMNS)]
        flat = np.asarray(markers, dtype=np.float64).reshape(len(t), 12)
        for ti, row in zip(t, flat, strict=True):
            rows.append(f"{ti:.6f}," + ",".join("nan" if not np.isfinite(v) else f"{v:.5f}" for v in row))
        (self.path / "groundtruth.csv").write_text("\n".join(rows) + "\n")

    def write_info(self, info: dict) -> None:
        (self.path / "simulation.yaml").write_text(yaml.safe_dump(_plain(info), sort_keys=False))


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def read_groundtruth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """mdeval's own reader of groundtruth.csv (round-trip tests, ``mdeval/views.py``)."""
    lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip()]
    if lines[0].split(",") != GT_COLUMNS:
        raise EvalError(f"{path}: header is not {','.join(GT_COLUMNS)}")
    a = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])
    return a[:, 0], a[:, 1:].reshape(-1, 4, 3)
