"""Raw depth frames (``.u16``) into recordings: ``mdcad record OUT --from FRAME.u16``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mdcad.cli import main as cli
from mdcad.formats.raw import raw_camera
from mdcad.formats.v1 import Recording
from mdcad.geometry import KINECT_V1, Camera, look_at


def _write_raw(path, depth_mm):
    depth_mm.astype("<u2").tofile(path)
    return path


def test_a_raw_frame_becomes_a_recording_of_the_stated_camera(tmp_path, capsys):
    rng = np.random.default_rng(1)
    mm = rng.integers(0, 4000, (480, 640)).astype(np.uint16)
    src = _write_raw(tmp_path / "f.u16", mm)
    out = tmp_path / "rec"
    rc = cli(["record", str(out), "--from", str(src), "--frames", "4", "--camera-height", "1.2",
              "--camera-pitch", "10"])  # fmt: skip
    assert rc == 0 and "k0: 4 frames" in capsys.readouterr().out
    rec = Recording(out)
    assert [e.t for e in rec.frames["k0"]] == pytest.approx([0, 1 / 30, 2 / 30, 3 / 30])
    for i in range(4):
        assert np.array_equal(rec.read_depth("k0", i), mm)
    T = rec.camera("k0").T_world_camera
    assert T[:3, 3] == pytest.approx([0, 0, 1.2])
    axis = T[:3, 2]  # the optical axis: along +x, 10 degrees down
    assert axis == pytest.approx([math.cos(math.radians(10)), 0, -math.sin(math.radians(10))])
    assert T[:3, 0] == pytest.approx([0, -1, 0])  # image right is world -y
    cam = rec.camera("k0")
    assert (cam.fx, cam.cx, cam.cy) == (KINECT_V1["fx"], KINECT_V1["cx"], KINECT_V1["cy"])


def test_a_raw_frame_with_a_rig_file(tmp_path):
    from mdcad.formats.v1 import save_rig

    cam = Camera("front", 320, 240, 287.9, 287.9, 159.5, 119.5,
                 T_world_camera=look_at((2, 0, 1.0), (0, 0, 1.0)))  # fmt: skip
    save_rig(tmp_path / "rig.yaml", [cam])
    src = _write_raw(tmp_path / "f.u16", np.full((240, 320), 1500, np.uint16))
    assert cli(["record", str(tmp_path / "rec"), "--from", str(src), "--rig", str(tmp_path / "rig.yaml"),
                "--frames", "1"]) == 0  # fmt: skip
    rec = Recording(tmp_path / "rec")
    assert rec.camera("front").T_world_camera == pytest.approx(cam.T_world_camera)
    assert rec.read_depth("front", 0).shape == (240, 320)


@pytest.mark.parametrize(
    "size, extra, code, message",
    [
        (640 * 480 - 1, [], 1, "expected 614400"),
        (640 * 480, ["--camera-pitch", "95"], 2, "--camera-pitch"),
        (640 * 480, ["--camera-height", "nan"], 2, "--camera-height"),
        (640 * 480, ["--frames", "0"], 2, "--frames"),
    ],
)
def test_bad_raw_input_is_one_line_and_writes_nothing(tmp_path, capsys, size, extra, code, message):
    src = tmp_path / "f.u16"
    np.zeros(size, "<u2").tofile(src)
    out = tmp_path / "rec"
    try:
        rc = cli(["record", str(out), "--from", str(src), *extra])
    except SystemExit as exc:  # the parser's range checks
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert rc == code and message in err and len(err.splitlines()) == 1, err
    assert not out.exists() and not list(tmp_path.glob(".rec*"))


def test_a_raw_frame_needs_a_rig_of_one_camera(tmp_path, capsys):
    from mdcad.formats.v1 import save_rig

    save_rig(tmp_path / "rig.yaml", [raw_camera(1.5, 0, "a"), raw_camera(1.0, 0, "b")])
    src = _write_raw(tmp_path / "f.u16", np.zeros((480, 640), np.uint16))
    rc = cli(["record", str(tmp_path / "rec"), "--from", str(src), "--rig", str(tmp_path / "rig.yaml")])
    assert rc == 78 and "a rig of one camera, got 2" in capsys.readouterr().err
    assert not (tmp_path / "rec").exists()
