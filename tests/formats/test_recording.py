import numpy as np
import pytest

from mdcad.errors import ConfigError, RecordingError
from mdcad.formats.v1 import Recording, RecordingWriter, load_rig
from mdcad.geometry import KINECT_V1, Camera, look_at
from mdcad.model import BodyDimensions


def make_rec(tmp_path, frames=3):
    rng = np.random.default_rng(5)
    cams = [Camera("k0", T_world_camera=look_at([3, 0, 2], [0, 0, 1]), **KINECT_V1),
            Camera("k1", T_world_camera=look_at([-3, 0, 2], [0, 0, 1]), **KINECT_V1)]  # fmt: skip
    subject = BodyDimensions.standard(1.71)
    w = RecordingWriter(tmp_path / "rec", cams, subject=subject)
    depths = {}
    for c in cams:
        for i in range(frames):
            d = rng.integers(0, 8000, (480, 640), dtype=np.uint16)
            depths[c.name, i] = d
            w.add_frame(c.name, i / 30 + (0.011 if c.name == "k1" else 0.0), d)
    t = np.arange(frames) / 30
    markers = rng.normal(size=(frames, 4, 3))
    w.set_groundtruth(t, markers)
    w.close()
    return tmp_path / "rec", cams, subject, depths, t, markers


def test_round_trip_is_identical(tmp_path):
    path, cams, subject, depths, t, markers = make_rec(tmp_path)
    rec = Recording(path)
    assert [c.name for c in rec.cameras] == ["k0", "k1"]
    for a, b in zip(rec.cameras, cams, strict=True):
        np.testing.assert_allclose(a.T_world_camera, b.T_world_camera, atol=1e-12)
        assert (a.fx, a.cx, a.width) == (b.fx, b.cx, b.width)
    for (cam, i), d in depths.items():
        np.testing.assert_array_equal(rec.read_depth(cam, i), d)
    assert rec.frames["k1"][1].t == 1 / 30 + 0.011
    assert rec.subject == BodyDimensions.from_mapping({k: round(v, 4) for k, v in subject.as_dict().items()})
    np.testing.assert_allclose(rec.groundtruth.t, t, atol=1e-6)
    np.testing.assert_allclose(rec.groundtruth.markers, markers, atol=1e-5)


def test_corrupt_png_is_named(tmp_path):
    path, *_ = make_rec(tmp_path, frames=2)
    f = path / "k0" / "depth" / "000001.png"
    f.write_bytes(f.read_bytes()[:100])
    rec = Recording(path)
    with pytest.raises(RecordingError, match="000001.png.*(corrupt|truncated)"):
        rec.read_depth("k0", 1)
    f.write_bytes(b"hello")
    with pytest.raises(RecordingError, match="not a PNG"):
        rec.read_depth("k0", 1)


def test_bad_rig_fields_are_named(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text("cameras: [{name: k0, width: 640, height: 480, fx: 575, fy: 575, cx: 320, cy: 240,"
                 " T_world_camera: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], colour: red}]\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"rig.yaml: cameras\[0\].colour: unknown field"):
        load_rig(p)
    p.write_text("cameras: [{name: k0, width: 640, height: 480, fx: fast, fy: 575, cx: 320, cy: 240,"
                 " T_world_camera: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"cameras\[0\].fx: expected a number"):
        load_rig(p)
    p.write_text("cameras: [{name: k0, width: 640, height: 480, fx: 5, fy: 575, cx: 320, cy: 240,"
                 " T_world_camera: [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]\n")  # fmt: skip
    with pytest.raises(ConfigError, match="not a proper rotation"):
        load_rig(p)
    p.write_text("cameras: [oops\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_rig(p)


def test_bad_subject_and_index(tmp_path):
    path, *_ = make_rec(tmp_path, frames=1)
    (path / "subject.yaml").write_text("subject: {height: 1.7, wingspan: 2}\n")
    with pytest.raises(ConfigError, match="subject.wingspan: unknown field"):
        Recording(path)
    (path / "subject.yaml").write_text("subject: {height: 1.7, torso: tall}\n")
    with pytest.raises(ConfigError, match="subject.torso: expected a number"):
        Recording(path)
    (path / "subject.yaml").unlink()
    (path / "k0" / "depth.txt").write_text("0.1 depth/000000.png\n0.05 depth/000000.png\n")
    with pytest.raises(RecordingError, match="backwards"):
        Recording(path)
    (path / "k0" / "depth.txt").write_text("0.1 ../../etc/passwd\n")
    with pytest.raises(RecordingError, match="inside the recording"):
        Recording(path)
