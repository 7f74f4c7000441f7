"""The tracker's configuration sections ``tracker.filter`` and ``tracker.proposals.*``: the
defaults, one clear error per bad key, each proposal switchable off."""

import pytest

from mdcad import config as C
from mdcad.errors import ConfigError


def test_proposal_sections_load_from_yaml_with_their_defaults(tmp_path):
    f = tmp_path / "mdcad.yaml"
    f.write_text("tracker:\n  proposals:\n    feet: {enabled: false}\n    crossed_legs: {frames: 5}\n"
                 "  filter: {foot_top: 0.06}\n")  # fmt: skip
    t = C.load_config(f).tracker
    assert not t.proposals.feet.enabled and t.proposals.feet.margin_m == 0.03
    assert t.proposals.crossed_legs.frames == 5 and t.proposals.crossed_legs.cost_margin == 0.01
    assert t.proposals.heading.enabled and t.proposals.redetect.gain == 0.5
    assert t.filter.foot_top == 0.06 and t.filter.min_points == 30


@pytest.mark.parametrize("text,key,problem", [
    ("tracker: {proposals: {fet: {}}}\n", "tracker.proposals.fet", "unknown key"),
    ("tracker: {proposals: {feet: {frames: 0}}}\n", "tracker.proposals.feet.frames", "must be >= 1"),
    ("tracker: {proposals: {heading: {enabled: 1}}}\n", "tracker.proposals.heading.enabled", "true or false"),
    ("tracker: {proposals: {redetect: {backoff_max: 2}}}\n", "tracker.proposals.redetect.backoff_max",
     ">= backoff_min"),
    ("tracker: {filter: {max_dt_scale: 0.5}}\n", "tracker.filter.max_dt_scale", "must be >= 1"),
    ("tracker: {filter: {torso_prior: [0.1, 0.1]}}\n", "tracker.filter.torso_prior", "6 positive numbers"),
    ("tracker: {thin_by_area: 1}\n", "tracker.thin_by_area", "true or false"),
])  # fmt: skip
def test_a_bad_proposal_key_names_file_and_key(tmp_path, text, key, problem):
    f = tmp_path / "mdcad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as ei:
        C.load_config(f)
    assert ei.value.key == key and problem in ei.value.problem, str(ei.value)
