"""mdeval, the evaluation world independent of the tracker: independence, rendering, the
recording mdcad reads, ground truth, proportions, the split, and bad input."""

from __future__ import annotations

import ast
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MDEVAL = ROOT / "mdeval"
FORBIDDEN = ("mdcad.model", "mdcad.tracker", "mdcad.sim")


def _modules():
    return sorted("mdeval." + p.stem for p in MDEVAL.glob("*.py") if p.stem != "__main__")


def test_independence_no_tracker_module_is_imported():
    code = ("import importlib, sys, json\n"
            f"for m in {_modules()!r}: importlib.import_module(m)\n"
            "print(json.dumps(sorted(sys.modules)))")  # fmt: skip
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    loaded = json.loads(r.stdout)
    assert "mdeval.world" in loaded and "mdeval.runner" in loaded
    bad = [m for m in loaded if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    assert bad == []


def test_independence_static_imports():
    seen = set()
    for path in MDEVAL.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for n in names:
                seen.add(n)
                assert not any(n == f or n.startswith(f + ".") for f in FORBIDDEN), f"{path.name} imports {n}"
                assert n.split(".")[0] != "mdcad" or n in ("mdcad.formats.v1", "mdcad.evaluation"), (
                    f"{path.name} imports {n}"
                )
    assert "mdeval.body" in seen  # the scan saw the package's own imports


# ------------------------------------------------------------------------------ proportions
def test_proportion_draws_match_the_tables_spread():
    from mdeval.anthropometry import CORRELATION, TABLE, draw_measurements

    rng = np.random.default_rng(5)
    for k, sex in enumerate(("male", "female")):
        draws = [draw_measurements(rng, sex) for _ in range(3000)]
        for name, stats in TABLE.items():
            v = np.array([d[name] for d in draws]) * 1000
            mean, sd = stats[k]
            assert abs(v.mean() - mean) < 4 * sd / math.sqrt(len(v)) + 0.5, name
            assert abs(v.std() / sd - 1) < 0.08, name
        h = np.array([d["stature"] for d in draws])
        b = np.array([d["biacromialbreadth"] for d in draws])
        assert abs(np.corrcoef(h, b)[0, 1] - CORRELATION["biacromialbreadth"]) < 0.06
    # the shoulder band is far wider than +-8 % of a fixed ratio
    from mdeval.anthropometry import draw_proportions

    ratios = np.array([(p.shoulder_width / p.stature) for p in (draw_proportions(rng) for _ in range(2000))])
    assert np.percentile(ratios, 97.5) / np.percentile(ratios, 2.5) > 1.2


def test_archetypes_push_their_group():
    from mdeval.anthropometry import TABLE, draw_measurements

    rng = np.random.default_rng(2)
    z = lambda d, n: (d[n] * 1000 - TABLE[n][0][0]) / TABLE[n][0][1]  # noqa: E731
    narrow = np.mean([z(draw_measurements(rng, "male", "narrow"), "biacromialbreadth") for _ in range(200)])
    broad = np.mean([z(draw_measurements(rng, "male", "broad"), "hipbreadth") for _ in range(200)])
    assert narrow < -1.5 and broad > 1.4


@pytest.fixture(scope="module")
def mocap(shared_data):
    d = shared_data / "mocap"
    if not (d / "dev").is_dir():
        pytest.skip(f"mocap clips not found in {d}")
    return d


@pytest.mark.data
def test_reproportioned_skeleton_has_the_drawn_lengths(mocap):
    from mdeval.anthropometry import draw_proportions
    from mdeval.body import posed_clip
    from mdeval.bvh import load_bvh

    clip = load_bvh(mocap / "dataset-2_walk_normal_001.bvh")
    prop = draw_proportions(np.random.default_rng(11), "broad")
    _, dims = posed_clip(clip, prop)
    for key in ("upper_arm", "lower_arm", "upper_leg", "lower_leg"):
        assert dims[key] == pytest.approx(getattr(prop, key), abs=0.002), key
    assert dims["shoulder_width"] == pytest.approx(prop.shoulder_width, abs=0.005)
    assert dims["hip_width"] == pytest.approx(prop.hip_width, abs=0.003)
    _, rec = posed_clip(clip, None)  # the skeleton as recorded: narrow shoulders
    assert 0.11 < rec["shoulder_width"] / rec["height"] < 0.15


@pytest.mark.data
def test_circle_turns_a_full_circle_without_jumps(mocap):
    from mdeval.anthropometry import draw_proportions
    from mdeval.body import Body
    from mdeval.world import _root, heading, posed_motion

    prop = draw_proportions(np.random.default_rng(1))
    body = Body("b", prop, stature=prop.stature, hip_breadth=prop.hip_breadth)
    m = posed_motion(
        ("dataset-2_walk-turn-left_normal_001", "dataset-2_walk-turn-left_feminine_001"), body, mocap, 60.0
    )
    turn = abs(float(np.diff(np.unwrap(heading(m))).sum()))
    assert turn >= 2 * math.pi - 0.3
    step = np.linalg.norm(np.diff(_root(m), axis=0), axis=1)
    assert step.max() < 0.08  # re-anchored at the root: no jump at the seams (walking ~1.3 m/s)


# ------------------------------------------------------------------------------ sensor
def test_kinect_quantisation_and_lens_round_trip():
    from mdeval.kinect import QUANT, Lens, SensorModel

    z = np.linspace(1.0, 4.0, 640, dtype=np.float32)[None].repeat(480, axis=0)
    d = SensorModel(speckle=0.0).measure(z, np.random.default_rng(0), 585.0).astype(float) / 1000
    vals = np.unique(d[d > 0])
    near3 = vals[(vals > 2.9) & (vals < 3.1)]
    assert np.median(np.diff(near3)) == pytest.approx(QUANT * 9.0, rel=0.15)
    lens = Lens(585.0, 586.0, 321.0, 238.0, k1=-0.12, k2=0.1, p1=0.001, p2=-0.0008)
    rays = lens.rays()
    uv = lens.project(rays.reshape(-1, 3)).reshape(480, 640, 2)
    u, v = np.meshgrid(np.arange(640), np.arange(480))
    assert np.abs(uv[..., 0] - u).max() < 1e-4 and np.abs(uv[..., 1] - v).max() < 1e-4
    assert np.abs(rays[0, 0, :2] - [(0 - 321.0) / 585.0, (0 - 238.0) / 586.0]).max() > 0.01  # it distorts


def test_kinect_without_noise_reads_the_ideal_depth_and_draws_the_same_stream():
    from mdeval.kinect import SensorModel

    z = np.linspace(1.0, 6.0, 640, dtype=np.float32)[None].repeat(480, axis=0)
    rng = [np.random.default_rng(7), np.random.default_rng(7)]
    ideal = SensorModel(noise=False).measure(z, rng[0], 585.0)
    full = SensorModel().measure(z, rng[1], 585.0)
    # the same invalid pixels (speckle, edges) and the same draws consumed: the other effects are the full world's
    np.testing.assert_array_equal(ideal == 0, full == 0)
    assert rng[0].random() == rng[1].random()
    ok = ideal > 0
    np.testing.assert_allclose(ideal[ok], np.round(1000.0 * z[ok]), atol=1.0)  # to the millimetre
    err = np.abs(full[ok].astype(float) - 1000.0 * z[ok])
    assert np.median(err[z[ok] > 5.0]) > 15.0  # at 5-6 m the full sensor's noise and steps are centimetres


def test_raycast_primitives_against_closed_forms():
    from mdeval.raycast import hit

    d = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0]])
    o = np.zeros(3)
    t = hit(("E", np.array([0, 0, 3.0]), np.eye(3), np.array([0.5, 0.5, 0.25])), o, d)
    assert t[0] == pytest.approx(2.75) and np.isinf(t[1])
    t = hit(("B", np.array([0, 0, 2.0]), np.eye(3), np.array([0.2, 0.2, 0.1])), o, d)
    assert t[0] == pytest.approx(1.9) and np.isinf(t[1])
    t = hit(("F", np.array([0, -1.0, 2.0]), np.array([0, 1.0, 0]), 2.0, 0.1, 0.3), o, d[:1])
    assert t[0] == pytest.approx(2.0 - 0.2, abs=1e-6)  # radius 0.2 at the middle of the cone


# ------------------------------------------------------------------------------ a world
@pytest.fixture(scope="module")
def small_world(mocap, tmp_path_factory):
    from mdeval.world import WorldSpec, build_world, write_world

    world = build_world(WorldSpec(("dataset-2_wave-both-hands_normal_001",), 4, seconds=0.5), mocap)
    out = write_world(world, tmp_path_factory.mktemp("mdeval") / "rec")
    return world, out


@pytest.mark.data
def test_small_world_is_a_recording_mdcad_reads(small_world):
    from mdcad.formats.v1 import Recording

    world, out = small_world
    rec = Recording(out)
    assert [c.name for c in rec.cameras] == ["k0", "k1"]
    for c in rec.cameras:
        assert 13 <= len(rec.frames[c.name]) <= 16
        d = rec.read_depth(c.name, 0)
        assert d.dtype == np.uint16 and d.shape == (480, 640)
        assert 0.3 < (d > 0).mean() < 0.99  # room and person, with dropouts
    t = [f.t for f in rec.frames["k0"]]
    t1 = [f.t for f in rec.frames["k1"]]
    assert t != t1  # free-running clocks
    assert rec.subject.shoulder_width == pytest.approx(world.body.dims["shoulder_width"], abs=1e-4)
    assert rec.subject.height == pytest.approx(world.body.stature, abs=1e-4)


@pytest.mark.data
def test_groundtruth_round_trip_and_alignment(small_world):
    from mdcad.formats.v1 import Recording
    from mdeval.world import groundtruth
    from mdeval.writer import read_groundtruth

    world, out = small_world
    t, mk = groundtruth(world)
    gt = Recording(out).groundtruth
    np.testing.assert_allclose(gt.t, t, atol=1e-6)
    np.testing.assert_allclose(gt.markers, mk, atol=1e-5)
    t2, mk2 = read_groundtruth(out / "groundtruth.csv")
    np.testing.assert_allclose(mk2, mk, atol=1e-5)
    # the markers lie inside the rendered body: the depth around a projected wrist / ankle is
    # just in front of it (true camera and lens, the frame nearest to a sample)
    rec = Recording(out)
    agree = total = 0
    for cam in world.cameras:
        Tcw = np.linalg.inv(cam.T_world_camera)
        for i, fe in enumerate(rec.frames[cam.name]):
            J, _ = world.motion.at(fe.t)
            d = rec.read_depth(cam.name, i).astype(float) / 1000
            for name in ("Hand_R", "Hand_L", "Foot_R", "Foot_L"):
                p = Tcw[:3, :3] @ J[world.motion.idx[name]] + Tcw[:3, 3]
                u, v = np.round(cam.lens.project(p[None])[0]).astype(int)
                if not (3 <= u < 637 and 3 <= v < 477):
                    continue
                win = d[v - 2 : v + 3, u - 2 : u + 3]
                win = win[win > 0]
                total += 1
                agree += bool(win.size and -0.02 < p[2] - np.median(win) < 0.12)
    assert total >= 40 and agree / total > 0.6


@pytest.mark.data
def test_tracker_reader_opens_it_through_the_offline_source(small_world):
    from mdcad.sensors.recorded import open_offline

    _, out = small_world
    rec = open_offline(str(out), None)
    assert len(rec) >= 26  # frames of both cameras


# ------------------------------------------------------------------------------ split and CLI
@pytest.mark.data
def test_split_parts_are_disjoint_and_cover_the_clips(mocap):
    from mdeval.split import cases, load_split

    s = load_split()
    dev, test = s.part("dev"), s.part("test")
    assert not set(dev.clips) & set(test.clips)
    assert not set(dev.world_seeds) & set(test.world_seeds)
    files = {p.stem for p in mocap.glob("*.bvh")} | {p.stem for p in (mocap / "dev").glob("*.bvh")}
    assert set(dev.clips) | set(test.clips) == files
    for circ in dev.circles + test.circles:
        part = dev if circ in dev.circles else test
        assert set(circ) <= set(part.clips)
    tc = cases(test)
    assert any(c.body == "mocap-as-recorded" for c in tc)
    assert not any(c.body == "mocap-as-recorded" for c in cases(dev))
    assert {c.world_seed for c in tc} <= set(test.world_seeds)


def _cli(*args, cwd=ROOT):
    return subprocess.run(
        [sys.executable, "-m", "mdeval", *args], capture_output=True, text=True, cwd=cwd, timeout=120
    )


@pytest.mark.parametrize(
    "args,needle",
    [
        (["render", "OUT", "--motion", "no-such-clip", "--seed", "1"], "unknown clip 'no-such-clip'"),
        (
            ["run", "--part", "test", "--out", "OUT", "--seeds", "1"],
            "world seeds [1] are not in the test part",
        ),
        (["run", "--part", "train", "--out", "OUT"], "invalid choice: 'train'"),
        (["run", "--part", "dev", "--out", "OUT", "--jobs", "0"], "expected a positive int"),
        (["cases", "--part", "dev", "--only", "zzz"], "no case of the dev part matches 'zzz'"),
        (["cases", "--part", "dev", "--skip", "_w"], "--skip '_w' leaves no case"),
    ],
)
def test_bad_input_gives_one_line(args, needle, tmp_path):
    args = [str(tmp_path / "o") if a == "OUT" else a for a in args]
    r = _cli(*args)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and needle in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_malformed_split_file_gives_one_line(tmp_path):
    bad = tmp_path / "split.yaml"
    bad.write_text(
        "version: 1\ndev: {clips: [a], world_seeds: [1], tracker_seeds: [1], colour: red}\n"
        "test: {clips: [b], world_seeds: [2], tracker_seeds: [2]}\n"
    )
    r = _cli("cases", "--part", "dev", "--split", str(bad))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "dev.colour: unknown key" in r.stderr


def test_summary_pools_samples_and_reports_spread():
    from mdeval.runner import summarise, summary_markdown

    runs = [
        {
            "case": "a",
            "config": "c2_given",
            "motion": "m1",
            "tracker_seed": 1,
            "samples": 100,
            "mean": 0.05,
            "mean_all": 0.06,
            "lt_0.10": 90.0,
            "ge_0.20": 5.0,
            "lost_pct": 0.0,
        },
        {
            "case": "b",
            "config": "c2_given",
            "motion": "m1",
            "tracker_seed": 2,
            "samples": 300,
            "mean": 0.09,
            "mean_all": 0.1,
            "lt_0.10": 70.0,
            "ge_0.20": 15.0,
            "lost_pct": 10.0,
        },
        {
            "case": "b",
            "config": "c1_given",
            "motion": "m1",
            "tracker_seed": 2,
            "error": "mdcad track exited 1",
        },
    ]
    s = summarise(runs, {"part": "dev", "command": "mdeval run", "cases": 2, "seconds": 3})
    o = s["overall"]["c2_given"]
    assert o["samples"] == 400 and o["lt_0.10"] == pytest.approx(75.0) and o["ge_0.20"] == pytest.approx(12.5)
    assert o["mean"] == pytest.approx((0.05 * 100 + 0.09 * 270) / 370, abs=1e-4)
    assert o["run_mean_sd"] == pytest.approx(0.02)
    assert s["overall"]["c1_given"] == {"runs": 0, "failed": 1}
    md = summary_markdown(s)
    assert "| c2_given | 2 | 400 |" in md and "mdcad track exited 1" in md


@pytest.mark.slow
@pytest.mark.data
def test_run_tracks_and_scores_a_case_end_to_end(mocap, tmp_path):
    r = _cli(
        "run",
        "--part",
        "dev",
        "--out",
        str(tmp_path / "o"),
        "--only",
        "raise-up-right-hand",
        "--seconds",
        "1.0",
        "--particles",
        "300",
    )
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    run = s["runs"][0]
    assert run["config"] == "c2_given" and run["samples"] == 31
    assert sum(v["samples"] for v in run["views"].values()) == 31  # every sample in one view class
    assert (tmp_path / "o" / "summary.md").read_text().startswith("# mdeval dev part")


@pytest.mark.data
def test_ideal_variant_differs_in_its_effect_alone(mocap):
    from mdeval.world import WorldSpec, build_world

    spec = dict(
        motion=("dataset-2_walk_normal_001",), seed=3, seconds=1.0, passers=("dataset-1_dash_angry_001",)
    )
    full = build_world(WorldSpec(**spec), mocap)
    flat = build_world(WorldSpec(**spec, ideal=("floor", "distortion")), mocap)
    assert full.info["floor_tilt_deg"] > 0.4 and not np.allclose(full.floor, np.eye(4))
    np.testing.assert_allclose(flat.floor, np.eye(4))
    assert all(c.lens.k1 == 0 and c.lens.p2 == 0 for c in flat.cameras)
    assert full.body.dims == flat.body.dims and full.info["furniture"] == flat.info["furniture"]
    np.testing.assert_allclose(full.cameras[1].cal_T, flat.cameras[1].cal_T)
    # the floor transform is all that moves the body
    F = full.floor
    np.testing.assert_allclose(full.motion.joints, flat.motion.joints @ F[:3, :3].T + F[:3, 3], atol=1e-9)
    assert "_ideal-distortion+floor_" in WorldSpec(**spec, ideal=("floor", "distortion")).name + "_"


def test_summary_command_reads_the_finished_runs(tmp_path):
    base = {"config": "c2_given", "motion": "m", "tracker_seed": 101, "body": "drawn", "samples": 10,
            "mean": 0.1, "mean_all": 0.1, "lt_0.10": 50.0, "ge_0.20": 10.0, "lost_pct": 0.0}  # fmt: skip
    for i, (case, secs) in enumerate(
        (("dataset-1_bow_happy_001_w9001_t101", 6), ("circle_a+b_w9002_t101", 10))
    ):
        d = tmp_path / "runs" / f"{case}_{secs}s__c2_given"
        d.mkdir(parents=True)
        (d / "result.json").write_text(json.dumps({**base, "case": case, "world_seed": 9001 + i}))
    r = _cli("summary", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "summary.md").read_text()
    assert md.startswith("# mdeval test part") and "clips at most 6.0 s, circles at most 10.0 s" in md
    assert json.loads((tmp_path / "summary.json").read_text())["overall"]["c2_given"]["samples"] == 20
    r = _cli("summary", "--out", str(tmp_path / "none"))
    assert r.returncode == 2 and "no finished runs" in r.stderr


def test_summary_splits_by_clothing_from_the_worlds(tmp_path):
    """Runs without a recorded clothing take their world's (``worlds/<world>/simulation.yaml``);
    the table pools each clothing's runs, all samples and those seen by every camera."""
    base = {"config": "c2_given", "motion": "m", "tracker_seed": 101, "body": "drawn", "mean_all": 0.1,
            "ge_0.20": 10.0, "lost_pct": 0.0}  # fmt: skip
    rows = (("dataset-1_bow_happy_001_w9001_t101", "skirt", 10, 0.3, 20.0),
            ("dataset-1_bye_angry_001_w9002_t101", "none", 30, 0.05, 90.0),
            ("dataset-1_run_angry_001_w9003_t101", "none", 10, 0.09, 70.0))  # fmt: skip
    for case, clothing, n, mean, lt in rows:
        d = tmp_path / "runs" / f"{case}_6s__c2_given"
        d.mkdir(parents=True)
        views = {c: {"samples": 0} for c in ("some", "partly", "none")}
        views["all"] = {"samples": n, "mean": mean, "lt_0.10": lt, "ge_0.20": 0.0, "lost_pct": 0.0}
        (d / "result.json").write_text(json.dumps({**base, "case": case, "world_seed": 9001, "samples": n,
                                                   "mean": mean, "lt_0.10": lt, "views": views}))  # fmt: skip
        w = tmp_path / "worlds" / f"{case.rsplit('_t', 1)[0]}_6s"
        w.mkdir(parents=True)
        (w / "simulation.yaml").write_text(f"generator: mdeval\nclothing: {clothing}\n")
    r = _cli("summary", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    by = json.loads((tmp_path / "summary.json").read_text())["by_clothing"]["c2_given"]
    assert set(by) == {"skirt", "none"}
    assert by["none"]["runs"] == 2 and by["none"]["samples"] == 40
    assert by["none"]["mean"] == pytest.approx((0.05 * 30 + 0.09 * 10) / 40, abs=1e-4)
    assert by["none"]["every_camera"]["lt_0.10"] == pytest.approx(85.0)
    assert by["skirt"]["mean"] == pytest.approx(0.3)
    md = (tmp_path / "summary.md").read_text()
    assert "| c2_given | skirt | 1 | 10 | 0.300 | 20.0 |" in md and "| 40, 0.060, 85.0 |" in md
