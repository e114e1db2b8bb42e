"""The paper's calibrated set is tabled beside a study's only when the study calibrates the paper's
target: a user's own curves in a paper profile are another target, to which it is no answer."""
from types import SimpleNamespace

import pytest

from bondcal.core.model import Model
from bondcal.report.sections.inverse import beside_paper
from bondcal.study.results import StudySetup
from bondcal.study.stages.targets import TargetsOutcome

PAPER = {"crushing_displacement_m": 0.450e-3, "crushing_load_N": 58.668}  # Du et al. 2021, Fig. 3


def _ctx(profile, values, series=None, tolerance=0.01, model=None):
    t = TargetsOutcome(dict(values), "values")
    t.series = series
    setup = StudySetup("t", profile=profile, tolerance=tolerance, model=Model(model))
    results = SimpleNamespace(setup=setup, targets=lambda: t)
    return SimpleNamespace(results=results)


@pytest.mark.parametrize("profile", ["paper", "edem", "quick", "fast"])
def test_the_paper_target_in_a_paper_profile_is_tabled_beside_the_paper(profile):
    assert beside_paper(_ctx(profile, PAPER))
    assert beside_paper(_ctx(profile, {k: v * 1.009 for k, v in PAPER.items()}))


@pytest.mark.parametrize("values", [{"crushing_displacement_m": 0.40e-3, "crushing_load_N": 45.0},
                                    {"crushing_displacement_m": 0.450e-3, "crushing_load_N": 58.668 * 1.02}])
def test_a_users_own_target_in_a_paper_profile_is_not(values):
    assert not beside_paper(_ctx("quick", values))
    assert beside_paper(_ctx("quick", values, tolerance=0.25))


def test_other_profiles_and_series_are_not():
    assert not beside_paper(_ctx("reach", PAPER))
    assert not beside_paper(_ctx(None, PAPER))
    assert not beside_paper(_ctx("fast", PAPER, series={"small": object()}))


@pytest.mark.parametrize("granule", [{"granule.diameter": 6e-3}, {"packing.sphere_radius": 0.15e-3},
                                     {"granule.shape": "ellipsoid", "granule.axis_z": 3.0e-3}])
def test_the_paper_target_on_another_granule_is_not(granule):
    """The example curves kept and the granule changed (a 6 mm pellet tried on them) tabled the
    paper's set, the answer for its 3.98 mm granule, beside the study's."""
    assert not beside_paper(_ctx("quick", PAPER, model=granule))
    assert beside_paper(_ctx("quick", PAPER, model={"granule.force_scale": 21.0, "granule.axis_z": 3.0e-3}))
