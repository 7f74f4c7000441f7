"""Issue 7 item 4: bad files through the command line. Truncated and corrupt PNG frames, ONI files
with a bad magic, truncated, or missing properties (``../shared/data/oni/dummy.oni``), rig.yaml,
subject.yaml and config files with wrong fields or unsafe tags, given to ``mdcad track``,
``mdcad run --config`` and ``mdcad config check``: a clear error naming the file and the problem,
never a traceback, never a hang (every command runs under a timeout)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT = 90


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.pop("NOTIFY_SOCKET", None)
    return e


def mdcad(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mdcad", *args], capture_output=True, text=True, env=env(),
                          cwd=cwd, timeout=TIMEOUT)  # fmt: skip


def problems(r: subprocess.CompletedProcess) -> list[str]:
    """The stderr lines that are not routine log records."""
    return [ln for ln in r.stderr.splitlines() if " INFO " not in ln and ln.strip()]


# ------------------------------------------------------------------------------ the bad files
def _flip(path: Path, start: int, n: int) -> None:
    b = bytearray(path.read_bytes())
    b[start : start + n] = bytes(n)
    path.write_bytes(bytes(b))


def _frame(rec: Path, cam: str, i: int) -> Path:
    return sorted((rec / cam / "depth").iterdir())[i]


def make_cases(base: Path, sim_recording: Path, shared: Path | None) -> list[tuple]:
    """(label, argv, file named in the error, problem text, exit status) per bad input."""
    from mdcad.formats.oni import write_oni
    from mdcad.formats.v1 import save_rig
    from mdcad.geometry import Camera, look_at

    cases = []

    def rec_copy(name: str) -> Path:
        d = base / name
        shutil.copytree(sim_recording, d)
        return d

    track = ["track", "--particles", "100", "--max-frames", "6", "--quiet", "--out", str(base / "o.jsonl")]
    # PNG frames
    r = rec_copy("png_truncated")
    f = _frame(r, "k0", 2)
    f.write_bytes(f.read_bytes()[:400])
    cases.append(("truncated PNG", [*track, str(r)], f, "corrupt or truncated PNG", {1}))
    r = rec_copy("png_corrupt")
    f = _frame(r, "k0", 1)
    _flip(f, 200, 80)
    cases.append(("corrupt PNG data", [*track, str(r)], f, "corrupt or truncated PNG", {1}))
    r = rec_copy("png_not_png")
    f = _frame(r, "k1", 0)
    f.write_bytes(b"this is not an image\n")
    cases.append(("not a PNG", [*track, str(r)], f, "not a PNG file", {1}))
    # rig.yaml / subject.yaml in a recording
    r = rec_copy("rig_type")
    t = (r / "rig.yaml").read_text()
    (r / "rig.yaml").write_text(t.replace("fx: ", "fx: abc #", 1))
    cases.append(("rig.yaml wrong type", [*track, str(r)], r / "rig.yaml", "cameras[0].fx", {78}))
    r = rec_copy("rig_unknown")
    (r / "rig.yaml").write_text((r / "rig.yaml").read_text().replace("  width:", "  widht:", 1))
    cases.append(("rig.yaml unknown field", [*track, str(r)], r / "rig.yaml", "widht: unknown field", {78}))
    r = rec_copy("subject_value")
    t = (r / "subject.yaml").read_text()
    (r / "subject.yaml").write_text("\n".join("  height: -1.5" if "height:" in ln and "_" not in ln
                                              else ln for ln in t.splitlines()) + "\n")  # fmt: skip
    cases.append(("subject.yaml bad height", [*track, str(r)], r / "subject.yaml", "subject.height", {78}))
    r = rec_copy("subject_tag")
    (r / "subject.yaml").write_text('subject: !!python/object/apply:os.system ["touch pwned"]\n')
    cases.append(("subject.yaml python tag", [*track, str(r)], r / "subject.yaml", "python/object", {78}))
    # ONI directories (rig.yaml + k0.oni), written by mdcad's own ONI writer
    cam = Camera(
        "k0", 160, 120, 143.0, 143.0, 79.5, 59.5, 0.001, look_at(np.array([3.0, 0, 1.5]), np.zeros(3))
    )
    depth = np.full((120, 160), 2000, np.uint16)
    good = base / "good.oni"
    write_oni(good, [(33_333 * i, depth) for i in range(10)], 160, 120)
    for label, mutate, problem in (
        ("ONI bad magic", lambda b: b"XXXX" + b[4:], "not an ONI file"),
        ("ONI truncated", lambda b: b[: len(b) // 2], "truncated"),
        ("ONI empty", lambda b: b"", "ONI"),
    ):
        d = base / label.replace(" ", "_")
        d.mkdir()
        save_rig(d / "rig.yaml", [cam])
        (d / "k0.oni").write_bytes(mutate(good.read_bytes()))
        cases.append((label, [*track, str(d)], d / "k0.oni", problem, {1}))
    if shared is not None:
        d = base / "oni_dummy"
        d.mkdir()
        cam_q = Camera("k0", 320, 240, 285.0, 285.0, 159.5, 119.5, 0.001, cam.T_world_camera)
        save_rig(d / "rig.yaml", [cam_q])
        shutil.copy(shared / "oni" / "dummy.oni", d / "k0.oni")
        cases.append(("ONI missing xnCropping", [*track, str(d)], d / "k0.oni", "missing xnCropping", {1}))
    # daemon configs: mdcad config check and mdcad run --config
    rig_bad = base / "rig_type" / "rig.yaml"
    sub_bad = base / "subject_value" / "subject.yaml"
    rec = base / "png_truncated"
    for label, text, named, problem in (
        ("config: rig.yaml wrong type", f"rig: {rig_bad}\ncameras: [{{name: k0, source: oni, path: x.oni}}]",
         rig_bad, "cameras[0].fx"),
        ("config: subject.yaml bad value", f"rig: {rec}/rig.yaml\nsubject: {sub_bad}", sub_bad,
         "subject.height"),
        ("config: python tag", 'server: !!python/object/apply:os.system ["touch pwned"]', None,
         "python/object"),
        ("config: unknown key", "server: {hots: 0.0.0.0}\n", None, "server.hots"),
        ("config: wrong type", "pipeline: {track_queue: many}\n", None, "pipeline.track_queue"),
        ("config: missing rig", "rig: nowhere/rig.yaml\ncameras: [{name: k0, source: oni, path: x.oni}]\n",
         None, "nowhere/rig.yaml"),
        ("config: YAML syntax", "server: {host: [127.0.0.1\n", None, "not valid YAML"),
    ):  # fmt: skip
        c = base / (label.split(": ")[1].replace(" ", "_") + ".yaml")
        c.write_text(text)
        named = named or c
        cases.append((label + " (config check)", ["config", "check", str(c)], named, problem, {78}))
        cases.append((label + " (run)", ["run", "--config", str(c), "--port", "0"], named, problem, {78}))
    return cases


@pytest.fixture(scope="module")
def cases(tmp_path_factory, sim_recording):
    from conftest import DATA

    base = tmp_path_factory.mktemp("badfiles")
    return base, make_cases(base, sim_recording, DATA if DATA.is_dir() else None)


def test_bad_files_give_one_clear_error_each(cases):
    base, todo = cases

    def one(case):
        label, argv, named, problem, codes = case
        t0 = time.monotonic()
        r = mdcad(*argv, cwd=base)
        return case, r, time.monotonic() - t0

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(one, todo))
    failures = []
    for (label, _argv, named, problem, codes), r, _dt in results:
        lines = problems(r)
        why = []
        if r.returncode not in codes:
            why.append(f"exit {r.returncode}, expected {codes}")
        if "Traceback" in r.stderr or "Traceback" in r.stdout:
            why.append("traceback")
        if not any(str(named) in ln and problem in ln for ln in lines):
            why.append(f"no line naming {named} and {problem!r}")
        if why:
            failures.append(f"{label}: {'; '.join(why)}\n  stderr: {r.stderr[-600:]}")
    assert not failures, "\n".join(failures)
    assert not (base / "pwned").exists()
    assert len(results) >= 20


def test_daemon_with_a_broken_oni_camera_reports_it_and_stops_cleanly(tmp_path):
    """`mdcad run` with an `oni` camera whose file is truncated: not a config error (a camera fault:
    the daemon serves and retries with backoff), each failed open is one log line naming the file and
    the problem, no traceback; SIGTERM exits 0 within 2 s."""
    from mdcad.formats.oni import write_oni
    from mdcad.formats.v1 import save_rig
    from mdcad.geometry import Camera, look_at

    cam = Camera(
        "k0", 160, 120, 143.0, 143.0, 79.5, 59.5, 0.001, look_at(np.array([3.0, 0, 1.5]), np.zeros(3))
    )
    save_rig(tmp_path / "rig.yaml", [cam])
    oni = tmp_path / "k0.oni"
    write_oni(oni, [(33_333 * i, np.full((120, 160), 2000, np.uint16)) for i in range(10)], 160, 120)
    oni.write_bytes(oni.read_bytes()[:300])
    cfg = tmp_path / "mdcad.yaml"
    cfg.write_text(f"rig: rig.yaml\ncameras: [{{name: k0, source: oni, path: {oni}}}]\n"
                   "pipeline: {reconnect_initial_s: 0.2}\n")  # fmt: skip
    p = subprocess.Popen([sys.executable, "-m", "mdcad", "run", "--config", str(cfg), "--port", "0"],
                         stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, env=env(), text=True)  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(p.stderr.readline, "")), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 60
        while sum("open failed" in ln for ln in lines) < 2 and time.monotonic() < end:
            assert p.poll() is None, "".join(lines)
            time.sleep(0.1)
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        rc = p.wait(10)
        dt = time.monotonic() - t0
        reader.join(5)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
    text = "".join(lines)
    assert "Traceback" not in text
    opens = [ln for ln in lines if "open failed" in ln]
    assert len(opens) >= 2, text[-2000:]
    assert all(str(oni) in ln and "truncated" in ln for ln in opens), opens
    assert rc == 0 and dt < 2.0, (rc, dt)
