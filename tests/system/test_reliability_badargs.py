"""Bad command-line input (``docs/reliability.md``, section 11): every row of the table there is a case
here, run through ``mdcad.cli.main`` (``mdcad run`` as a subprocess): the documented exit status, one
stderr line naming the problem, no traceback, and an existing output file left as it was. Then what
needs a process of its own: Ctrl-C on ``mdcad track`` writes the outputs of the frames done, and
``mdcad listen`` started before its daemon gets through."""

from __future__ import annotations

import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
KEEP = '{"class":"POSE","t":0.0,"seq":0}\n'

#: (command as in the docs' table, exit status, what stderr says). Placeholders: REC a recording,
#: X an existing file that must stay as it was, OUT a new directory, BIN a binary file, TXT a text
#: file that is no BVH, CUT poses whose last line was cut, FREE a UDP port nothing listens on.
CASES = [
    ("mdcad track REC --out X --particles -5", 2, "argument --particles: must be >= 10, got -5"),
    ("mdcad track REC --out X --max-frames -1", 2, "argument --max-frames: must be >= 1, got -1"),
    ("mdcad track REC --out X --cameras k0,", 2, "argument --cameras: expected comma-separated names"),
    ("mdcad track REC --out X --cameras k0,k0", 2, "argument --cameras: a name is repeated in 'k0,k0'"),
    ("mdcad track REC --out X --seed -1", 2, "argument --seed: must be >= 0, got -1"),
    ("mdcad track REC --out X --cameras k9", 1, "unknown camera(s) 'k9' (cameras: k0, k1)"),
    ("mdcad track REC --out X --bvh x.txt", 1, "BVH output must end in .bvh"),
    ("mdcad track REC --out X --preview x.gif", 1, "preview must be .mp4, .avi or .png"),
    ("mdcad track REC --out OUT/missing/x.jsonl --bvh OUT/none/x.bvh", 1, "directory does not exist"),
    ("mdcad track BIN --out X", 1, "not a recording directory"),
    ("mdcad track REC --out REC", 1, "is a directory"),
    ("mdcad track REC --out X --device no-such-device", 1,
     "tracker.device: OpenCL device 'no-such-device' matches no device"),
    ("mdcad simulate OUT --motion BIN", 1, "not a BVH file (not text: byte"),
    ("mdcad simulate OUT --motion TXT", 1, "no MOTION section"),
    ("mdcad simulate OUT --cameras 0", 2, "argument --cameras: must be 1-16, got 0"),
    ("mdcad simulate OUT --seconds -1", 2, "argument --seconds: must be > 0, got -1"),
    ("mdcad simulate OUT --height 3", 2, "argument --height: height 3.0 is outside [0.9, 2.3]"),
    ("mdcad simulate REC", 78, "output exists and is not an empty directory"),
    ("mdcad listen --host nosuch.invalid", 1, "cannot resolve the daemon's address 'nosuch.invalid'"),
    ("mdcad listen --port 99999", 2, "argument --port: must be 1-65535, got 99999"),
    ("mdcad listen --port 0", 2, "argument --port: must be 1-65535, got 0"),
    ("mdcad listen --count 0", 2, "argument --count: must be >= 1, got 0"),
    ("mdcad listen --timeout 0", 2, "argument --timeout: must be > 0, got 0"),
    ("mdcad listen --port FREE --timeout 0.5 --out X", 1, "no answer from an mdcad daemon at udp"),
    ("mdcad listen --out OUT/missing/x.jsonl", 1, "directory does not exist"),
    ("mdcad eval REC BIN", 1, "not a JSON-lines file (byte"),
    ("mdcad eval REC TXT", 1, "line 1: not JSON"),
    ("mdcad eval REC CUT", 0, "line 3 is cut short"),
    ("mdcad eval REC CUT --max-dt 0", 2, "argument --max-dt: must be > 0, got 0"),
    ("mdcad eval REC CUT --json OUT/missing/t.json", 1, "directory does not exist"),
    ("mdcad record OUT --from REC --seconds -1", 2, "argument --seconds: must be > 0, got -1"),
    ("mdcad record OUT --from BIN/none", 1, "--from: no such recording directory or config file"),
    ("mdcad record REC --from REC", 1, "output exists and is not an empty directory"),
    ("mdcad view REC --cameras k0,", 2, "argument --cameras: expected comma-separated names"),
    ("mdcad view REC --particles 5", 2, "argument --particles: must be >= 10, got 5"),
    ("mdcad health --port 99999", 2, "argument --port: must be 1-65535, got 99999"),
    ("mdcad config check BIN", 78, "cannot read: 'utf-8' codec can't decode byte"),
    ("mdcad bench --runs 0", 2, "--runs must be >= 1, got 0"),
    ("mdcad run --port 99999", 2, "argument --port: must be 0-65535, got 99999"),
    ("MDCAD_CL_DEVICE=no-such-device mdcad run --port FREE", 78,
     "MDCAD_CL_DEVICE: OpenCL device 'no-such-device' matches no device"),
    ("mdcad run --config BIN --port FREE", 78, "cannot read: 'utf-8' codec can't decode byte"),
]


@pytest.fixture(scope="module")
def places(tmp_path_factory, request) -> dict:
    """The placeholders' files (the recording is the session's ``sim_recording``)."""
    base = tmp_path_factory.mktemp("badargs")
    rec = request.getfixturevalue("sim_recording")
    (base / "garbage.bvh").write_bytes(bytes(range(128, 256)) * 4)
    (base / "text.bvh").write_text("this is not a motion\n")
    cut = base / "cut.jsonl"
    cut.write_text('{"class":"POSE","t":0.0,"seq":0}\n{"class":"POSE","t":0.033,"seq":1}\n{"class":"PO')
    return {"REC": str(rec), "BIN": str(base / "garbage.bvh"), "TXT": str(base / "text.bvh"), "CUT": str(cut)}


def _expand(command: str, places: dict, tmp_path: Path) -> tuple[dict, list[str]]:
    from mdcad.server.client import free_udp_port

    env, words = {}, shlex.split(command)
    while "=" in words[0]:
        k, v = words.pop(0).split("=", 1)
        env[k] = v
    assert words[0] == "mdcad"
    subs = {**places, "X": str(tmp_path / "x.jsonl"), "OUT": str(tmp_path / "out")}
    subs["FREE"] = str(free_udp_port())
    pattern = re.compile("|".join(sorted(map(re.escape, subs), key=len, reverse=True)))
    return env, [pattern.sub(lambda m: subs[m.group(0)], w) for w in words[1:]]


def _main(argv: list[str], capsys) -> tuple[int, str, str]:
    from mdcad.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:  # the parser refused an argument
        code = exc.code
    out = capsys.readouterr()
    return int(code), out.out, out.err


def _no_dns(host, *args, **kw):
    """``socket.getaddrinfo`` that answers ``*.invalid`` as a resolver would, without asking one
    (this suite sends nothing beyond loopback)."""
    if str(host).endswith(".invalid"):
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")
    return _real_getaddrinfo(host, *args, **kw)


_real_getaddrinfo = socket.getaddrinfo


@pytest.mark.parametrize("command, code, message", CASES, ids=[c[0] for c in CASES])
def test_bad_input_gets_one_line_and_its_exit_status(command, code, message, places, tmp_path, capsys,
                                                     monkeypatch):  # fmt: skip
    x = tmp_path / "x.jsonl"
    x.write_text(KEEP)
    env, argv = _expand(command, places, tmp_path)
    if argv[0] == "run":  # the daemon: a process of its own
        e = {**os.environ, "PYTHONPATH": str(ROOT), **env}
        e.pop("NOTIFY_SOCKET", None)
        r = subprocess.run([sys.executable, "-m", "mdcad", *argv], capture_output=True, text=True, env=e,
                           timeout=120)  # fmt: skip
        got, err = r.returncode, r.stderr
    else:
        for k, v in env.items():
            monkeypatch.setenv(k, v)
        monkeypatch.setattr(socket, "getaddrinfo", _no_dns)
        got, _, err = _main(argv, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip() and " INFO " not in ln]
    assert got == code, err
    assert "Traceback" not in err
    assert any(message in ln for ln in lines), err
    if code != 0:
        assert len(lines) == 1, err  # one line
        assert lines[0].startswith(f"mdcad {argv[0]}: "), err
    assert x.read_text() == KEEP  # an existing output is never truncated
    assert not [p.name for p in tmp_path.iterdir() if ".partial-" in p.name]  # no temporary left


def test_every_row_of_the_docs_table_is_a_case():
    text = (ROOT / "docs" / "reliability.md").read_text()
    section = text.split("## 11. Bad command-line input", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([^`]+)` \| (\d+) \| (.+) \|$", section, re.M)
    assert rows, "the table of docs/reliability.md section 11 is missing"
    documented = {(cmd, int(code)) for cmd, code, _ in rows}
    assert documented == {(c, k) for c, k, _ in CASES} | {(INTERRUPT, 130)}
    for cmd, _, said in rows:  # the message shown is the one tested
        want = next((m for c, _, m in CASES if c == cmd), INTERRUPT_SAYS)
        assert want in said.replace("\\|", "|"), (cmd, said)


# ------------------------------------------------------------------------------ Ctrl-C on mdcad track
INTERRUPT = "mdcad track REC --out X --bvh B.bvh --preview P.png, Ctrl-C"
INTERRUPT_SAYS = "interrupted after"


def test_ctrl_c_on_track_writes_the_outputs_of_the_frames_done(places, tmp_path):
    x, bvh, png = tmp_path / "x.jsonl", tmp_path / "b.bvh", tmp_path / "p.png"
    x.write_text(KEEP)
    bvh.write_text("old\n")
    e = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "mdcad", "track", places["REC"], "--out", str(x), "--bvh", str(bvh),
           "--preview", str(png), "--particles", "300"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=e)
    try:
        tmp = tmp_path / f".x.jsonl.partial-{proc.pid}.jsonl"
        end = time.monotonic() + 120
        while time.monotonic() < end and proc.poll() is None:
            if tmp.is_file() and tmp.read_text().count("\n") >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "tracking ended before it could be interrupted"
        assert x.read_text() == KEEP and bvh.read_text() == "old\n"  # nothing replaced while it runs
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    said = re.search(r"interrupted after (\d+) frames: the poses, BVH and preview of those frames", err)
    assert said, err
    n = int(said[1])
    lines = x.read_text().splitlines()
    assert len(lines) == n >= 3 and all(ln.startswith('{"class":"POSE"') for ln in lines)
    assert f"poses: {n} frames written to {x}" in out and "bvh: " in out and f"preview: {n} frames" in out
    assert bvh.read_text().startswith("HIERARCHY") and png.stat().st_size > 0
    assert not [p.name for p in tmp_path.iterdir() if ".partial-" in p.name]


# ------------------------------------------------------------------------------ listen before the daemon
def test_listen_started_before_the_daemon_gets_poses(tmp_path):
    from mdcad.server.client import free_udp_port

    port = free_udp_port()
    e = {**os.environ, "PYTHONPATH": str(ROOT)}
    e.pop("NOTIFY_SOCKET", None)
    out = tmp_path / "poses.jsonl"
    listen = subprocess.Popen([sys.executable, "-m", "mdcad", "listen", "--port", str(port), "--count", "3",
                               "--timeout", "240", "--out", str(out)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=e)  # fmt: skip
    daemon = None
    try:
        time.sleep(1.5)  # the listener's first WATCHes go nowhere
        assert listen.poll() is None, listen.communicate()[1]
        with open(tmp_path / "daemon.log", "w") as log:
            daemon = subprocess.Popen([sys.executable, "-m", "mdcad", "run", "--port", str(port)],
                                      stdout=subprocess.DEVNULL, stderr=log, env=e)  # fmt: skip
        _, err = listen.communicate(timeout=240)
        assert listen.returncode == 0, err + (tmp_path / "daemon.log").read_text()[-2000:]
        poses = out.read_text().splitlines()
        assert len(poses) == 3 and all('"class":"POSE"' in p for p in poses)
        assert "3 poses written to" in err
    finally:
        for p in (listen, daemon):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
