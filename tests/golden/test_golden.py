"""Golden pose streams: each seeded recording, replayed through ``mdcad track``'s library path,
gives the pose stream stored in ``tests/golden/streams/`` (see ``golden_cases.py``).

A tracker change that changes a stream fails here; if the change is meant, write the streams
again with ``python tools/golden.py --regenerate`` and put the figures it prints in the
commit message (docs/testing.md).

Tolerance: the stored values are rounded as the POSE object rounds them (``dof`` to 1e-5,
``score`` and ``t`` to 1e-4 and 1e-6). On one OpenCL device the stream repeats bit for bit;
a device or compiler that orders a float sum differently can move a value by an ulp and so
flip its last stored digit: a ``dof`` may differ by up to 2e-5 and a ``score`` by 2e-4. The
integers (``seq``, ``points``, the tracker's counters) and ``lost`` must be equal. A larger
difference means the filter drew or kept other particles: the behaviour changed.
"""

from __future__ import annotations

import os

import golden_cases as g
import numpy as np
import pytest

pytestmark = pytest.mark.opencl

DOF_TOL = 2e-5
SCORE_TOL = 2e-4
T_TOL = 2e-6


@pytest.fixture(scope="session")
def golden_cache(request, tmp_path_factory):
    """Where the simulated recordings are kept: pytest's cache folder (shared with
    ``tools/golden.py``; each is simulated again when the simulator's sources change), or a
    temporary folder when the cache is off."""
    cache = getattr(request.config, "cache", None)
    if cache is not None:
        return cache.mkdir("golden")
    return tmp_path_factory.mktemp("golden")


def check_stream(name: str, cache) -> None:
    case = g.CASES[name]
    want = g.load_summary()[name]
    rec = g.cached_recording(case, cache)
    digest = g.recording_digest(rec)
    assert digest == want["recording_sha256"], (
        f"the simulator made another recording of '{name}' than the stream was made of "
        "(python tools/golden.py --regenerate, if the simulator's change is meant)")
    msgs, counters = g.replay(rec, case)
    got = [g.stored(m) for m in msgs]
    expected = g.load_stream(name)
    assert [m["seq"] for m in got] == [m["seq"] for m in expected]
    for a, b in zip(got, expected, strict=True):
        where = f"{name}: seq {b['seq']}"
        assert a["lost"] == b["lost"] and a["points"] == b["points"], where
        assert abs(a["t"] - b["t"]) <= T_TOL, where
        assert abs(a["score"] - b["score"]) <= SCORE_TOL, where
        assert ("dof" in a) == ("dof" in b), where
        if "dof" in b:
            err = np.abs(np.subtract(a["dof"], b["dof"]))
            assert err.max() <= DOF_TOL, f"{where}: dof differs by up to {err.max():.5f} (DOF {err.argmax()})"
    assert counters == {k: want[k] for k in g.COUNTERS}


def test_replays_hold_numpy_below_avx512():
    """The streams are replayed with NumPy's dispatch held at AVX2 (``golden_cases.numpy_pin``):
    its AVX-512 paths round ``sin``/``cos``/``exp`` differently, and a stream made on a CPU
    without AVX-512 did not repeat on one with it (the initialisation of "one-camera" took
    another knee, 0.49 rad away)."""
    import subprocess
    import sys

    code = ("import json; import numpy as np; "
            "from numpy._core._multiarray_umath import __cpu_features__ as f, __cpu_dispatch__ as d; "
            "print(json.dumps(sorted(k for k in d if f.get(k))))")  # fmt: skip
    pin = g.numpy_pin()
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, **pin}, capture_output=True,
                         text=True, check=True)  # fmt: skip
    import json

    enabled = json.loads(out.stdout)
    assert not [f for f in enabled if f.startswith("AVX512") or f == "X86_V4"], enabled
    assert pin[g.PINNED] == "1" and "X86_V4" in pin["NPY_DISABLE_CPU_FEATURES"]


@pytest.fixture
def mocap(mocap_dir, monkeypatch):
    monkeypatch.setenv("MDCAD_MOCAP_DIR", os.fspath(mocap_dir))
    if not (mocap_dir / "dataset-2_run_normal_001.bvh").is_file():
        pytest.skip(f"motion capture clip not found in {mocap_dir}")


def test_golden_walk(opencl_device, golden_cache):
    """A walk on the circle, two opposed cameras."""
    check_stream("walk", golden_cache)


@pytest.mark.data
def test_golden_run(opencl_device, golden_cache, mocap):
    """The motion-capture run clip, two opposed cameras (limb re-detections)."""
    check_stream("run", golden_cache)


def test_golden_backwards(opencl_device, golden_cache):
    """The circle walked backwards (the heading race switching after the initialisation)."""
    check_stream("backwards", golden_cache)


def test_golden_one_camera(opencl_device, golden_cache):
    """A walk seen by one camera (the walking-backwards check re-initialising)."""
    check_stream("one-camera", golden_cache)


def test_golden_partial_view(opencl_device, golden_cache):
    """A walk between two near cameras: the legs leave one camera's view."""
    check_stream("partial-view", golden_cache)


def test_golden_stand(opencl_device, golden_cache):
    """Standing still (the feet picking the first pose's heading)."""
    check_stream("stand", golden_cache)
