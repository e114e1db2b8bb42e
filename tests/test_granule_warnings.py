"""The paper's settings carried to a user's own granule (bondcal.study.granule): one warning each.

A 2.5 mm prill studied from the fast profile kept ``granule.force_scale = 21`` (fitted to EDEM on
the paper's 3.98 mm granule) and, with 0.15 mm fraction spheres, the paper's bond-radius box
0.16-0.24 mm, above every sphere: `bondcal run` said nothing of either (the engine noted the
overlapping disks in each run's diagnostics only).
"""

from __future__ import annotations

import json
import math
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.core.model import Model
from bondcal.core.parameters import PARAMETERS
from bondcal.study.granule import bond_radius_box_warning, force_scale_warning, other_granule

PAPER_SPHERE_M = PARAMETERS["packing.sphere_radius"].default


@given(d=st.floats(1.0e-3, 12.0e-3), scale=st.sampled_from([0.5, 2.0, 21.0]))
def test_a_force_scale_on_a_granule_of_another_size_is_one_warning_naming_the_diameter(d, scale):
    model = Model({"granule.diameter": d, "granule.force_scale": scale})
    line = force_scale_warning(model, "s.toml [model]")
    if math.isclose(d, PARAMETERS["granule.diameter"].default, rel_tol=1e-9):
        assert line == ""
    else:
        assert line.startswith("s.toml [model]: granule.force_scale = ")
        assert f"granule.diameter = {d * 1e3:.4g} mm" in line and "not 3.98 mm" in line


@pytest.mark.parametrize("overrides", [
    {}, {"granule.force_scale": 21.0}, {"granule.diameter": 2.5e-3},  # the paper's granule, or no scale
    {"granule.axis_z": 2e-3, "granule.force_scale": 21.0},  # axes a sphere does not read
])
def test_the_paper_granule_or_no_force_scale_says_nothing(overrides):
    assert force_scale_warning(Model(overrides), "s") == ""


@pytest.mark.parametrize("overrides, key", [
    ({"packing.sphere_radius": 0.15e-3}, "packing.sphere_radius"),
    ({"packing.polydispersity": 0.2}, "packing.polydispersity"),
    ({"granule.shape": "ellipsoid", "granule.axis_z": 2e-3}, "granule.shape"),
    ({"packing.file": "ct-scan.csv"}, "packing.file"),  # a lab's own packing
])
def test_another_resolution_or_shape_is_another_granule(overrides, key):
    text = other_granule(Model(overrides))
    assert [t.split(" = ")[0] for t in text][0] == key
    assert "''" not in text[0]  # the paper's unset packing.file is said so, not as an empty string
    assert force_scale_warning(Model({**overrides, "granule.force_scale": 21.0}), "s")


@settings(deadline=None)  # the first example imports the DEM module
@given(r=st.floats(0.05e-3, 0.5e-3), p=st.floats(0.0, 0.5), lo_f=st.floats(0.2, 1.5), span=st.floats(1.05, 2.0))
def test_a_bond_radius_box_above_the_largest_sphere_is_one_warning_with_the_box_scaled(r, p, lo_f, span):
    lo = lo_f * PAPER_SPHERE_M
    hi = lo * span
    model = Model({"packing.sphere_radius": r, "packing.polydispersity": p, "granule.diameter": 20e-3})
    line = bond_radius_box_warning(model, {"bond.radius": (lo, hi), "bond.critical_shear_stress": (8e5, 1.2e6)}, "s.toml")
    if hi <= r * (1 + p) * (1 - 1e-9):
        assert line == ""
        return
    if hi < r * (1 + p) * (1 + 1e-9):
        return  # at the edge: either
    assert line.startswith('s.toml [factors."bond.radius"]: high = ')
    got = [float(v) for v in re.findall(r"the same fractions are ([0-9.e+-]+) mm to ([0-9.e+-]+) mm", line)[0]]
    want = [lo / PAPER_SPHERE_M * r * 1e3, hi / PAPER_SPHERE_M * r * 1e3]
    assert got == pytest.approx(want, rel=1e-3)


def test_no_bond_radius_factor_or_a_packing_file_says_nothing(tmp_path):
    m = Model({"packing.sphere_radius": 0.1e-3})
    assert bond_radius_box_warning(m, {"bond.critical_shear_stress": (8e5, 1.2e6)}, "s") == ""
    assert bond_radius_box_warning(m, {"bond.radius": (0.16e-3, 0.24e-3)}, "s")
    f = tmp_path / "p.csv"
    f.write_text("x,y,z,r\n0,0,0,1e-4\n")
    assert bond_radius_box_warning(Model({**m, "packing.file": str(f)}), {"bond.radius": (0.16e-3, 0.24e-3)}, "s") == ""


def _prill_study(tmp_path, extra_model: str) -> tuple:
    """The fast profile on the external engine (nothing simulated: its runs are pending) for a
    2.5 mm granule."""
    d = tmp_path / "prill"
    assert main(["init", str(d), "--profile", "fast"]) == 0
    toml = d / "study.toml"
    text = toml.read_text().replace('name = "builtin"', 'name = "external"\nlabel = "EDEM"')
    toml.write_text(text.replace('"granule.force_scale" = 21.0', '"granule.force_scale" = 21.0\n'
                                 '"granule.diameter" = 0.0025\n' + extra_model))
    return d, toml


def test_bondcal_run_warns_of_the_force_scale_and_the_bond_radius_box_on_a_users_granule(tmp_path, capsys):
    d, toml = _prill_study(tmp_path, '"packing.sphere_radius" = 0.00015\n')
    assert main(["run", str(toml), "--no-progress"]) == 3  # the start design pending for the external engine
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("bondcal: warning:")]
    assert len(err) == 2, err
    assert "granule.force_scale = 21" in err[0] and "granule.diameter = 2.5 mm" in err[0]
    assert '[factors."bond.radius"]: high = 0.24 mm' in err[1] and "0.165 mm" in err[1]
    assert (d / "log.jsonl").read_text().count('"event": "warning"') == 2


def test_the_paper_granule_of_a_profile_runs_without_a_granule_warning(tmp_path, capsys):
    d = tmp_path / "paper"
    assert main(["init", str(d), "--profile", "fast"]) == 0
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace('name = "builtin"', 'name = "external"\nlabel = "EDEM"'))
    assert main(["run", str(toml), "--no-progress"]) == 3
    assert "bondcal: warning:" not in capsys.readouterr().err


def test_bondcal_simulate_warns_of_the_force_scale_on_another_granule(tmp_path, capsys):
    """The warning comes before anything is simulated (an impossible max_travel stops the run at
    its budget check, after the model is read)."""
    cfg = tmp_path / "m.toml"
    cfg.write_text('[model]\n"granule.force_scale" = 21.0\n')
    for sets, warned in ((["granule.diameter=2.5e-3"], True), ([], False)):
        args = ["simulate", str(cfg), "--set", "loading.platen_speed=1e-12"]
        for s in sets:
            args += ["--set", s]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert ("bondcal: warning: the model: granule.force_scale = 21" in err) == warned, err


@pytest.mark.parametrize("diameter, threshold, toe, warned", [
    (0.0025, 0.05, "false", True),  # the profile's 0.05 N against the engine's 0.05 N x 21
    (0.0025, 1.05, "false", False),  # both from 1.05 N
    (0.0025, 0.05, "true", False),  # toe compensation: the origin is the toe's intercept
    (0.00398, 0.05, "false", False),  # the paper's granule: the pairing the scale was fitted with
])
def test_curves_read_from_another_contact_force_than_the_engines_warn_on_a_users_granule(tmp_path, diameter,
                                                                                        threshold, toe, warned):
    """A 2.5 mm prill's curves read from 0.05 N gave a target displacement 17 % above the model's
    (counted from 1.05 N) in silence."""
    from bondcal.study.config import load
    from bondcal.study.granule import granule_warnings

    d = tmp_path / "s"
    assert main(["init", str(d), "--profile", "fast"]) == 0
    toml = d / "study.toml"
    text = toml.read_text().replace('"granule.force_scale" = 21.0', f'"granule.force_scale" = 21.0\n"granule.diameter" = {diameter}')
    text = text.replace("contact_threshold_N = 0.05", f"contact_threshold_N = {threshold}")
    toml.write_text(text.replace("toe_compensation = false", f"toe_compensation = {toe}"))
    lines = [ln for ln in granule_warnings(load(toml)) if "contact_threshold_N" in ln]
    want_engine = 0.05 * 21.0
    assert bool(lines) == warned, lines
    if warned:
        assert f"contact_threshold_N = {threshold:g} N" in lines[0] and f"{want_engine:g} N" in lines[0]


def test_an_out_of_reach_line_that_asks_for_disks_wider_than_the_spheres_says_so(tmp_path, capsys):
    """A load 4 times the paper box's: the line asked for a bond radius of 0.455 mm on 0.25 mm
    spheres (the power law knows no spheres) and said nothing of it; the report the same."""
    import json

    from study_helpers import write_study

    p = write_study(tmp_path / "s", extra='[calibration]\nmethod = "sequential"\n[sequential]\nmax_runs = 12\n')
    p.write_text(p.read_text().replace("crushing_load_N = 58.668", "crushing_load_N = 400.0"))
    assert main(["run", str(p), "--no-progress"]) == 4
    line = [ln for ln in capsys.readouterr().err.splitlines() if "out of reach" in ln][0]
    diag = json.loads((tmp_path / "s/stages/uncertainty/uncertainty.json").read_text())["diagnosis"]
    r_max = PARAMETERS["packing.sphere_radius"].default * (1 + PARAMETERS["packing.polydispersity"].default)
    assert diag["factor"] == "bond.radius" and diag["direction"] == "raise" and diag["suggested_value"] > r_max
    assert f"above the packing's largest sphere ({r_max * 1e3:.4g} mm)" in line
    page = (tmp_path / "s/report/report.html").read_text(encoding="utf-8")
    assert "above the packing&#x27;s largest sphere" in page or "above the packing's largest sphere" in page


@pytest.mark.parametrize("diagnosis", [None, {"factor": "bond.radius", "direction": "lower", "suggested_value": 1e-3},
                                       {"factor": "bond.critical_shear_stress", "direction": "raise",
                                        "suggested_value": 1e7},
                                       {"factor": "bond.radius", "direction": "raise", "suggested_value": 0.2e-3},
                                       {"factor": "bond.radius", "direction": "raise", "suggested_value": None}])
def test_other_out_of_reach_lines_get_no_sentence(diagnosis):
    from bondcal.study.granule import reach_caveat

    assert reach_caveat(Model(), diagnosis) == ""
    assert reach_caveat({}, {"factor": "bond.radius", "direction": "raise", "suggested_value": 1e-3}) == ""


def test_table_1_names_the_materials_a_study_sets_itself(finished_study, tmp_path):
    """A feed pellet's own shear modulus in [model] sat in a table headed 'Table 1 of the paper'
    with nothing to tell it from the paper's (the analytic engine honours no other material key)."""
    import html
    import shutil

    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    toml = d / "study.toml"
    toml.write_text("[model]\n\"particle.shear_modulus\" = 2.5e8\n" + toml.read_text())
    assert main(["report", str(d)]) == 0
    page = html.unescape((d / "report" / "report.html").read_text(encoding="utf-8"))
    assert "Table 1 of the paper:" not in page
    assert "Set in study.toml, not the paper's Table 1: particle.shear_modulus = 2.5e+08." in page


def test_an_ascent_toward_disks_wider_than_the_spheres_says_so_before_it_walks(tmp_path, capsys):
    """The screening models met a load 4 times the box's at a bond radius above the 0.275 mm
    spheres, and the ascent walked there (no [ascent.limits] on it) with the line naming the
    meeting point only."""
    import json

    from study_helpers import write_study

    p = write_study(tmp_path / "s")
    text = p.read_text().replace("crushing_load_N = 58.668", "crushing_load_N = 400.0")
    p.write_text(text.replace("[ascent]\n", '[ascent]\nmethod = "target"\n'))  # the profiles' ascent
    assert main(["run", str(p), "--until", "ascent", "--no-progress"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "outside the screening box" in ln]
    events = [json.loads(ln) for ln in (tmp_path / "s/log.jsonl").read_text().splitlines()]
    meeting = next(e["value"] for e in events if e.get("decision") == "outside_box")
    r_max = PARAMETERS["packing.sphere_radius"].default * (1 + PARAMETERS["packing.polydispersity"].default)
    assert meeting["bond.radius"] > r_max
    assert len(err) == 1 and "Its bond.radius there is above the packing's largest sphere (0.275 mm)" in err[0]


def test_an_ascent_limit_on_the_bond_radius_or_a_meeting_within_the_spheres_gets_no_sentence():
    from bondcal.study.granule import ascent_sentence

    assert ascent_sentence(Model(), {"bond.radius": 0.4e-3}, {"bond.radius": [0.05e-3, 0.27e-3]}) == ""
    assert ascent_sentence(Model(), {"bond.radius": 0.25e-3}, {}) == ""
    assert ascent_sentence(Model(), {"bond.critical_shear_stress": 5e6}, {}) == ""
    assert ascent_sentence(Model(), {"bond.radius": 0.4e-3}, {})


@pytest.mark.parametrize("told", [True, False])
def test_campaigns_say_the_granule_warnings_once_the_engine_is_needed_unless_told_not_to(tmp_path, capsys, told):
    """`bondcal advise` made one campaign per candidate test, each saying the study's warnings
    again (four copies of each line); its campaigns now pass study_warnings=False."""
    from bondcal.study.campaign import Campaigns
    from bondcal.study.config import load
    from bondcal.study.events import EventLog
    from bondcal.study.store import Store

    d, toml = _prill_study(tmp_path, "")
    config = load(toml)
    capsys.readouterr()
    with Store.open(d) as store:
        camp = Campaigns(config, store, EventLog(d), executor="local", workers=1, retry_failed=False,
                         progress=False, study_warnings=told)
        assert camp.engine is not None
        camp.close()
    err = capsys.readouterr().err
    assert ("bondcal: warning: " in err and "granule.force_scale = 21" in err) == told, err


def test_the_reports_summary_says_which_granule_it_calibrates(finished_study, tmp_path):
    """A 2.5 mm prill's report named no granule anywhere above its model table: read as the
    paper's 3.98 mm granule's."""
    import html
    import shutil

    page = html.unescape((finished_study / "report" / "report.html").read_text(encoding="utf-8"))
    summary = page[page.index('<section id="summary"'):].split("</section>")[0]
    assert "sphere 3.98 mm" in summary and "the paper's granule" in summary
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    toml = d / "study.toml"
    toml.write_text("[model]\n\"granule.diameter\" = 0.0025\n" + toml.read_text())
    assert main(["report", str(d)]) == 0
    page = html.unescape((d / "report" / "report.html").read_text(encoding="utf-8"))
    summary = page[page.index('<section id="summary"'):].split("</section>")[0]
    assert "sphere 2.5 mm" in summary and "not the paper's 3.98 mm granule" in summary


def test_the_summary_of_a_series_study_names_each_series_granule(tmp_path):
    """Three sieve classes of 2-3.5 mm on [model]'s default granule: the summary card said
    "sphere 3.98 mm ... the paper's granule", a granule no series measured."""
    from test_advisor import _series_config

    from bondcal.report.build import _granule_card
    from bondcal.study.results import StudyResults

    sizes = {"s2.0-2.5": 2.25e-3, "s2.5-3.15": 2.8e-3, "s3.15-4.0": 3.55e-3}
    config = _series_config(tmp_path, sizes, 3.98e-3)
    _, size, words = _granule_card(StudyResults(config.path.parent).setup)
    for name, d in sizes.items():
        assert f"{name}: sphere {d * 1e3:.4g} mm" in size
    assert "3.98" not in size and "not the paper's 3.98 mm granule" in words
    # one series on the paper's granule: said of that one only
    config = _series_config(tmp_path / "b", {"a": 2.25e-3, "paper": 3.98e-3}, 3.98e-3)
    assert "the paper's granule in paper only" in _granule_card(StudyResults(config.path.parent).setup)[2]


@pytest.mark.parametrize("in_model", [True, False])
def test_a_model_value_of_a_factors_key_is_one_warning(tmp_path, capsys, in_model):
    """`"bond.radius" = 3e-4` in [model] beside [factors."bond.radius"] was ignored without a word:
    every run takes the design's value. Now `bondcal run` says so once (stderr and log.jsonl)."""
    import sqlite3

    from study_helpers import write_study

    d = tmp_path / "study"
    p = write_study(d)
    if in_model:
        p.write_text('[model]\n"bond.radius" = 3e-4\n' + p.read_text())
    assert main(["run", str(p), "--until", "screening", "--no-progress"]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "is not used" in ln]
    con = sqlite3.connect(d / "store.sqlite")
    try:
        radii = [json.loads(pt)["bond.radius"] for (pt,) in con.execute("SELECT point FROM runs")]
    finally:
        con.close()
    assert radii and 3e-4 not in radii  # no run took the [model] value
    if in_model:
        assert len(lines) == 1 and lines[0].startswith("bondcal: warning: ") and '"bond.radius" = 0.0003' in lines[0]
        assert (d / "log.jsonl").read_text().count("is not used") == 1
    else:
        assert lines == []
