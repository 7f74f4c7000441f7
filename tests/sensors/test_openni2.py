"""The ``openni2`` source against the real system libOpenNI2 (DummyDevice in a hermetic driver folder).

OpenNI2 can crash or hang in-process, so every test that loads it runs a small Python snippet in
a subprocess with a timeout and reads its JSON output: a crash or hang fails the test instead of
killing pytest. Skipped with a reason when libOpenNI2 or the ``openni`` binding is missing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from mdcad.errors import SourceError
from mdcad.sensors import base
from mdcad.sensors.openni2 import LIB_NAME, OpenNI2Error, find_library_dir, hermetic_driver_dir

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.openni


def _openni_missing() -> str | None:
    try:
        import openni.openni2  # noqa: F401
    except ImportError:
        return "the Python binding 'openni' is not installed"
    if find_library_dir() is None:
        return "libOpenNI2 is not installed (apt install libopenni2-0 libopenni2-dev)"
    try:
        d = hermetic_driver_dir()
    except OpenNI2Error as exc:
        return str(exc)
    for p in sorted(d.rglob("*"), reverse=True):
        p.unlink() if not p.is_dir() else p.rmdir()
    d.rmdir()
    return None


MISSING = _openni_missing()
needs_openni = pytest.mark.skipif(MISSING is not None, reason=MISSING or "")


def run_openni(code: str, tmp_path: Path, timeout: float = 30.0) -> dict:
    """Run ``code`` in a fresh interpreter (with a hermetic driver folder in ``DRIVERS``) and return
    the JSON object it prints last. A crash, a non-zero exit or a hang fails the test."""
    prelude = textwrap.dedent(
        """
        import json, sys, time
        import numpy as np
        from mdcad.sensors.openni2 import hermetic_driver_dir
        DRIVERS = str(hermetic_driver_dir(base=sys.argv[1]))
        def emit(obj):
            print("JSON:" + json.dumps(obj), flush=True)
        """
    )
    script = prelude + textwrap.dedent(code)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("OPENNI2_REDIST64", None)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", script, str(tmp_path)],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
            cwd=str(tmp_path),
        )
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"OpenNI2 snippet hung for more than {timeout} s; output: {exc.stdout!r} {exc.stderr!r}")
    if proc.returncode != 0:
        why = f"exited with {proc.returncode} (negative = signal)"
        pytest.fail(f"OpenNI2 snippet {why}:\n{proc.stderr[-3000:]}")
    lines = [ln[5:] for ln in proc.stdout.splitlines() if ln.startswith("JSON:")]
    assert lines, f"no JSON output; stdout={proc.stdout[-2000:]!r} stderr={proc.stderr[-2000:]!r}"
    return json.loads(lines[-1])


def test_construction_never_touches_hardware():
    s = base.create("openni2", "k0", uri="1d27/0601@9/9", lib_dir="/nonexistent")
    assert not s.online and s.stats.frames == 0
    with pytest.raises(SourceError, match="libOpenNI2.so not found in /nonexistent|binding 'openni' is not"):
        s.open()
    assert s.stats.errors == 1 and "not found" in s.stats.last_error
    with pytest.raises(SourceError, match="not open"):
        s.read(0.01)
    s.close()
    s.close()


@needs_openni
def test_hermetic_driver_dir_layout(tmp_path):
    d = hermetic_driver_dir(base=str(tmp_path))
    assert (d / LIB_NAME).resolve().name.startswith("libOpenNI2.so")
    drivers = sorted(p.name for p in (d / "OpenNI2" / "Drivers").iterdir())
    assert drivers == ["libDummyDevice.so.0", "libOniFile.so.0"]
    assert find_library_dir(d) == d
    assert find_library_dir(tmp_path / "nothing") is None
    with pytest.raises(OpenNI2Error, match="libNoSuch.so.0"):
        hermetic_driver_dir(("NoSuch",), base=str(tmp_path))


@needs_openni
def test_dummy_device_through_the_source(tmp_path):
    out = run_openni(
        """
        from mdcad.sensors.base import create
        from mdcad.sensors.openni2 import manager
        from mdcad.geometry import Camera
        cam = Camera("k0", 320, 240, 287.9, 287.9, 159.5, 119.5)
        s = create("openni2", "k0", cam, uri="Dummy", lib_dir=DRIVERS)
        res = {"online_before": s.online}
        s.open()
        res["refs"] = manager.refs
        frames = []
        t0 = time.monotonic()
        while len(frames) < 4 and time.monotonic() - t0 < 5:
            f = s.read(1.0)
            if f is not None:
                frames.append(f)
        d = frames[-1].depth_m
        disc = d[1:][d[1:] > 0]
        res.update(
            n=len(frames), shape=list(d.shape), dtype=str(d.dtype), row0=np.unique(d[0]).tolist(),
            disc_min=float(disc.min()), disc_max=float(disc.max()), disc_px=int(disc.size),
            seq=[f.seq for f in frames], dev=[f.device_ts for f in frames],
            host=[f.host_ts for f in frames], t_is_host=all(f.t == f.host_ts for f in frames),
            writable=bool(d.flags.writeable and d.flags.owndata or d.base is None),
            online=s.online, info=s.device_info, stats=[s.stats.frames, s.stats.rejected, s.stats.dropped],
        )
        s.close()
        res["refs_after"] = manager.refs
        res["online_after"] = s.online
        s.open()  # callable again after close
        f = s.read(1.0)
        res["reopen_seq"] = f.seq if f else None
        s.close()
        emit(res)
        """,
        tmp_path,
    )
    assert out["online_before"] is False and out["online"] is True and out["online_after"] is False
    assert out["n"] == 4 and out["shape"] == [240, 320] and out["dtype"] == "float32"
    assert out["row0"] == [2.0]  # row 0 = 2000 mm
    assert 0.9 <= out["disc_min"] <= out["disc_max"] <= 1.1 and out["disc_px"] > 50  # the ~1000 mm disc
    seq, dev = out["seq"], out["dev"]
    assert all(b > a for a, b in zip(seq, seq[1:], strict=False))
    # DummyDevice stamps frameIndex * 33000 us
    assert dev == pytest.approx([k * 0.033 for k in seq], abs=1e-9)
    assert all(b > a for a, b in zip(out["host"], out["host"][1:], strict=False)) and out["t_is_host"]
    assert out["info"]["uri"] == "Dummy" and out["info"]["serial"] is None
    assert out["stats"][0] == 4 and out["stats"][1] == 0 and out["stats"][2] == seq[-1] - seq[0] - 3
    assert out["refs"] == 1 and out["refs_after"] == 0
    assert out["reopen_seq"] is not None


@needs_openni
def test_missing_devices_and_serials_give_clear_errors(tmp_path):
    out = run_openni(
        """
        from mdcad.sensors.base import create
        from mdcad.errors import SourceError
        res = {}
        for key, opts in {"uri": {"uri": "1d27/0601@1/7"}, "serial": {"serial": "1208250015"},
                          "any": {}}.items():
            s = create("openni2", "cam" + key, lib_dir=DRIVERS, **opts)
            t0 = time.monotonic()
            try:
                s.open()
                res[key] = "opened"
            except SourceError as exc:
                res[key] = str(exc)
            res[key + "_s"] = time.monotonic() - t0
            s.close()
        emit(res)
        """,
        tmp_path,
    )
    assert out["uri"].startswith("camera 'camuri': cannot open OpenNI2 device 1d27/0601@1/7")
    assert "no OpenNI2 device with serial '1208250015'" in out["serial"] and "no devices" in out["serial"]
    assert "no devices found" in out["any"]
    assert max(out["uri_s"], out["serial_s"], out["any_s"]) < 5


@needs_openni
def test_shape_mismatch_with_the_rig_is_refused_at_open(tmp_path):
    out = run_openni(
        """
        from mdcad.sensors.base import create
        from mdcad.errors import SourceError
        from mdcad.geometry import Camera, KINECT_V1
        s = create("openni2", "k0", Camera("k0", **KINECT_V1), uri="Dummy", lib_dir=DRIVERS)
        try:
            s.open()
            emit({"err": None})
        except SourceError as exc:
            emit({"err": str(exc), "online": s.online})
        """,
        tmp_path,
    )
    assert "device delivers 320x240 but the rig says 640x480" in out["err"] and out["online"] is False


@needs_openni
def test_a_stream_that_stops_under_the_source_faults_and_reopens(tmp_path):
    out = run_openni(
        """
        from mdcad.sensors.base import create
        from mdcad.errors import SourceError
        s = create("openni2", "k0", uri="Dummy", lib_dir=DRIVERS, stall_s=0.6)
        s.open()
        first = [s.read(1.0) is not None for _ in range(3)]
        s._stream.stop()  # the device stops delivering (as when it is unplugged)
        time.sleep(0.15)
        t0 = time.monotonic()
        err = None
        try:
            while time.monotonic() - t0 < 5:
                s.read(0.2)
        except SourceError as exc:
            err = str(exc)
        res = {"first": first, "err": err, "after": time.monotonic() - t0, "online": s.online,
               "errors": s.stats.errors}
        s.open()
        res["reopened"] = s.read(1.0) is not None
        s.close()
        emit(res)
        """,
        tmp_path,
    )
    assert out["first"] == [True, True, True]
    assert "no frame for" in out["err"] and "stalled or unplugged" in out["err"] and out["after"] < 2.0
    assert out["online"] is False and out["errors"] == 1 and out["reopened"] is True


@needs_openni
def test_record_the_dummy_device_to_oni(tmp_path):
    out = run_openni(
        """
        import yaml
        from mdcad.geometry import Camera
        from mdcad.formats.v1 import save_rig
        from mdcad.formats.convert import record_sources
        from mdcad.formats.oni import read_oni
        save_rig("rig.yaml", [Camera("d0", 320, 240, 287.9, 287.9, 159.5, 119.5)])
        cam = {"name": "d0", "source": "openni2", "uri": "Dummy", "options": {"lib_dir": DRIVERS}}
        cfg = {"rig": "rig.yaml", "cameras": [cam]}
        with open("mdcad.yaml", "w") as fh:
            yaml.safe_dump(cfg, fh)
        # 1 s, longer where a loaded machine took most of it to open the device
        for seconds in (1.0, 3.0, 9.0):
            t0 = time.monotonic()
            counts = record_sources("mdcad.yaml", f"rec{seconds:g}", "oni", seconds=seconds)
            took = time.monotonic() - t0
            if counts.get("d0", 0) >= 10:
                break
        f = read_oni(f"rec{seconds:g}/d0.oni")
        node = f.check_playable()
        ts = [r.ts_us for r in node.frames]
        _ts, last = f.read_depth(node, len(ts) - 1)
        emit({"counts": counts, "took": took, "ts": ts, "row0": np.unique(last[0]).tolist(),
              "size": [node.width, node.height], "seconds": seconds})
        """,
        tmp_path,
    )
    n = out["counts"]["d0"]
    ts = out["ts"]
    seconds = out["seconds"]
    # it records for the time asked (no longer than its threads' join bound) ...
    assert n == len(ts) >= 10 and seconds <= out["took"] < seconds + 10 and out["size"] == [320, 240]
    # ... frames stamped from the start, in order, none after the time asked (+ one frame)
    assert (
        0 <= ts[0] < seconds * 1e6
        and all(b > a for a, b in zip(ts, ts[1:], strict=False))
        and ts[-1] <= seconds * 1e6 + 100_000
    )
    assert out["row0"] == [2000]  # DummyDevice's row 0, stored in mm


@needs_openni
def test_exit_with_sources_still_open_is_clean(shared_data, tmp_path):
    # the manager closes every open device and file in the safe order at exit, then unloads OpenNI2
    oni = shared_data / "oni" / "rerecorded.oni"
    out = run_openni(
        f"""
        from mdcad.sensors.base import create
        from mdcad.sensors.openni2 import manager
        a = create("oni", "r", path={str(oni)!r}, loop=True, lib_dir=DRIVERS)
        b = create("openni2", "d", uri="Dummy", lib_dir=DRIVERS)
        a.open()
        b.open()
        n = sum(x.read(0.5) is not None for _ in range(3) for x in (a, b))
        emit({{"frames": n, "refs": manager.refs}})
        """,
        tmp_path,
    )
    assert out == {"frames": 6, "refs": 2}
