"""The real Kinect frames (upper bodies, no legs) of ../shared/data/kinect through `mdcad record --from
FRAME.u16` and `mdcad track`: a wrist reaches each hand labelled by eye (tests/data/kinect-hands.yaml),
the legs are reported unseen, and a real corridor with five people behind does not capture the track."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
spec = importlib.util.spec_from_file_location("fit_real_frames", ROOT / "tools" / "fit_real_frames.py")
fit_real_frames = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fit_real_frames)
import kinect_hands  # noqa: E402

from mdcad.formats.raw import raw_camera  # noqa: E402
from mdcad.fusion.fusion import Fusion, FusionConfig  # noqa: E402

LEGS = {"rhip", "rknee", "rankle", "lhip", "lknee", "lankle"}
TOLERANCE = 0.15  # m, wrist joint centre to the labelled hand centre


def labelled(shared_data):
    labels = kinect_hands.load_labels()
    data = shared_data / "kinect"
    missing = [n for n in labels if not (data / n).is_file()]
    if missing:
        pytest.skip(f"no {missing[0]} in {data}")
    return data, labels


@pytest.mark.data
def test_the_labels_match_the_frames(shared_data):
    """The stored depths and back-projections are those of the frames at the marked pixels."""
    data, labels = labelled(shared_data)
    pts = kinect_hands.labelled_points(labels, data)
    for name, hands in pts.items():
        d = kinect_hands.read_frame(data / name)
        for hand, xyz in hands.items():
            u, v = labels[name][hand]["pixel"]
            assert d[v, u] > 0, (name, hand)  # the mark is on the person
            assert np.allclose(labels[name][hand]["camera_xyz"], xyz, atol=1e-3), (name, hand)
        # the two hands are apart and on their sides of the image
        assert hands["image_left"][0] < -0.2 < 0.2 < hands["image_right"][0], name


def _check(name, poses, entry, cam=None):
    assert len(poses) == 3 and not poses[-1]["lost"], name
    r = fit_real_frames.score(poses[-1], fit_real_frames.hands_world(entry, cam))
    assert r["worst"] <= TOLERANCE, (name, r)
    unseen = set(r["unseen"])
    assert {"rankle", "lankle"} <= unseen <= LEGS, (name, unseen)  # the arms and trunk seen, no ankle
    r["knees_unseen"] = {"rknee", "lknee"} <= unseen
    return r


@pytest.mark.data
@pytest.mark.slow
def test_a_wrist_reaches_each_labelled_hand_through_mdcad_track(shared_data, tmp_path):
    data, labels = labelled(shared_data)
    sides = knees = 0
    for name, entry in labels.items():
        poses = fit_real_frames.track_frame(data / name, tmp_path / name, frames=3, seed=0)
        r = _check(name, poses, entry)
        sides += r["sides"]
        knees += r["knees_unseen"]
    assert sides >= 5  # facing the camera: the subject's right wrist at the hand on the image's left
    assert knees >= 5  # (a thigh raised to a hanging hand's points may hold them: not a measurement)


@pytest.mark.data
@pytest.mark.slow
def test_people_behind_do_not_capture_the_track(shared_data, tmp_path):
    """five_people.pcd's corridor (its floor, walls and five people walking away) composited 1.2 m
    and more behind the person of three frames: the cloud is the near person's, the wrists the same."""
    data, labels = labelled(shared_data)
    clutter = fit_real_frames.clutter_points(data / "five_people.pcd")
    assert np.ptp(clutter[:, 2]) > 1.5 and clutter[:, 0].min() > 2.0  # people and walls, all behind
    for name in list(labels)[3:]:
        raw = np.fromfile(data / name, "<u2").reshape(480, 640)
        depth = fit_real_frames.composite_behind(raw, clutter)
        behind = (raw == 0) & (depth > 0)
        assert behind.mean() > 0.2, name  # a quarter of the frame, around the person, is the corridor now
        fusion = Fusion([raw_camera(fit_real_frames.CAMERA_HEIGHT)], FusionConfig(max_people=6))
        cloud = fusion.fuse({"k0": depth})
        assert len(cloud.extra["people"]) >= 3, name  # people behind are person-shaped clusters too
        assert cloud.points[:, 0].max() < 1.6, name  # but the cloud holds only the near person
        poses = fit_real_frames.track_frame(data / name, tmp_path / name, frames=3, seed=0, depth_mm=depth)
        _check(name, poses, labels[name])
        assert poses[-1]["points"] >= 2000  # the near person's points (2500 after thinning)


@pytest.mark.data
@pytest.mark.slow
def test_mdcad_run_serves_the_upper_body_with_its_legs_unseen(shared_data, tmp_path):
    """The daemon on one real frame (a recording looped as its camera): schema-valid POSE objects, the
    first tracked one's wrists at the labelled hands, the ankles listed unseen in every one."""
    import signal
    import subprocess
    import time

    from daemon_helpers import subprocess_env, wait_ready
    from protocol_check import VALIDATOR

    from mdcad.server.client import PoseClient, free_udp_port

    data, labels = labelled(shared_data)
    name = "skeltrack-depth-data-1045879925.u16"
    rec = tmp_path / "rec"
    fit_real_frames.mdcad("record", rec, "--from", data / name, "--frames", 30)
    cfg = tmp_path / "mdcad.yaml"
    cfg.write_text(f"rig: {rec / 'rig.yaml'}\n"
                   f"cameras: [{{name: k0, source: recording, path: {rec}, options: {{loop: true}}}}]\n"
                   "tracker: {seed: 0}\n"
                   # the work the test asks for, whatever the load
                   "pipeline: {anytime: false}\n")  # fmt: skip
    port = free_udp_port()
    argv = [sys.executable, "-m", "mdcad", "run", "--config", str(cfg), "--port", str(port)]
    proc = subprocess.Popen(argv, env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    good = []
    try:
        wait_ready(port, proc, timeout=180.0)
        with PoseClient(port=port, timeout=5.0) as client:
            client.subscribe()
            end = time.monotonic() + 300
            for msg in client.poses(idle_timeout=60.0):
                VALIDATOR.validate(msg)
                if not msg["lost"]:
                    good.append(msg)
                if len(good) >= 5 or time.monotonic() > end:
                    break
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
        err = proc.stderr.read().decode(errors="replace")
        proc.stderr.close()
    assert len(good) >= 5, err[-2000:]
    # the first tracked pose; later ones drift (the trunk creeps up over hundreds of frames of one
    # still frame, docs/tracking.md, "What limits it")
    r = fit_real_frames.score(good[0], fit_real_frames.hands_world(labels[name]))
    assert r["worst"] <= TOLERANCE, r
    assert not {"rwrist", "lwrist", "pelvis", "neck"} & set(good[0]["unseen"]), good[0]["unseen"]
    for msg in good:
        assert {"rankle", "lankle"} <= set(msg["unseen"]), msg["unseen"]

