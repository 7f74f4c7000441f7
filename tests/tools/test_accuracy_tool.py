"""tools/accuracy.py: the cases' command lines and the recordings they share (the commands
themselves are replaced by a recorder; docs/accuracy.md has the real runs)."""

from __future__ import annotations

import importlib.util
import json
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("accuracy_tool", ROOT / "tools" / "accuracy.py")
accuracy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(accuracy)

EVAL = {"markers": {m: {"mean": 0.03, "lt_0.10": 100.0, "ge_0.20": 0.0}
                    for m in ("RW", "LW", "RA", "LA", "Avg")}}


@pytest.fixture
def commands(monkeypatch):
    """Record every command; ``simulate`` makes its recording (slowly, so parallel jobs overlap)."""
    seen: list[list[str]] = []
    lock = threading.Lock()

    def sh(cmd):
        verb = cmd[3]
        with lock:
            seen.append(cmd)
        if verb == "simulate":
            out = Path(cmd[4])
            out.mkdir(parents=True, exist_ok=False)  # a second simulate of one recording fails here
            threading.Event().wait(0.05)
            (out / "groundtruth.csv").write_text("t\n")
        elif verb == "eval":
            Path(cmd[cmd.index("--json") + 1]).write_text(json.dumps(EVAL))
        return "frames 1\n"

    monkeypatch.setattr(accuracy, "sh", sh)
    return seen


def test_every_group_names_known_cases_and_all_holds_every_case():
    for group, cases in accuracy.GROUPS.items():
        assert set(cases) <= set(accuracy.CASES), group
    assert set(accuracy.GROUPS["all"]) == set(accuracy.CASES)


def test_body_cases_simulate_their_size_once_and_share_the_recording(tmp_path, commands):
    jobs = [("body-short", 5), ("body-short-nosubject", 5), ("body-slim", 5), ("circle2", 5)]
    with ThreadPoolExecutor(max_workers=4) as ex:
        list(ex.map(lambda cs: accuracy.run_case(tmp_path, cs[0], cs[1], 100), jobs))
    sims = {Path(c[4]).name: c for c in commands if c[3] == "simulate"}
    assert sorted(sims) == ["circle-walk-body-short_5", "circle-walk-body-slim_5", "circle-walk_5"]
    short, slim, plain = (sims[f"circle-walk{n}_5"] for n in ("-body-short", "-body-slim", ""))
    assert short[short.index("--height") + 1] == "1.3" and "--girth" not in short
    assert slim[slim.index("--girth") + 1] == "0.8,0.85" and "--height" not in slim
    assert "--height" not in plain and "--girth" not in plain
    tracks = {Path(c[c.index("--out") + 1]).name: c for c in commands if c[3] == "track"}
    assert "--no-subject" in tracks["body-short-nosubject_5.jsonl"]
    assert "--no-subject" not in tracks["body-short_5.jsonl"]
    assert tracks["body-short_5.jsonl"][4] == tracks["body-short-nosubject_5.jsonl"][4]  # one recording


def test_an_existing_recording_is_not_simulated_again(tmp_path, commands):
    accuracy.run_case(tmp_path, "body-tall", 7, 100)
    accuracy.run_case(tmp_path, "body-tall-nosubject", 7, 100)
    assert [c[3] for c in commands] == ["simulate", "track", "eval", "track", "eval"]
