"""tools/breakdown.py: where an mdeval run's errors are, on a made-up world and poses whose
figures are known."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("breakdown_tool", ROOT / "tools" / "breakdown.py")
breakdown = importlib.util.module_from_spec(spec)
spec.loader.exec_module(breakdown)


def _camera(name, eye):
    """A camera at ``eye`` looking at the origin (its z axis), its y axis pointing down."""
    eye = np.asarray(eye, float)
    z = -eye / np.linalg.norm(eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return {"name": name, "fx": 585.0, "fy": 585.0, "cx": 320.0, "cy": 240.0, "k1": 0.0, "k2": 0.0,
            "p1": 0.0, "p2": 0.0, "T_world_camera_true": T.tolist()}  # fmt: skip


#: The four markers of a person at the origin facing +x (right side towards -y), z about 0.
BODY = np.array([[0.0, -0.25, 0.3], [0.0, 0.25, 0.3], [0.0, -0.1, -0.5], [0.0, 0.1, -0.5]])


def _pose(t, markers, turned=False, lost=False, pitch=0.0):
    m = np.asarray(markers, float)
    c = m.mean(axis=0)
    side = -1.0 if turned else 1.0  # the right hip on the subject's right (-y), or turned round
    dof = [0.0] * 22
    dof[4] = pitch
    p = {"class": "POSE", "t": t, "lost": lost, "markers": {k: m[i].tolist() for i, k in enumerate(breakdown.MARKERS)},
         "joints": {"rhip": [c[0], c[1] - 0.1 * side, 0.0], "lhip": [c[0], c[1] + 0.1 * side, 0.0]}, "dof": dof}
    if lost:
        p = {"class": "POSE", "t": t, "lost": True}
    return p


@pytest.fixture
def run_dir(tmp_path):
    w = tmp_path / "worlds" / "walk_w1_6s"
    w.mkdir(parents=True)
    (w / "simulation.yaml").write_text(yaml.safe_dump({"clothing": "skirt", "cameras_true": [
        _camera("k0", (0.0, -3.0, 0.0)), _camera("k1", (0.0, 3.0, 0.0))]}))  # fmt: skip
    rows = [BODY] * 4 + [BODY + [0.0, 2.6, 0.0]]  # four seen by both cameras at 3 m, one beside k1
    head = "t," + ",".join(f"{m}_{a}" for m in breakdown.MARKERS for a in "xyz")
    lines = [head] + [f"{i / 30:.6f}," + ",".join(f"{v:.5f}" for v in r.reshape(-1)) for i, r in enumerate(rows)]
    (w / "groundtruth.csv").write_text("\n".join(lines) + "\n")
    r = tmp_path / "runs" / "walk_w1_t1_6s__c2_given"
    r.mkdir(parents=True)
    poses = [_pose(0.0, BODY + 0.05),  # 0.087 m off on every marker (0.05 per axis)
             _pose(1 / 30, BODY, turned=True, pitch=-math.radians(30)),  # exact but turned round
             _pose(2 / 30, BODY + [2.0, 0.0, 0.0]),  # something 2 m away
             _pose(3 / 30, BODY, lost=True),
             _pose(4 / 30, BODY + [0.0, 2.6, 0.0])]
    (r / "poses.jsonl").write_text("\n".join(json.dumps(p) for p in poses) + "\n{\"class\": \"POSE\", \"t\"")
    return tmp_path


def test_pooled_figures_of_a_known_run(run_dir):
    b = breakdown.breakdown(run_dir)
    assert b["runs"] == 1 and b["posed_samples"] == 4  # the lost pose and the cut last line left out
    by = {(r["view"], r["kind"]): r for r in b["errors"]}
    assert by[("all", "gross")]["samples"] == 1 and by[("all", "gross")]["mean"] == pytest.approx(2.0)
    assert by[("all", "near")]["samples"] == 2
    assert by[("all", "near")]["mean"] == pytest.approx(math.sqrt(3) * 0.05 / 2, abs=1e-5)
    assert by[("some", "near")]["mean"] == pytest.approx(0.0, abs=1e-5)
    assert sum(r["error_share_pct"] for r in b["errors"]) == pytest.approx(100.0)
    assert by[("all", "gross")]["error_share_pct"] == pytest.approx(100 * 2.0 / (2.0 + math.sqrt(3) * 0.05), abs=1e-3)
    ranges = {(r["whole_in"], tuple(r["range_m"])): r for r in b["ranges"]}
    every = ranges[("every", (3.0, 3.5))]  # the markers' centre 3.0-3.04 m from each camera
    assert every["clothing"] == "dressed" and every["samples"] == 4
    assert every["lost_pct"] == pytest.approx(25.0) and every["lt_0.10"] == pytest.approx(50.0)
    one = ranges[("one", (5.0, 9.0))]  # 0.4 m from k1 (nearer than its range): k0's alone, 5.6 m away
    assert one["samples"] == 1 and one["lt_0.10"] == pytest.approx(100.0) and len(ranges) == 2
    assert b["heading"]["turned"]["samples"] == 1 and b["heading"]["turned"]["lean_back_pct"] == 100.0
    assert b["heading"]["right"]["samples"] == 2 and b["turned_pct"] == pytest.approx(100 / 3)
    md = breakdown.markdown(b)
    assert "| all | gross | 25.0 | 2.000 |" in md and "turned round 33.3 %" in md


def test_bad_input_is_one_line(tmp_path, capsys, run_dir):
    assert breakdown.main([str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("breakdown: no runs of c2_given") and "\n" not in err
    poses = run_dir / "runs" / "walk_w1_t1_6s__c2_given" / "poses.jsonl"
    good = poses.read_text()
    poses.write_text("not json\n" + good)  # a broken line that is not the last: no figures
    out = run_dir / "b.json"
    out.write_text("kept")
    assert breakdown.main([str(run_dir), "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "line 1: not JSON" in err and "\n" not in err and out.read_text() == "kept"
    poses.write_text(good)
    assert breakdown.main([str(run_dir), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["posed_samples"] == 4
    capsys.readouterr()
    (run_dir / "worlds" / "walk_w1_6s" / "simulation.yaml").write_text("clothing: none\n")
    assert breakdown.main([str(run_dir)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no true camera poses (cameras_true)" in err and "\n" not in err


def test_sides_swapped_scores_each_marker_pair_the_nearer_way_round(run_dir):
    """A pose with the wrists exactly where the other's are counts as exact in the sides figure
    (0.25 m apart on each side: 0.5 m off each as tracked), the others as tracked."""
    swapped = BODY[[1, 0, 2, 3]]
    poses = [_pose(0.0, BODY + 0.05), _pose(1 / 30, swapped), _pose(2 / 30, BODY + [2.0, 0.0, 0.0])]
    (run_dir / "runs" / "walk_w1_t1_6s__c2_given" / "poses.jsonl").write_text(
        "\n".join(json.dumps(p) for p in poses) + "\n")
    b = breakdown.breakdown(run_dir)
    near = math.sqrt(3) * 0.05
    assert b["mean"] == pytest.approx((near + 0.5 * 2 / 4 + 2.0) / 3, abs=1e-5)
    assert b["sides_swapped_mean"] == pytest.approx((near + 0.0 + 2.0) / 3, abs=1e-5)
    assert "with each marker pair scored the nearer way round" in breakdown.markdown(b)


def test_samples_are_pooled_by_their_time_since_the_start(tmp_path):
    """One sample in each bin of ``SINCE_START`` (0, 0.6, 1.5, 3 and 5 s): a pose 2 m off in the
    first half second, one lost at 0.6 s, the rest exact but one 0.087 m off at 3 s; the shares
    of the error sum are each bin's sum over the whole sum."""
    w = tmp_path / "worlds" / "walk_w1_6s"
    w.mkdir(parents=True)
    (w / "simulation.yaml").write_text(yaml.safe_dump({"clothing": "none", "cameras_true": [
        _camera("k0", (0.0, -3.0, 0.0)), _camera("k1", (0.0, 3.0, 0.0))]}))  # fmt: skip
    times = [0.0, 0.6, 1.5, 3.0, 5.0]
    head = "t," + ",".join(f"{m}_{a}" for m in breakdown.MARKERS for a in "xyz")
    rows = [f"{t:.6f}," + ",".join(f"{v:.5f}" for v in BODY.reshape(-1)) for t in times]
    (w / "groundtruth.csv").write_text("\n".join([head] + rows) + "\n")
    r = tmp_path / "runs" / "walk_w1_t1_6s__c2_given"
    r.mkdir(parents=True)
    poses = [_pose(0.0, BODY + [2.0, 0.0, 0.0]), _pose(0.6, BODY, lost=True), _pose(1.5, BODY),
             _pose(3.0, BODY + 0.05), _pose(5.0, BODY)]
    (r / "poses.jsonl").write_text("\n".join(json.dumps(p) for p in poses) + "\n")
    b = breakdown.breakdown(tmp_path)
    rows = {tuple(x["since_s"]): x for x in b["since_start"]}
    assert list(rows) == list(zip(breakdown.SINCE_START[:-1], breakdown.SINCE_START[1:]))
    near = math.sqrt(3) * 0.05
    assert rows[(0.0, 0.5)]["mean"] == pytest.approx(2.0)
    assert rows[(0.0, 0.5)]["error_share_pct"] == pytest.approx(100 * 2.0 / (2.0 + near), abs=1e-3)
    assert rows[(0.5, 1.0)]["lost_pct"] == 100.0 and rows[(0.5, 1.0)]["mean"] is None
    assert rows[(2.0, 4.0)]["mean"] == pytest.approx(near, abs=1e-5)
    assert rows[(4.0, float("inf"))]["mean"] == pytest.approx(0.0, abs=1e-5)
    assert all(x["samples"] == 1 for x in rows.values())
    md = breakdown.markdown(b)
    assert "| 0-0.5 | 1 | 0.0 | 2.000 |" in md and "| 0.5-1 | 1 | 100.0 | - | 0.0 |" in md
