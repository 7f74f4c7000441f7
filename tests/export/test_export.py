"""BVH export (round trip through a BVH parser and its FK) and preview rendering."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from mdcad.errors import RecordingError
from mdcad.export.bvh import BVH_JOINTS, BVH_TO_MDCAD, dof_to_channels, frame_timing, write_bvh
from mdcad.model.kinematics import JOINTS, LOWER, UPPER, forward_kinematics, rest_pose
from mdcad.model.subject import BodyDimensions
from mdcad.sim.bvh import bvh_world_positions, load_bvh

DIMS = BodyDimensions.standard(1.68)


def random_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 22)`` poses uniformly within the joint limits (position and heading free)."""
    lo = LOWER.copy()
    hi = UPPER.copy()
    lo[:3], hi[:3] = (-2.0, -2.0, 0.7), (2.0, 2.0, 1.1)
    lo[3], hi[3] = -np.pi, np.pi
    return lo + (hi - lo) * rng.random((n, 22))


@pytest.mark.parametrize("units", ["cm", "m"])
def test_bvh_round_trip_reproduces_forward_kinematics(tmp_path, units):
    rng = np.random.default_rng(5)
    poses = random_poses(200, rng)
    poses[0] = rest_pose()
    t = 10.0 + np.arange(200) / 30.0
    path = tmp_path / "motion.bvh"
    assert write_bvh(path, poses, DIMS, t, units=units) == 200
    clip = load_bvh(path)
    assert clip.frames == 200 and clip.frame_time == pytest.approx(1 / 30, abs=1e-6)
    pos = bvh_world_positions(clip, unit=1.0 / {"cm": 100.0, "m": 1.0}[units])
    ref = forward_kinematics(poses, DIMS).joints
    # yaw is unwrapped in the file, which changes no pose
    assert set(BVH_TO_MDCAD.values()) == set(JOINTS)
    for k, name in enumerate(clip.names):
        if name not in BVH_TO_MDCAD:
            continue
        j = JOINTS.index(BVH_TO_MDCAD[name])
        err = np.linalg.norm(pos[:, k] - ref[:, j], axis=-1)
        assert err.max() < 1e-3, f"{name}: {err.max() * 1000:.2f} mm"


def test_bvh_header_structure(tmp_path):
    path = tmp_path / "one.bvh"
    write_bvh(path, [(0.0, rest_pose())], DIMS)
    text = path.read_text()
    assert text.startswith("HIERARCHY\nROOT Hips\n")
    assert len(re.findall(r"^\s*JOINT ", text, re.M)) == len(BVH_JOINTS) - 1 == 14
    assert len(re.findall(r"^\s*End Site", text, re.M)) == 5
    chans = [int(m) for m in re.findall(r"CHANNELS (\d+)", text)]
    assert chans[0] == 6 and all(c == 3 for c in chans[1:]) and sum(chans) == 48
    assert "CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation" in text
    assert text.count("{") == text.count("}") == 20
    # End Sites only on leaf joints: each End Site block is followed by closing braces only
    for m in re.finditer(r"End Site\s*\{[^}]*\}", text):
        assert re.match(r"\s*\}", text[m.end() :]), "End Site on a joint with children"
    motion = text.split("MOTION\n")[1].splitlines()
    assert motion[0] == "Frames: 1" and motion[1] == "Frame Time: 0.033333"
    assert len(motion[2].split()) == 48
    # Y up, centimetres: the neck sits torso-length above the hips, along +Y
    m = re.search(r"JOINT Neck\s*\{\s*OFFSET ([-\d. ]+)", text)
    assert np.allclose([float(v) for v in m.group(1).split()], [0, DIMS.torso * 100, 0], atol=1e-4)


def test_channels_are_the_dofs():
    x = rest_pose()
    x[3:6] = np.deg2rad([30, 10, -5])
    x[6] = np.deg2rad(40)
    ch = dof_to_channels(x)[0]
    assert np.allclose(ch[:3], [x[1] * 100, x[2] * 100, x[0] * 100])  # X = y, Y = z, Z = x
    assert np.allclose(ch[3:6], [30, 10, -5])
    assert ch[12] == pytest.approx(-40)  # RightArm Xrotation = -flex (after Hips 6, Neck 3, Head 3)


def test_frame_time_from_timestamps_and_resampling(tmp_path):
    rng = np.random.default_rng(1)
    poses = random_poses(30, rng)
    poses[:, 3] = np.linspace(3.0, 3.5, 30)
    t = np.arange(30) / 15.0
    keep = np.r_[0:10, 12:30]  # two dropped frames
    path = tmp_path / "gap.bvh"
    n = write_bvh(path, [(t[i], poses[i]) for i in keep], DIMS)
    assert n == 30
    clip = load_bvh(path)
    assert clip.frame_time == pytest.approx(1 / 15, abs=1e-6)
    # frames of poses that were given are unchanged; the dropped ones are interpolated
    assert clip.motion[keep[-1], 3] == pytest.approx(np.degrees(poses[29, 3]), abs=1e-4)
    assert clip.motion[10, 3] == pytest.approx(
        np.degrees(poses[9, 3] + (poses[12, 3] - poses[9, 3]) / 3), abs=1e-4
    )
    ft, grid = frame_timing(np.array([0.0, 0.1, 0.2]))
    assert ft == pytest.approx(0.1) and len(grid) == 3


def test_bvh_bad_input(tmp_path):
    with pytest.raises(RecordingError, match="x.bvh.*no tracked poses"):
        write_bvh(tmp_path / "x.bvh", [], DIMS)
    with pytest.raises(ValueError, match="increase"):
        frame_timing(np.array([0.0, 0.0, 0.1]))
    # a repeated timestamp keeps the first pose; out-of-order poses are sorted
    x = np.zeros((3, 22))
    x[:, 5] = [0.1, 0.2, 0.3]
    assert write_bvh(tmp_path / "y.bvh", [(0.1, x[1]), (0.0, x[0]), (0.1, x[2])], DIMS) == 2
    assert load_bvh(tmp_path / "y.bvh").motion[:, 5] == pytest.approx(np.degrees([0.1, 0.2]))
    with pytest.raises(ValueError, match="22"):
        write_bvh(tmp_path / "x.bvh", np.zeros((3, 21)), DIMS, times=[0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match="units"):
        write_bvh(tmp_path / "x.bvh", np.zeros((1, 22)), DIMS, times=[0.0], units="mm")


# ----------------------------------------------------------------------------- preview

from mdcad.export.preview import Layout, part_surface_points, render_fit_png, render_preview  # noqa: E402
from mdcad.fusion.cloud import PointCloud  # noqa: E402
from mdcad.model.shape import ShapeModel  # noqa: E402
from mdcad.tracker.pose import PoseEstimate  # noqa: E402

SHAPE = ShapeModel.from_dimensions(DIMS)


def _frames(n: int, rng: np.random.Generator):
    """A subject walking along x: clouds sampled on the model's own surface, two cameras."""
    for k in range(n):
        x = rest_pose((0.02 * k, 0.0, 0.92), yaw=0.1 * k)
        fk = forward_kinematics(x, DIMS)
        pts = []
        for q in range(9):
            T = fk.transforms[0, q]
            pts.append(part_surface_points(SHAPE.parts[q], 8, 12) @ T[:3, :3].T + T[:3, 3])
        pts = np.concatenate(pts).astype(np.float32)
        ids = (rng.random(len(pts)) < 0.5).astype(np.uint8)
        cloud = PointCloud(pts, ids, t=k / 30.0, seq=k, cameras=("k0", "k1"))
        pose = PoseEstimate(
            seq=k, t=k / 30.0, lost=(k == 3), dof=x, joints=fk.joints[0], score=0.8, points=len(pts)
        )
        yield cloud, pose


def test_preview_mp4_reads_back(tmp_path):
    path = tmp_path / "preview.mp4"
    n = render_preview(_frames(12, np.random.default_rng(0)), path, DIMS, SHAPE)
    assert n == 12 and path.stat().st_size > 1000
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened()
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0, abs=0.5)  # from the timestamps
    frames = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames += 1
        assert img.shape[1::-1] == Layout().size
    cap.release()
    assert frames == 12


def test_preview_png_single_frame_and_contact_sheet(tmp_path):
    one = tmp_path / "one.png"
    assert render_preview(_frames(1, np.random.default_rng(0)), one, DIMS, SHAPE) == 1
    img = cv2.imread(str(one))
    assert img.shape[1::-1] == Layout().size
    sheet = tmp_path / "sheet.png"
    assert render_preview(_frames(30, np.random.default_rng(0)), sheet, DIMS, SHAPE) == 30
    img = cv2.imread(str(sheet))
    w, h = Layout().size
    assert img.shape == (3 * (h // 2), 4 * (w // 2), 3)  # 12 frames, 4 per row, half size


@pytest.mark.parametrize("height", [0.95, 3.2])
def test_model_pixels_are_where_the_model_is(tmp_path, height):
    """Probes on the torso, an arm and a leg are drawn in model colours in every view, also
    for a subject far above the floor (the views then move up with it)."""
    x = rest_pose((0.3, -0.2, height), yaw=0.4)
    x[11] = np.deg2rad(90)  # left arm out sideways
    fk = forward_kinematics(x, DIMS)
    path = tmp_path / "fit.png"
    size = render_fit_png(path, None, x, DIMS, SHAPE, title="fit")
    img = cv2.imread(str(path)).astype(int)
    assert img.shape[1::-1] == size
    layout = Layout(views=("front", "side", "top"))
    if height > 2:
        layout = Layout(views=("front", "side", "top"), floor_margin=-(fk.joints[0, :, 2].min() - 0.15))
    bg = np.array([28, 28, 28])
    centre = fk.joints[0, 0]
    # middle of the torso, of the left upper arm and of the right lower leg: model colours
    T = fk.transforms[0]
    probes = {
        "torso": T[0, :3, 3] + T[0, :3, 2] * DIMS.torso * 0.4,
        "lua": T[3, :3, 3] + T[3, :3, 2] * DIMS.upper_arm * 0.5,
        "rll": T[7, :3, 3] + T[7, :3, 2] * DIMS.lower_leg * 0.5,
    }
    for vi in range(3):
        for name, p in probes.items():
            u, v = np.rint(layout.to_pixels(vi, p[None], centre, x[3])[0]).astype(int)
            patch = img[v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3)
            assert np.abs(patch - bg).sum(axis=1).min() > 60, (layout.views[vi], name)
    # well away from the body (1 m to the subject's right, at shoulder height): background
    far = centre + np.array([np.sin(x[3]), -np.cos(x[3]), 0.0]) * 0.85 + [0, 0, 0.4]
    u, v = np.rint(layout.to_pixels(0, far[None], centre, x[3])[0]).astype(int)
    assert np.abs(img[v, u] - bg).sum() < 40


def test_preview_errors(tmp_path):
    with pytest.raises(RecordingError, match="mp4, .avi or .png"):
        render_preview([], tmp_path / "x.gif", DIMS)
    with pytest.raises(RecordingError, match="no frames"):
        render_preview([], tmp_path / "x.mp4", DIMS)
    with pytest.raises(RecordingError, match="directory"):
        render_preview([], tmp_path / "nodir" / "x.png", DIMS)


def test_track_exports(tmp_path):
    import argparse

    from mdcad.export import TrackExports, add_track_arguments

    p = argparse.ArgumentParser()
    add_track_arguments(p)
    args = p.parse_args(["--bvh", str(tmp_path / "m.bvh"), "--preview", str(tmp_path / "p.mp4")])
    ex = TrackExports.from_args(args)
    for k, (cloud, pose) in enumerate(_frames(8, np.random.default_rng(0))):
        # the subject becomes known at the third frame, as with estimated dimensions
        ex.add(cloud, pose, DIMS if k >= 2 else None, SHAPE if k >= 2 else None)
    counts = ex.close()
    # frame 3 is lost: left out of the BVH and interpolated over; the preview has all 8
    assert counts == {"bvh": 8, "preview": 8}
    clip = load_bvh(tmp_path / "m.bvh")
    assert clip.frames == 8 and clip.frame_time == pytest.approx(1 / 30, abs=1e-6)
    with pytest.raises(RecordingError, match="directory"):
        TrackExports(bvh=tmp_path / "no" / "m.bvh")
    with pytest.raises(RecordingError, match="body dimensions"):
        TrackExports(bvh=tmp_path / "n.bvh").close()
