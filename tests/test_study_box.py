"""A [factors] range no built-in run can take is refused at config load, before the screening
stores a campaign of failed runs (it used to fail run by run, then stop the ANOVA)."""

import pytest

from bondcal.core.errors import ConfigError
from bondcal.study.config import load
from bondcal.study.template import render


def _study(tmp_path, edits, profile="quick"):
    text = render(profile)
    for old, new in edits:
        assert old in text
        text = text.replace(old, new, 1)
    p = tmp_path / "study.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("edits, words", [
    # the paper's bond radius in mm, written as metres
    ([("low = 0.00016  # m", "low = 0.16  # m"), ("high = 0.00024  # m", "high = 0.24  # m")],
     ['[factors."bond.radius"] low = 0.16', "not smaller than half the granule"]),
    # a stiffness whose time step needs 1e13 steps
    ([("high = 9.6e+09  # N/m^3", "high = 9.6e+25  # N/m^3")],
     ['[factors."bond.normal_stiffness_per_area"] high = 9.6e+25', "BONDCAL_MAX_STEPS"]),
])
def test_an_end_of_the_box_no_run_can_take_is_refused_naming_the_factor(tmp_path, edits, words):
    with pytest.raises(ConfigError) as exc:
        load(_study(tmp_path, edits))
    for w in words:
        assert w in str(exc.value)
    assert not (tmp_path / "store.sqlite").exists()


def test_a_box_of_granule_sizes_is_checked_at_its_small_end(tmp_path):
    text = render("quick")
    p = tmp_path / "study.toml"
    p.write_text(text + '\n[factors."granule.diameter"]\nlow = 3.98e-6\nhigh = 0.00398\n')
    with pytest.raises(ConfigError, match=r'\[factors\."granule\.diameter"\] low = 3\.98e-06.*not larger'):
        load(p)


@pytest.mark.parametrize("profile", ["quick", "paper", "reach", "fast", "series"])
def test_every_profile_box_passes(tmp_path, profile):
    """The check refuses what no run takes, not the profiles' own boxes."""
    from bondcal.study.template import write_study

    load(write_study(tmp_path / profile, profile))
