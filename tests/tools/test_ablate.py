"""tools/ablate.py: every mechanism's off-configuration is one mdcad accepts and switches
something from its default, and the table reads the runs' summaries as they are."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from mdcad.config import parse_config

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("ablate_tool", ROOT / "tools" / "ablate.py")
ablate = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ablate)


def _leaves(obj, doc):
    """``(value in obj, value in doc)`` for every key of ``doc`` (a nested mapping)."""
    for k, v in doc.items():
        yield from _leaves(getattr(obj, k), v) if isinstance(v, dict) else [(getattr(obj, k), v)]


@pytest.mark.parametrize("name", list(ablate.MECHANISMS))
def test_each_off_configuration_is_valid_and_changes_a_default(name):
    doc = ablate.MECHANISMS[name][1]
    default, configured = parse_config({}), parse_config(doc)
    for (before, off), (after, _) in zip(_leaves(default, doc), _leaves(configured, doc)):
        assert after == off and before != off, (name, before, after)


def test_key_names_the_switch():
    assert ablate._key({"fusion": {"hold_s": 0.0}}) == "fusion.hold_s: 0.0"
    assert ablate._key({"tracker": {"proposals": {"feet": {"enabled": False}}}}) == \
        "tracker.proposals.feet.enabled: false"
    assert ablate._key({"fusion": {"candidates": 0}, "tracker": {"candidates": False}}) == \
        "fusion.candidates: 0, tracker.candidates: false"


def _summary(path, mean, runs):
    path.mkdir(parents=True)
    o = {"runs": len(runs), "mean": mean, "lt_0.10": 30.0, "ge_0.20": 60.0, "lost_pct": 20.0, "mean_all": 0.3}
    (path / "summary.json").write_text(json.dumps({
        "overall": {"c2_given": o},
        "runs": [{"case": c, "config": "c2_given", "mean": m} for c, m in runs.items()]}))


def test_table_counts_the_runs_that_moved(tmp_path):
    _summary(tmp_path / "defaults", 0.4, {"a": 0.1, "b": 0.2, "c": None})
    _summary(tmp_path / "feet", 0.45, {"a": 0.104, "b": 0.3, "c": 0.5})
    a = ablate._args(["--out", str(tmp_path), "--table-only"])
    text = ablate.table(a, ["feet", "support"])  # support has no run: left out
    lines = text.splitlines()
    assert len(lines) == 4
    assert lines[2].startswith("| none (the defaults) | 3 | 0.400 | 30.0 | 60.0 | 20.0 | 0.300 |")
    assert lines[3] == ("| feet cue (`tracker.proposals.feet.enabled: false`) | 3 | 0.450 | 30.0 | 60.0 | "
                        "20.0 | 0.300 | 1 |")  # a moved by 0.004 (no), b by 0.1 (yes), c had no mean


def test_unknown_mechanism_is_one_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        ablate._args(["--out", "x", "--only", "nosuch"])
    assert e.value.code == 2
    assert "unknown mechanism 'nosuch'" in capsys.readouterr().err


def test_table_without_defaults_says_so(tmp_path):
    a = ablate._args(["--out", str(tmp_path), "--table-only"])
    with pytest.raises(SystemExit, match="no defaults run"):
        ablate.table(a, ["feet"])
