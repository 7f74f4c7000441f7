"""The real Kinect v1 frames in ../shared/data/kinect/: point clouds and the disparity step that
the simulator reproduces (skipped when ../shared is absent)."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.geometry import KINECT_V1, Camera

QUANT = 0.00289  # depth step dz = 0.00289 z^2, i.e. a step of 0.00289 1/m in inverse depth


def skeltrack_frames(shared_data):
    files = sorted((shared_data / "kinect").glob("skeltrack-depth-data-*.u16"))
    if not files:
        pytest.skip(f"no skeltrack .u16 frames in {shared_data / 'kinect'}")
    assert len(files) == 6
    out = []
    for f in files:
        raw = np.fromfile(f, dtype="<u2")
        assert raw.size == 640 * 480, f
        out.append((f.name, raw.reshape(480, 640)))
    return out


def test_real_frames_load_into_plausible_point_clouds(shared_data):
    cam = Camera("kinect", **KINECT_V1)
    for name, mm in skeltrack_frames(shared_data):
        pts, pix = cam.depth_to_points(mm.astype(np.float32) / 1000.0)
        assert len(pts) > 20_000, name
        ext = np.ptp(pts, axis=0)
        assert ext[0] < 1.5 and ext[1] < 1.5, (name, ext)  # an upper body, arms included
        assert 0.6 < pts[:, 2].min() and pts[:, 2].max() < 2.2, name
        # back-projection and projection agree on the real frames too
        assert np.allclose(cam.project(pts[:500]), pix[:500], atol=1e-3)


def test_real_depth_step_is_the_kinect_disparity_step(shared_data):
    ratios = []
    for name, mm in skeltrack_frames(shared_data):
        levels = np.unique(mm[mm > 0]).astype(np.float64) / 1000.0
        # neighbouring depth levels are one disparity step apart: d(1/z) = QUANT
        dw = -np.diff(1.0 / levels)
        assert np.median(dw) == pytest.approx(QUANT, rel=0.05), name
        dz = np.diff(levels)
        ratios.append(np.median(dz[levels[1:] > 1.0] / (QUANT * levels[1:][levels[1:] > 1.0] ** 2)))
    assert np.allclose(ratios, 1.0, atol=0.1)


def test_simulated_and_real_frames_share_the_step(shared_data, sim_recording):
    from mdcad.formats.v1 import Recording

    real = [
        np.median(-np.diff(1.0 / (np.unique(mm[mm > 0]) / 1000.0))) for _, mm in skeltrack_frames(shared_data)
    ]
    rec = Recording(sim_recording)
    d = rec.read_depth("k0", 0)
    lab = rec.read_labels("k0", 0)
    sim = np.unique(d[(lab > 0) & (d > 0)]).astype(np.float64) / 1000.0  # the simulated person
    step_sim = np.median(-np.diff(1.0 / sim))
    assert step_sim == pytest.approx(np.median(real), rel=0.1)
