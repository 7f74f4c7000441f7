"""The benchmark's own logic (``mdcad.bench``): statistics, fits, work counting, the latency
figures, the targets, the JSON schema, and one tiny real run. No timing is asserted."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mdcad import bench
from mdcad.bench import (
    BenchConfig,
    CapturingLikelihood,
    CountingLikelihood,
    evaluate_targets,
    fit_linear,
    fit_lstsq,
    latency,
    recording_key,
    result_schema,
    stats,
)
from mdcad.likelihood.checking import random_problem
from mdcad.likelihood.reference import LikelihoodParams, NumpyLikelihood
from mdcad.model.shape import ShapeModel
from mdcad.model.subject import BodyDimensions


# ------------------------------------------------------------------------------ statistics and fits
def test_stats_median_quartiles_and_spread():
    s = stats([5, 1, 4, 2, 3])
    assert s == {"n": 5, "median": 3.0, "mean": 3.0, "min": 1.0, "max": 5.0, "q1": 2.0, "q3": 4.0, "iqr": 2.0}
    s = stats([1.0, None, float("nan"), 3.0])  # None and NaN are left out
    assert s["n"] == 2 and s["median"] == 2.0 and s["iqr"] == 1.0
    assert stats([]) == {"n": 0}


def test_fit_linear_recovers_an_exact_line_and_flags_the_outlier():
    x = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    f = fit_linear(x, 3.0 + 2.0 * x)
    assert f["a"] == pytest.approx(3.0) and f["b"] == pytest.approx(2.0)
    assert f["r2"] == pytest.approx(1.0) and np.allclose(f["residuals"], 0.0, atol=1e-9)
    y = 3.0 + 2.0 * x
    y[2] += 5.0
    g = fit_linear(x, y)
    assert g["r2"] < 1.0
    assert int(np.argmax(g["residuals"])) == 2 and g["residuals"][2] > 0
    assert g["relative_residuals"][2] == pytest.approx(g["residuals"][2] / y[2])


def test_fit_keeps_tiny_coefficients_of_large_columns():
    """ms = a + b * particles * points with b ~ 1e-5 ms and x ~ 1e7: scaling keeps b exact."""
    x = np.array([5e5, 1e6, 2e6, 4e6, 8e6, 1.6e7])
    f = fit_linear(x, 2.5 + 1.3e-5 * x)
    assert f["b"] == pytest.approx(1.3e-5, rel=1e-9) and f["a"] == pytest.approx(2.5, rel=1e-9)


def test_fit_lstsq_three_terms_and_too_few_rows():
    rng = np.random.default_rng(1)
    p = rng.uniform(500, 4000, 9)
    n = rng.uniform(800, 2500, 9)
    y = 4.0 + 1e-5 * p * n + 2e-3 * p
    f = fit_lstsq({"a": np.ones(9), "b": p * n, "c": p}, y)
    c = f["coefficients"]
    assert c["a"] == pytest.approx(4.0, rel=1e-6) and c["b"] == pytest.approx(1e-5, rel=1e-6)
    assert c["c"] == pytest.approx(2e-3, rel=1e-6) and f["r2"] == pytest.approx(1.0)
    assert "error" in fit_lstsq({"a": [1.0, 1.0], "b": [1.0, 2.0], "c": [3.0, 1.0]}, [1.0, 2.0])
    with pytest.raises(ValueError, match="rows"):
        fit_lstsq({"a": [1.0, 1.0, 1.0]}, [1.0, 2.0])


def test_recording_keys_are_distinct_per_motion_cameras_seconds_seed():
    keys = {
        recording_key(m, c, s, seed)
        for m in ("circle-walk", "procedural-walk")
        for c in (1, 2, 4)
        for s in (None, 0.5, 2.0)
        for seed in (0, 1)
    }
    assert len(keys) == 2 * 3 * 3 * 2
    assert recording_key("/some/dir/My Clip.bvh", 2, None, 0) == "My-Clip_c2_full_seed0"


# ------------------------------------------------------------------------------ likelihood proxies
@pytest.fixture
def problem():
    shape = ShapeModel.from_dimensions(BodyDimensions.standard())
    rng = np.random.default_rng(3)
    cloud, w2p = random_problem(rng, 16, 60, shape)
    return shape, cloud, w2p


def test_counting_likelihood_counts_particles_points_parts_and_passes_results_through(problem):
    shape, cloud, w2p = problem
    ref = NumpyLikelihood(shape, LikelihoodParams())
    ref.set_points(cloud)
    want_all = ref.evaluate(ref.prepare(), w2p[:, [1, 2]], (1, 2))
    idx = np.arange(0, 60, 3)
    want_sub = ref.evaluate(ref.prepare(idx, np.full(len(idx), 0.5, np.float32)), w2p[:, [0]], (0,))
    c = CountingLikelihood(NumpyLikelihood(shape, LikelihoodParams()))
    c.set_points(cloud)
    assert c.name == "numpy"  # other attributes come from the wrapped object
    got_all = c.evaluate(c.prepare(), w2p[:, [1, 2]], (1, 2))
    got_sub = c.evaluate(c.prepare(idx, np.full(len(idx), 0.5, np.float32)), w2p[:, [0]], (0,))
    np.testing.assert_array_equal(got_all, want_all)
    np.testing.assert_array_equal(got_sub, want_sub)
    assert c.calls == 2 and c.evaluations == 16 * 60 * 2 + 16 * len(idx) * 1


def test_the_proxies_pass_the_clutter_floors_on(problem):
    """The tracker hands a frame's floors (the clutter term) with its points; the proxies score
    with them and the capture keeps them for the replay."""
    shape, cloud, w2p = problem
    floor = np.where(np.arange(len(cloud)) % 2 == 0, 0.1, 1.0).astype(np.float32)
    ref = NumpyLikelihood(shape, LikelihoodParams())
    ref.set_points(cloud, floor)
    want = ref.evaluate(ref.prepare(), w2p[:, [1, 2]], (1, 2))
    plain = NumpyLikelihood(shape, LikelihoodParams())
    plain.set_points(cloud)
    assert not np.allclose(plain.evaluate(plain.prepare(), w2p[:, [1, 2]], (1, 2)), want)  # floors matter
    for proxy in (CountingLikelihood, CapturingLikelihood):
        c = proxy(NumpyLikelihood(shape, LikelihoodParams()))
        if proxy is CapturingLikelihood:
            c.armed = True
        c.set_points(cloud, floor)
        np.testing.assert_array_equal(c.evaluate(c.prepare(), w2p[:, [1, 2]], (1, 2)), want)
    np.testing.assert_array_equal(c.clutter_cost, floor)


def test_capturing_likelihood_records_only_while_armed_and_replays_the_same_work(problem):
    shape, cloud, w2p = problem
    cap = CapturingLikelihood(NumpyLikelihood(shape, LikelihoodParams()))
    cap.set_points(cloud)
    cap.evaluate(cap.prepare(), w2p[:, [0]], (0,))
    assert cap.points is None and not cap.calls_seen
    cap.armed = True
    cap.set_points(cloud)
    idx = np.array([1, 5, 7, 30])
    ctx = cap.prepare(idx, np.full(4, 0.25, np.float32))
    got = cap.evaluate(ctx, w2p[:, [3, 4]], (3, 4))
    assert len(cap.prepared) == 1 and len(cap.calls_seen) == 1
    call = cap.calls_seen[0]
    assert call.parts == (3, 4) and call.prepare == 0
    ref = NumpyLikelihood(shape, LikelihoodParams())
    ref.set_points(cap.points)
    p = cap.prepared[call.prepare]
    np.testing.assert_array_equal(
        ref.evaluate(ref.prepare(p.index, p.base), call.world_to_part, call.parts), got
    )


# ------------------------------------------------------------------------------ latency and targets
def test_latency_figures_from_receive_times():
    rng = np.random.default_rng(0)
    offset = 1234.5  # the rig clock's unknown origin on the monotonic clock
    lat = rng.uniform(0.080, 0.120, 200)
    lat[17] = 0.400
    t = np.arange(200) / 30.0
    seq = np.arange(200) * 2  # every other frame dropped before publishing
    rows = [(offset + ti + li, ti, int(si), False, None) for ti, li, si in zip(t, lat, seq, strict=True)]
    status = {"latency_ms": {"p50": 100.0, "p99": 150.0}, "fps": 30.0}
    out = latency._latency_figures(rows, status)
    c = out["client"]
    assert out["poses"] == 200 and c["seq_gaps"] == 199
    assert c["relative_p50_ms"] == pytest.approx(0.0, abs=1e-6)
    d = 1e3 * lat
    assert c["relative_max_ms"] == pytest.approx(400.0 - np.median(d), abs=1e-3)
    assert c["relative_p99_ms"] == pytest.approx(np.percentile(d - np.median(d), 99), abs=1e-3)
    assert c["anchored_p99_ms"] == pytest.approx(100.0 + c["relative_p99_ms"])
    assert "per_datagram" not in out
    rows = [(r[0], r[1], r[2], r[3], 10.0 + i % 10) for i, r in enumerate(rows)]
    out = latency._latency_figures(rows, None)
    assert out["per_datagram"]["p50_ms"] == pytest.approx(14.5) and "anchored_p99_ms" not in out["client"]


def _acc(mean, lt10, ge20):
    return {
        "mean_m": mean,
        "mean_all_m": mean,
        "lt_0.10_pct": lt10,
        "ge_0.20_pct": ge20,
        "lost_frames_pct": 0.0,
    }


def test_targets_need_speed_and_accuracy_together():
    good = {
        "end_to_end": {"fps": stats([31, 32, 33]), "particles": 2000, "accuracy_runs": [_acc(0.04, 95, 0.5)]},
        "likelihood_ratio": {"ratio": 49.0},
        "latency": {"client": {"anchored_p99_ms": 40.0}, "status": {"latency_ms": {"p99": 60.0}}},
    }
    t = {x["unit"]: x for x in evaluate_targets(good)}
    assert t["frames/s"]["met"] and t["frames/s"]["measured"] == 32
    assert not t["x"]["met"]
    assert t["ms"]["met"] and t["ms"]["status_p99_ms"] == 60.0
    slow_acc = json.loads(json.dumps(good))
    slow_acc["end_to_end"]["accuracy_runs"].append(_acc(0.04, 89.0, 0.5))  # one run below 90 % < 0.10 m
    slow_acc["latency"]["per_datagram"] = {"p99_ms": 55.0}  # a per-datagram figure wins
    t = {x["unit"]: x for x in evaluate_targets(slow_acc)}
    assert not t["frames/s"]["met"] and not t["frames/s"]["accuracy_met"]
    assert t["ms"]["measured"] == 55.0 and not t["ms"]["met"]
    assert evaluate_targets({"latency": {"error": "no daemon"}}) == []


# ------------------------------------------------------------------------------ command line
def test_bench_command_refuses_bad_options(capsys):
    from mdcad.cli import build_parser
    from mdcad.commands import bench as command

    def main(argv):
        return command.run(build_parser("bench").parse_args(argv))

    assert main(["bench", "--runs", "0"]) == 2
    assert "--runs must be >= 1" in capsys.readouterr().err
    assert main(["bench", "--sweep-particles", "500,x"]) == 2
    assert "comma-separated integers" in capsys.readouterr().err


def test_bench_options_override_the_quick_defaults_only_when_given(tmp_path):
    from mdcad.cli import build_parser
    from mdcad.commands.bench import build_config

    def cfg(*argv):
        return build_config(build_parser("bench").parse_args(["bench", *argv]))

    full, quick = cfg(), cfg("--quick")
    assert full.runs == 3 and full.latency_replay and full.sweep_particles == (500, 1000, 2000, 4000)
    assert quick.quick and quick.runs == 2 and not quick.latency_replay and quick.sweep_repeats == 1
    c = cfg(
        "--quick",
        "--latency-replay",
        "--no-sweep",
        "--runs",
        "4",
        "--sweep-cameras",
        "1,4",
        "--out",
        str(tmp_path),
    )
    assert c.latency_replay and not c.sweep and c.runs == 4 and c.sweep_cameras == (1, 4)
    assert c.seconds == quick.seconds and c.out == tmp_path
    with pytest.raises(ValueError, match="--run-config"):
        cfg("--run-config", str(tmp_path / "absent.yaml"))


def test_latency_reports_a_daemon_that_does_not_start(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("server:\n  no_such_key: 1\n")
    out = bench.measure_latency(seconds=1.0, warmup=0.1, start_timeout=30.0, config=bad)
    assert "exited with status 78" in out["error"]
    assert out["exit_status"] == 78 and any("no_such_key" in line for line in out["stderr_tail"])


# ------------------------------------------------------------------------------ one tiny real run
@pytest.mark.opencl
def test_tiny_run_has_the_documented_json_structure(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    cfg = BenchConfig(
        out=tmp_path,
        motion="procedural-walk",
        seconds=0.25,
        runs=2,
        particles=40,
        compare_repeats=2,
        compare_numpy_calls=1,
        compare_frame=3,
        latency=False,
        sweep_particles=(20, 40),
        sweep_cameras=(1,),
        sweep_seconds=0.25,
        sweep_repeats=2,
    )
    result = run_benchmark_quiet(cfg)
    doc = json.loads(json.dumps(result))  # plain JSON types only
    jsonschema.validate(doc, result_schema())
    e2e = doc["end_to_end"]
    assert e2e["fps"]["n"] == 2 and e2e["fps"]["min"] <= e2e["fps"]["median"] <= e2e["fps"]["max"]
    assert [r["frames"] for r in e2e["runs"]] == [e2e["frames"]] * 2 and e2e["frames"] >= 5
    # a seeded run repeats exactly: same poses, same work
    assert e2e["runs"][0]["evaluations_per_frame"] == e2e["runs"][1]["evaluations_per_frame"] > 0
    assert e2e["accuracy_runs"][0] == e2e["accuracy_runs"][1]
    run = e2e["runs"][0]
    # the benchmark's loop computes what `mdcad track` computes: the same POSE lines
    from mdcad.cli import build_parser
    from mdcad.commands import track

    ref = tmp_path / "track.jsonl"
    argv = ["track", e2e["recording"], "--out", str(ref), "--particles", "40", "--seed", "0", "--quiet"]
    assert track.run(build_parser("track").parse_args(argv)) == 0
    assert ref.read_text() == (tmp_path / "e2e_run1.jsonl").read_text()
    # the stages add up to the loop's wall time per frame; fusion ran on its own thread beside it
    assert run["fusion_overlapped"] is True and run["stages_ms"]["fusion"] > 0
    in_loop = sum(v for k, v in run["stages_ms"].items() if k != "fusion")
    assert in_loop == pytest.approx(1e3 * run["elapsed_s"] / run["frames"], rel=1e-6)
    lr = doc["likelihood_ratio"]
    assert lr["calls"] >= lr["calls_on_numpy"] >= 1 and lr["ratio"] > 0
    assert sum(g["calls"] for g in lr["by_parts"]) == lr["calls"]
    assert sum(g["opencl_ms"] for g in lr["by_parts"]) == pytest.approx(lr["opencl_ms_per_frame"])
    assert sum(g["evaluations"] for g in lr["by_parts"]) == lr["evaluations_per_frame"]
    assert lr["max_abs_diff_nats"] <= lr["tolerance_nats"] + 4.2  # + one point across an edge at most
    sw = doc["sweep"]
    assert [(r["cameras"], r["particles"], r["repeats"]) for r in sw["rows"]] == [(1, 20, 2), (1, 40, 2)]
    assert all(r["track_ms"] == min(r["track_ms_each"]) for r in sw["rows"])
    assert sw["rows"][1]["evaluations_per_frame"] > sw["rows"][0]["evaluations_per_frame"]
    assert doc["skipped"] == ["latency"]
    assert {t["unit"] for t in doc["targets"]} == {"frames/s", "x", "% of ceiling", "% of frame"}
    # the ratios are this run's figures against this run's probe kernel and frame time
    ra, ce = doc["ratios"], doc["ceiling"]
    assert ce["before"]["evals_per_s"] > 0 and ce["after"]["evals_per_s"] > 0
    mean = (ce["before"]["evals_per_s"] + ce["after"]["evals_per_s"]) / 2
    assert ra["ceiling_evals_per_s"] == pytest.approx(mean)
    assert ra["tracker_of_ceiling"] == pytest.approx(
        e2e["likelihood_evals_per_s_tracking"]["median"] / ra["ceiling_evals_per_s"]
    )
    assert lr["ceiling_measured"] and lr["ceiling_evals_per_s"] == ra["ceiling_evals_per_s"]
    assert ra["host_of_frame"] == pytest.approx(ra["host_ms"] * e2e["fps_tracking"]["median"] / 1e3)
    assert ra["host_ms"] == e2e["stages_ms_tracking"]["filter_rest"]["median"]
    text = bench.format_report(result)
    assert "END TO END" in text and "SWEEP" in text and "TARGETS" in text and "RATIOS" in text
    assert "**Ratios**" in bench.format_markdown(result)
    md = bench.format_markdown(result)
    assert "| frames/s (all frames, as `mdcad track` counts) |" in md and "**Sweep**" in md
    assert md.count("\n| 1 | 20 |") == 1 and md.count("\n| 1 | 40 |") == 1
    # the recordings are cached by key and reused
    recs = sorted(p.name for p in (tmp_path / "recordings").iterdir())
    assert recs == ["procedural-walk_c1_0.25s_seed0", "procedural-walk_c2_0.25s_seed0"]
    stamp = (tmp_path / "recordings" / recs[1] / ".complete").stat().st_mtime_ns
    bench.ensure_recording(tmp_path, "procedural-walk", 2, 0.25, 0)
    assert (tmp_path / "recordings" / recs[1] / ".complete").stat().st_mtime_ns == stamp


def run_benchmark_quiet(cfg):
    return bench.run_benchmark(cfg)


def test_machine_speed_probe_reports_a_spread_of_the_repeats():
    from mdcad.bench import machine_speed

    sp = machine_speed(repeats=3)
    assert sp["n"] == 3 and 0 < sp["min"] <= sp["median"] <= sp["max"]


# ------------------------------------------------------------------------------ the kernel ceiling
@pytest.mark.opencl
@pytest.mark.parametrize("m, s, k, chunk", [(37, 203, 3, 4), (16, 1000, 9, 48), (20, 16, 1, 1)])
def test_probe_kernel_computes_what_its_reference_does(m, s, k, chunk):
    """The probe's sums per particle equal the NumPy reference's (padding and the last partial
    chunk included): the ceiling is measured on real arithmetic, not on a kernel that skips it."""
    from mdcad.bench.ceiling import ProbeKernel, _problem, probe_reference
    from mdcad.likelihood.device import choose_device

    points, T = _problem(m, s, k, seed=5)
    kern = ProbeKernel(choose_device().device, k, chunk)
    kern.set_problem(points, T)
    got, want = kern.run(read=True), probe_reference(points, T)
    assert got.shape == (m,) and np.allclose(got, want, rtol=1e-4)
    assert np.all(want > 0) and np.all(want <= s * k)  # each term in [0, alpha^2 = 1]
    assert s < 100 or np.all(want < s * k - 0.1)  # points near parts: not every term is the cutoff


@pytest.mark.opencl
def test_measure_ceiling_reports_each_shape_and_the_best():
    c = bench.measure_ceiling(repeats=2, shapes=((64, 512, 2, 8), (64, 512, 9, 8)))
    assert [r["parts"] for r in c["shapes"]] == [2, 9] and c["repeats"] == 2
    assert c["evals_per_s"] == max(r["evals_per_s"]["median"] for r in c["shapes"]) > 0
    assert all(r["evaluations"] == 64 * 512 * r["parts"] and r["ms"]["n"] == 2 for r in c["shapes"])
    assert bench.measure_ceiling("no-such-device")["error"].startswith("no OpenCL device for the probe")


def test_ratios_are_the_run_figures_against_its_ceiling_and_frame_time():
    result = {
        "ceiling": {"before": {"evals_per_s": 1.0e9}, "after": {"evals_per_s": 3.0e9}},
        "end_to_end": {
            "likelihood_evals_per_s_tracking": {"median": 1.2e9},
            "fps_tracking": {"median": 40.0},
            "stages_ms_tracking": {"likelihood": {"median": 15.0}, "filter_rest": {"median": 6.0}},
            "evaluations_per_tracking_frame": {"median": 1.0e7},
            "fused_frames_per_capture_s": 30.0,
        },
        "likelihood_ratio": {"opencl_evals_per_s": 1.8e9},
    }
    ra = bench.ratios(result)
    assert ra["ceiling_evals_per_s"] == 2.0e9  # the mean of before and after the end-to-end runs
    assert ra["tracker_of_ceiling"] == pytest.approx(0.6) and ra["replay_of_ceiling"] == pytest.approx(0.9)
    assert ra["frame_ms"] == pytest.approx(25.0) and ra["likelihood_of_frame"] == pytest.approx(0.6)
    assert ra["host_of_frame"] == pytest.approx(0.24) and ra["likelihood_ms_at_ceiling"] == pytest.approx(5.0)
    assert ra["host_of_camera_frame"] == pytest.approx(6.0 / (1e3 / 30))
    t = {x["unit"]: x for x in evaluate_targets({"ratios": ra})}
    assert t["% of ceiling"]["met"] and t["% of ceiling"]["measured"] == pytest.approx(60.0)
    assert not t["% of frame"]["met"] and t["% of frame"]["measured"] == pytest.approx(24.0)
    assert bench.ratios({"ceiling": {"before": {"error": "no OpenCL"}}})["tracker_of_ceiling"] is None
