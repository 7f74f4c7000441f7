"""``tools/gpu-check``: the one-shot GPU check, run dry on this machine's OpenCL platform."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "gpu-check"


@pytest.mark.opencl
@pytest.mark.slow
def test_dry_run_writes_one_log_with_every_step(tmp_path):
    env = dict(os.environ, PYTHON=sys.executable)
    r = subprocess.run(["bash", str(SCRIPT), "--dry-run", "--quick", "--out", str(tmp_path)], env=env,
                       capture_output=True, text=True, timeout=1200)  # fmt: skip
    log = (tmp_path / "log.txt").read_text()
    assert r.returncode == 0, log[-3000:]
    assert "mode dry-run" in log and "launch shape: vec" in log
    for name in ("devices", "health", "kernel-tests", "bench-likelihood"):
        assert f"{name}: rc=0" in log, name
    assert log.rstrip().endswith("gpu-check: done, every step passed")
    assert (tmp_path / "junit.xml").is_file() and (tmp_path / "bench_likelihood.json").is_file()


def test_unknown_argument_is_one_line_and_exit_2(tmp_path):
    r = subprocess.run(["bash", str(SCRIPT), "--bogus"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.strip() == "gpu-check: unknown argument '--bogus' (see --help)"
