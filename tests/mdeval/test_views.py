"""mdeval/views.py: which cameras saw the markers, and the figures per class of samples."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from mdeval.runner import summarise, summary_markdown
from mdeval.views import CLASSES, class_figures, marker_views, read_samples, view_classes


def _camera(name, eye, k1=0.0):
    """A camera at ``eye`` looking at the origin (its z axis), its y axis pointing down."""
    eye = np.asarray(eye, float)
    z = -eye / np.linalg.norm(eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return {"name": name, "fx": 585.0, "fy": 585.0, "cx": 320.0, "cy": 240.0, "k1": k1, "k2": 0.0,
            "p1": 0.0, "p2": 0.0, "T_world_camera_true": T.tolist()}  # fmt: skip


def _world(tmp_path, rows):
    (tmp_path / "simulation.yaml").write_text(yaml.safe_dump(
        {"cameras_true": [_camera("k0", (0.0, -3.0, 0.0), k1=-0.1), _camera("k1", (0.0, 3.0, 0.0))]}))
    head = "t," + ",".join(f"{m}_{a}" for m in ("RW", "LW", "RA", "LA") for a in "xyz")
    lines = [head] + [f"{i / 30:.6f}," + ",".join(f"{v:.5f}" for v in np.asarray(r).reshape(-1))
                      for i, r in enumerate(rows)]  # fmt: skip
    (tmp_path / "groundtruth.csv").write_text("\n".join(lines) + "\n")
    return tmp_path


def test_classes_from_what_each_camera_sees(tmp_path):
    centre = np.zeros((4, 3)) + [[0.1, 0, 0.2], [-0.1, 0, 0.2], [0.1, 0, -0.5], [-0.1, 0, -0.5]]
    side = centre + [0.0, -1.5, 0.0]  # 1.5 m in front of k0, 4.5 m from k1: both see it
    beside_k1 = centre + [0.0, 2.6, 0.0]  # 0.4 m from k1 (nearer than its range), 5.6 m from k0
    one_out = centre.copy()
    one_out[3] = [0.0, 0.0, -9.0]  # the left ankle far below both views
    behind_both = np.zeros((4, 3)) + [9.0, 0.0, 0.0]  # off to the side of both
    _world(tmp_path, [centre, beside_k1, one_out, behind_both, side])
    names, seen = marker_views(tmp_path)
    assert names == ["k0", "k1"] and seen.shape == (5, 2, 4)
    assert seen[0].all()
    assert seen[1, 0].all() and not seen[1, 1].any()
    assert seen[2, :, :3].all() and not seen[2, :, 3].any()
    assert not seen[3].any()
    assert view_classes(seen).tolist() == [0, 1, 2, 3, 0]
    _, only_k1 = marker_views(tmp_path, ["k1"])
    assert view_classes(only_k1).tolist() == [0, 3, 2, 3, 0]  # k1 alone: the second sample unseen


def test_a_point_far_outside_the_lens_is_not_folded_back_in(tmp_path):
    # 80 degrees off k0's axis: the barrel distortion's polynomial would map it into the image
    far = np.zeros((4, 3)) + [3.0 * np.tan(np.radians(80.0)), 0.0, 0.0]
    _world(tmp_path, [far])
    _, seen = marker_views(tmp_path, ["k0"])
    assert not seen.any()


def test_class_figures_count_lost_as_beyond_and_mean_the_posed(tmp_path):
    errors = np.array([[0.05, 0.05, 0.05, 0.05], [0.3, np.nan, 0.05, 0.05], [np.nan] * 4])
    f = class_figures(errors, np.array([0, 0, 3]))
    assert f["all"]["samples"] == 2
    assert f["all"]["mean"] == pytest.approx(np.nanmean(errors[:2]), abs=1e-4)
    assert f["all"]["lt_0.10"] == pytest.approx(75.0) and f["all"]["ge_0.20"] == pytest.approx(25.0)
    assert f["all"]["lost_pct"] == pytest.approx(12.5)
    assert f["none"] == {"samples": 1, "mean": None, "lt_0.10": 0.0, "ge_0.20": 100.0, "lost_pct": 100.0}
    assert f["some"]["samples"] == 0 and f["some"]["mean"] is None
    p = tmp_path / "s.csv"
    p.write_text("t,RW,LW,RA,LA\n0.000000,0.0500,,0.0300,0.2000\n")
    t, e = read_samples(p)
    assert t.tolist() == [0.0] and np.isnan(e[0, 1]) and e[0, 3] == pytest.approx(0.2)


def test_summary_pools_the_classes_over_runs():
    def run(case, n_all, mean_all, n_none):
        empty = {"samples": 0, "mean": None, "lt_0.10": None, "ge_0.20": None, "lost_pct": None}
        views = {"all": {"samples": n_all, "mean": mean_all, "lt_0.10": 80.0, "ge_0.20": 10.0,
                         "lost_pct": 0.0},
                 "some": empty, "partly": empty,
                 "none": {"samples": n_none, "mean": None, "lt_0.10": 0.0, "ge_0.20": 100.0,
                          "lost_pct": 100.0}}
        return {"case": case, "config": "c2_given", "motion": "m", "tracker_seed": 1,
                "samples": n_all + n_none, "mean": mean_all, "mean_all": mean_all, "lt_0.10": 50.0,
                "ge_0.20": 10.0, "lost_pct": 0.0, "views": views}  # fmt: skip

    s = summarise([run("a", 30, 0.04, 10), run("b", 10, 0.08, 0)], {"part": "dev", "command": "x", "cases": 2,
                                                                      "seconds": 3})  # fmt: skip
    v = s["by_view"]["c2_given"]
    assert set(v) == set(CLASSES)
    assert v["all"]["samples"] == 40 and v["all"]["mean"] == pytest.approx(0.05)
    assert v["none"]["samples"] == 10 and v["none"]["lost_pct"] == pytest.approx(100.0)
    assert v["some"] == {"samples": 0}
    md = summary_markdown(s)
    assert "| c2_given | every camera | 80.0 | 0.050 | 80.0 | 10.0 | 0.0 |" in md
    assert "| c2_given | no camera | 20.0 |" in md
