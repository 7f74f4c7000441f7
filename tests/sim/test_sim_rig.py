"""The simulated rig: camera layout, unsynchronised clocks, the recording it writes, the CLI."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from mdcad.cli import main
from mdcad.errors import ConfigError
from mdcad.formats.v1 import Recording, load_rig, save_rig
from mdcad.geometry import KINECT_V1, Camera, look_at
from mdcad.sim import SimulatedRig, rig_cameras, simulate


def test_two_cameras_in_opposite_corners_face_each_other_and_the_centre():
    cams, room = rig_cameras(2)
    assert [c.name for c in cams] == ["k0", "k1"]
    for c in cams:
        for k, v in KINECT_V1.items():
            assert getattr(c, k) == v
        p = c.position
        assert 1.2 <= p[2] <= 2.0
        assert abs(abs(p[0]) - abs(p[1])) < 1e-9 and room.half - 1.0 < abs(p[0]) < room.half  # a corner
        axis = c.T_world_camera[:3, 2]
        to_centre = (np.array([0.0, 0.0, 0.9]) - p) / np.linalg.norm(np.array([0.0, 0.0, 0.9]) - p)
        assert axis @ to_centre > 0.99
    assert np.allclose(cams[0].position[:2], -cams[1].position[:2])


def test_n_cameras_are_spread_around_inside_the_room():
    cams, room = rig_cameras(5)
    ang = np.sort(np.mod([np.arctan2(c.position[1], c.position[0]) for c in cams], 2 * np.pi))
    assert np.allclose(np.diff(ang), 2 * np.pi / 5)
    assert all(np.abs(c.position[:2]).max() < room.half for c in cams)
    with pytest.raises(ConfigError, match="cameras"):
        rig_cameras(0)


def test_camera_clocks_are_unsynchronised_30hz():
    rig = SimulatedRig(cameras=3, seed=2)
    k = np.arange(300)
    ts = {c.name: rig.frame_time(c.name, k) for c in rig.cameras}
    for t in ts.values():
        assert np.all(np.diff(t) > 0)
        assert np.median(np.diff(t)) == pytest.approx(1 / 30, rel=1e-3)
        assert 0 < np.std(np.diff(t)) < 0.003  # jitter
    phases = [ts[n][0] for n in ts]
    assert len({round(p, 4) for p in phases}) == 3
    assert np.array_equal(rig.frame_time("k1", k), SimulatedRig(cameras=3, seed=2).frame_time("k1", k))


def test_recording_reads_back_with_labels_subject_and_groundtruth(sim_recording):
    rec = Recording(sim_recording)
    rig = SimulatedRig(cameras=2, seed=0)
    assert [c.name for c in rec.cameras] == ["k0", "k1"]
    for c, rc in zip(rec.cameras, rig.cameras, strict=True):
        assert np.allclose(c.T_world_camera, rc.T_world_camera)
    # subject.yaml holds the simulated person's joint-centre dimensions
    for k, v in rig.subject.as_dict().items():
        assert getattr(rec.subject, k) == pytest.approx(v, abs=1e-4)
    # 30 Hz per camera, own timestamps, each frame with its label mask
    starts = []
    for cam in ("k0", "k1"):
        fr = rec.frames[cam]
        assert 34 <= len(fr) <= 37
        assert np.allclose(np.diff([f.t for f in fr]), 1 / 30, atol=0.006)
        starts.append(fr[0].t)
        for i in (0, len(fr) - 1):
            d = rec.read_depth(cam, i)
            lab = rec.read_labels(cam, i)
            assert d.dtype == np.uint16 and lab is not None and lab.shape == d.shape
            assert set(np.unique(lab)) <= {0, 1} and lab.sum() > 2000
            assert (d[lab > 0] > 0).all()
            assert 0.5 < (d > 0).mean() < 1.0  # floor and walls are in view, with holes
    assert abs(starts[0] - starts[1]) > 1e-3
    gt = rec.groundtruth
    # 30 Hz samples inside the 1.2 s recorded (t < 1.2 s: a sample at its end has no frame)
    assert np.allclose(gt.t, np.arange(len(gt.t)) / 30) and len(gt.t) == 36
    assert np.allclose(gt.markers, rig.groundtruth_at(gt.t), atol=2e-5)
    # ground truth and depth agree: the frame stored equals the rig's rendering at that time
    d0, l0 = rig.render_mm("k0", rec.frames["k0"][0].t)
    assert np.array_equal(rec.read_depth("k0", 0), d0) and np.array_equal(rec.read_labels("k0", 0), l0)


def test_real_step_on_the_simulated_room(sim_recording):
    rec = Recording(sim_recording)
    d = rec.read_depth_m("k1", 3)
    lev = np.unique(d[(d > 1.0) & (d < 4.0)]).astype(np.float64)
    dw = -np.diff(1.0 / lev)
    assert np.median(dw) == pytest.approx(0.00289, rel=0.1)


def test_same_seed_repeats_exactly_and_another_seed_differs(tmp_path):
    a = simulate(tmp_path / "a", cameras=1, seconds=0.2, seed=4)
    b = simulate(tmp_path / "b", cameras=1, seconds=0.2, seed=4)
    c = simulate(tmp_path / "c", cameras=1, seconds=0.2, seed=5)
    for name in ("rig.yaml", "subject.yaml", "groundtruth.csv", "k0/depth.txt", "k0/depth/000003.png",
                 "k0/labels/000003.png"):  # fmt: skip
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "subject.yaml").read_bytes() != (c / "subject.yaml").read_bytes()
    assert (a / "k0/depth/000003.png").read_bytes() != (c / "k0/depth/000003.png").read_bytes()


def test_person_stays_inside_every_view(sim_recording):
    rec = Recording(sim_recording)
    for cam in ("k0", "k1"):
        for i in range(0, len(rec.frames[cam]), 6):
            lab = rec.read_labels(cam, i)
            v, u = np.nonzero(lab)
            assert u.min() > 0 and u.max() < 639 and v.min() > 0 and v.max() < 479
            d = rec.read_depth_m(cam, i)[lab > 0]
            assert 1.5 < np.median(d) < 4.5


def test_cli_writes_a_recording_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "rec"
    assert main(["simulate", str(out), "--seconds", "0.2", "--cameras", "3", "--seed", "1", "--quiet"]) == 0
    rec = Recording(out)
    assert [c.name for c in rec.cameras] == ["k0", "k1", "k2"] and rec.groundtruth is not None
    assert main(["simulate", str(out), "--seconds", "0.2", "--quiet"]) == 78  # not empty
    assert "not an empty directory" in capsys.readouterr().err
    assert main(["simulate", str(tmp_path / "m"), "--motion", "moonwalk", "--quiet"]) == 78
    assert "unknown motion 'moonwalk'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # the parser refuses a value out of range: exit 2
        main(["simulate", str(tmp_path / "s"), "--seconds", "-1", "--quiet"])
    assert e.value.code == 2 and "--seconds: must be > 0" in capsys.readouterr().err
    for flag, value in (("--height", "2.9"), ("--girth", "1.2,x"), ("--girth", "1,2,3"), ("--girth", "0.2")):
        with pytest.raises(SystemExit) as e:
            main(["simulate", str(tmp_path / "b"), "--seconds", "0.2", flag, value, "--quiet"])
        assert e.value.code == 2 and flag in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    assert main(["simulate", str(tmp_path / "b"), "--seconds", "0.2", "--height", "1.3", "--girth", "1.3,0.9",
                 "--quiet"]) == 0  # fmt: skip
    assert Recording(tmp_path / "b").subject.height == 1.3
    sim = yaml.safe_load((tmp_path / "b" / "simulation.yaml").read_text())["body"]
    assert (sim["girth"], sim["limb_girth"]) == (1.3, 0.9)


def test_cli_plays_a_bvh_clip(tmp_path, mocap_dir, monkeypatch):
    monkeypatch.setenv("MDCAD_MOCAP_DIR", str(mocap_dir))
    out = tmp_path / "bvh"
    assert main(["simulate", str(out), "--motion", "circle-walk", "--seconds", "0.2", "--quiet"]) == 0
    clip = mocap_dir / "dataset-2_wave-both-hands_normal_001.bvh"
    assert (
        main(["simulate", str(tmp_path / "file"), "--motion", str(clip), "--seconds", "0.2", "--quiet"]) == 0
    )
    assert Recording(tmp_path / "file").groundtruth is not None


def test_a_rig_file_is_simulated_as_it_is_laid_out(tmp_path, capsys):
    """--rig: a real rig's cameras (here two 90 degrees apart, one high and one low, the
    high one a 525-focal camera) are simulated where they stand; the room clears them."""
    def cam(name, eye, **kw):
        return Camera(name=name, depth_scale=0.001, T_world_camera=look_at(np.array(eye), (0, 0, 0.9)),
                      **{**KINECT_V1, **kw})

    cams = [cam("front", [2.6, 0.0, 2.5], fx=525.0, fy=525.0), cam("side", [0.0, 3.9, 0.8])]
    save_rig(tmp_path / "rig.yaml", cams)
    out = tmp_path / "rec"
    assert main(["simulate", str(out), "--rig", str(tmp_path / "rig.yaml"), "--seconds", "0.2", "--seed", "4",
                 "--quiet"]) == 0  # fmt: skip
    got = load_rig(out / "rig.yaml")
    assert [c.name for c in got] == ["front", "side"] and got[0].fx == 525.0
    assert all(np.allclose(a.T_world_camera, b.T_world_camera) for a, b in zip(got, cams, strict=True))
    rig = SimulatedRig(cameras=cams, seed=4)
    assert rig.room.half >= 3.9 + 0.6 and rig.room.height >= 2.8
    rec = Recording(out)
    for name in ("front", "side"):  # the person is in both views
        assert (rec.read_labels(name, 0) > 0).sum() > 2000
    assert main(["simulate", str(tmp_path / "both"), "--rig", str(tmp_path / "rig.yaml"), "--cameras", "2",
                 "--quiet"]) == 78  # fmt: skip
    assert "either --rig or --cameras" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="below the floor"):
        SimulatedRig(cameras=[cam("pit", [3.0, 0.0, -0.2])])
    with pytest.raises(ConfigError, match="unique"):
        SimulatedRig(cameras=[cams[0], cams[0]])


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def test_perturbed_pose_is_off_by_exactly_the_error():
    from mdcad.sim.rig import perturbed_pose

    T = rig_cameras(2)[0][1].T_world_camera
    for seed in range(5):
        P = perturbed_pose(T, 1.5, 0.03, np.random.default_rng(seed))
        assert _angle_deg(P[:3, :3] @ T[:3, :3].T) == pytest.approx(1.5, abs=1e-6)
        assert np.linalg.norm(P[:3, 3] - T[:3, 3]) == pytest.approx(0.03, abs=1e-12)
        assert np.allclose(P[:3, :3] @ P[:3, :3].T, np.eye(3), atol=1e-12) and np.allclose(P[3], [0, 0, 0, 1])
    assert np.allclose(perturbed_pose(T, 0.0, 0.0, np.random.default_rng(0)), T)


def test_simulated_calibration_error_is_in_rig_yaml_not_in_the_frames(tmp_path, capsys):
    """--calibration-error: rig.yaml holds the reference camera as it is and the other off by
    the error; the frames (and so the fused clouds) come from the true poses."""
    import yaml

    exact, off = tmp_path / "exact", tmp_path / "off"
    for out, extra in ((exact, []), (off, ["--calibration-error", "2,0.05"])):
        assert main(["simulate", str(out), "--seconds", "0.2", "--seed", "4", "--quiet", *extra]) == 0
    a, b = load_rig(exact / "rig.yaml"), load_rig(off / "rig.yaml")
    assert np.allclose(a[0].T_world_camera, b[0].T_world_camera)
    R = b[1].T_world_camera[:3, :3] @ a[1].T_world_camera[:3, :3].T
    assert _angle_deg(R) == pytest.approx(2.0, abs=1e-4)
    moved = b[1].T_world_camera[:3, 3] - a[1].T_world_camera[:3, 3]
    assert np.linalg.norm(moved) == pytest.approx(0.05, abs=1e-6)
    info = yaml.safe_load((off / "simulation.yaml").read_text())["calibration_error"]
    assert info["degrees"] == 2.0 and np.allclose(info["true_T_world_camera"]["k1"], a[1].T_world_camera)
    ra, rb = Recording(exact), Recording(off)
    assert np.array_equal(ra.read_depth("k1", 0), rb.read_depth("k1", 0))  # rendered from the true pose
    for bad, cams in (("1", "2"), ("x,0.01", "2"), ("45,0", "2"), ("1,0.01", "1")):
        assert main(["simulate", str(tmp_path / f"bad{bad}{cams}"), "--seconds", "0.2", "--quiet",
                     "--cameras", cams, "--calibration-error", bad]) == 78  # fmt: skip
        err = capsys.readouterr().err
        assert "calibration" in err and ("two or more" in err or cams == "2")
