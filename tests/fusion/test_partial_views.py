"""Partial views: people whose lower body the view cuts off (the image's edge, a desk in front), through
segmentation and through `mdcad track` (the legs reported unseen)."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.cli import main as cli
from mdcad.formats.raw import raw_camera
from mdcad.fusion.fusion import Fusion, FusionConfig
from mdcad.geometry import KINECT_V1, Camera, look_at

# ------------------------------------------------------------------ a tiny box scene


def box_depth(cam: Camera, boxes) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast axis-aligned boxes ``[(lo (3,), hi (3,), label)]``: depth ``(h, w)`` metres
    (0 = nothing) and the label of the nearest box per pixel (0 where none)."""
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    ray = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(u.shape)], -1)
    R, o = cam.T_world_camera[:3, :3], cam.T_world_camera[:3, 3]
    d = ray @ R.T  # world direction per metre of camera depth
    best = np.full(u.shape, np.inf)
    label = np.zeros(u.shape, np.uint8)
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi, lab in boxes:
            t0 = (np.asarray(lo) - o) / d
            t1 = (np.asarray(hi) - o) / d
            near = np.nanmax(np.minimum(t0, t1), -1)
            far = np.nanmin(np.maximum(t0, t1), -1)
            hit = (far >= near) & (near > 0)
            closer = hit & (near < best)
            best = np.where(closer, near, best)
            label[closer] = lab
    return np.where(np.isfinite(best), best, 0.0).astype(np.float32), label


def upper_body(x: float, y: float = 0.0, bottom: float = 0.0):
    """Boxes of a standing person facing -x at (x, y): legs (when ``bottom`` is below the hips),
    trunk, arms, head; label 1."""
    parts = [((x - 0.12, y - 0.18, max(bottom, 0.85)), (x + 0.12, y + 0.18, 1.45), 1),  # trunk
             ((x - 0.05, y - 0.27, 0.85), (x + 0.05, y - 0.19, 1.42), 1),  # right arm
             ((x - 0.05, y + 0.19, 0.85), (x + 0.05, y + 0.27, 1.42), 1),  # left arm
             ((x - 0.10, y - 0.08, 1.46), (x + 0.10, y + 0.08, 1.72), 1)]  # head
    if bottom < 0.85:
        parts += [((x - 0.07, y - 0.16, bottom), (x + 0.07, y - 0.02, 0.86), 1),
                  ((x - 0.07, y + 0.02, bottom), (x + 0.07, y + 0.16, 0.86), 1)]  # fmt: skip
    return parts


def close_camera(height=1.3):
    """A Kinect v1 at (0, 0, height) looking along +x (horizontal)."""
    return raw_camera(height, 0.0)


# ------------------------------------------------------------------ fusion: cut-off people


def test_an_upper_body_cut_by_the_image_edge_is_the_person():
    cam = close_camera()
    depth, _ = box_depth(cam, upper_body(1.1, bottom=0.05))  # the legs go below the image
    cloud = Fusion([cam]).fuse({"k0": depth})
    assert cloud.points[:, 2].min() > 0.7  # the view ends above person_max_bottom...
    assert len(cloud) > 1000 and cloud.extra["cut_people"] == 1  # ...and it is the person
    assert cloud.points[:, 2].max() == pytest.approx(1.72, abs=0.02)
    off = Fusion([cam], FusionConfig(person_cut_view=False)).fuse({"k0": depth})
    assert len(off) == 0  # the switch: without it the person is not person-shaped


def test_a_torso_fully_in_view_that_ends_in_mid_air_is_no_person():
    cam = Camera("k0", T_world_camera=look_at((0, 0, 1.3), (3.0, 0, 1.3)), **KINECT_V1)
    depth, _ = box_depth(cam, upper_body(3.0, bottom=1.0))  # nothing below it, all of it in view
    cloud = Fusion([cam]).fuse({"k0": depth})
    assert len(cloud) == 0 and cloud.extra["cut_people"] == 0


def test_a_person_seated_behind_a_desk_is_the_person_and_the_desk_is_not():
    cam = Camera("k0", T_world_camera=look_at((0, 0, 1.4), (2.2, 0, 1.0)), **KINECT_V1)
    desk = [((1.3, -0.7, 0.75), (2.0, 0.7, 0.80), 2),  # the top
            ((1.3, -0.7, 0.05), (1.32, 0.7, 0.75), 2)]  # the front panel
    person = upper_body(2.25, bottom=0.45)  # seated: the trunk starts at the seat, legs hidden
    depth, label = box_depth(cam, desk + person)
    assert np.any(label == 2) and np.any(label == 1)
    cloud = Fusion([cam]).fuse({"k0": depth}, return_pixels=True)
    assert cloud.extra["cut_people"] == 1
    pix = cloud.extra["pixels"]
    assert np.all(label[pix[:, 1], pix[:, 0]] == 1)  # not a point of the desk
    assert np.sum(label[::4, ::4] == 1) * 0.95 < len(cloud)
    off = Fusion([cam], FusionConfig(person_cut_view=False)).fuse({"k0": depth})
    assert len(off) == 0


def test_a_whole_person_behind_does_not_capture_the_near_upper_body():
    cam = close_camera()
    scene = upper_body(1.1, bottom=0.05) + upper_body(3.6, y=0.9, bottom=0.0)  # the second whole, in view
    depth, _ = box_depth(cam, scene)
    fusion = Fusion([cam], FusionConfig(max_people=2))
    for _ in range(3):  # also while following the chosen one
        cloud = fusion.fuse({"k0": depth})
        assert len(cloud) > 1000
        assert cloud.points[:, 0].max() < 1.5  # only the near person's points
        assert len(cloud.extra["people"]) == 2  # both are people; the near one is the larger


def test_fusion_config_rejects_bad_cut_settings():
    with pytest.raises(ValueError, match="fusion.person_cut_view"):
        FusionConfig(person_cut_view="yes")
    with pytest.raises(ValueError, match="fusion.person_cut_min_extent"):
        FusionConfig(person_cut_min_extent=-1.0)


def test_the_simulator_draws_a_limb_whose_end_is_out_of_the_image():
    """A thigh whose knee is below a close camera's view is still drawn down to the image's edge."""
    from mdcad.sim.rig import SimulatedRig

    cam = Camera("k0", T_world_camera=look_at((-1.6, 0, 1.35), (0, 0, 1.35)), **KINECT_V1)
    rig = SimulatedRig([cam], "stand", seed=0)
    _, labels = rig.render("k0", 0.0)
    assert labels[-1].sum() > 40  # both thighs cross the bottom row
    assert labels[0].sum() == 0  # the head is in view, below the top row
# ------------------------------------------------------------------ through mdcad track


def _partial_views():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "tools" / "partial_views.py"
    spec = importlib.util.spec_from_file_location("partial_views", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["desk", "close"])
def test_a_partial_view_is_tracked_and_its_legs_reported_unseen(tmp_path, kind):
    """Seated behind a desk (legs hidden; a second person walks by behind it) or standing 1.8 m
    from one camera (the view ends at the thighs): `mdcad track` follows the arms and lists the
    ankles unseen; the heading faces the camera (the wrists are not swapped)."""
    pv = _partial_views()
    rec = pv.make(kind, tmp_path / kind, seconds=2.0, seed=1, motion="procedural-wave", behind=kind == "desk",
                  distance=1.8)  # fmt: skip
    out = tmp_path / "poses.jsonl"
    assert cli(["track", str(rec), "--out", str(out), "--seed", "1", "--quiet"]) == 0
    r = pv.score(rec, out)
    assert r["lost"] <= 3, r  # at most the first frames, before the track is confirmed
    assert r["wrist_mean"] < 0.06 and r["wrist_p90"] < 0.10, r
    assert r["ankles_unseen"] >= 0.7 and r["wrists_unseen"] == 0.0, r
