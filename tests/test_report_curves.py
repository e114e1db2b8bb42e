"""The report's calibrated-curve figure: the measured repeats, their mean on a common travel grid
from contact, the calibrated run's curve and its packing band (from the ensemble members stored
in the run's NPZ); and the line the report shows instead of the sensitivity table when a study has
too few runs."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_report import make_study

from bondcal.report.context import ReportContext
from bondcal.report.curvebands import mean_curve, member_curves, packing_band
from bondcal.report.figures import calibrated_curve
from bondcal.report.sections import uncertainty
from bondcal.study.results import StudyResults

#: A repeat: (its scale of the common stiffness, its last travel in mm, its sample count).
REPEATS = st.lists(st.tuples(st.floats(0.5, 2.0), st.floats(0.2, 1.0), st.integers(5, 300)), min_size=1, max_size=6)


def _line(scale: float, end_mm: float, n: int, stiffness_N_per_m: float = 1.2e5) -> tuple[np.ndarray, np.ndarray]:
    x = np.linspace(0.0, end_mm * 1e-3, n)
    return x, scale * stiffness_N_per_m * x


@settings(max_examples=40, deadline=None)
@given(REPEATS)
def test_the_mean_curve_is_the_mean_force_at_the_same_travel_over_the_travel_every_repeat_covers(repeats):
    curves = [_line(*r) for r in repeats]
    grid, mean = mean_curve(curves)
    assert grid[0] == 0.0 and grid[-1] == pytest.approx(min(r[1] for r in repeats) * 1e-3)
    # linear repeats interpolate exactly: the mean is the line of the mean stiffness
    assert mean == pytest.approx(np.mean([r[0] for r in repeats]) * 1.2e5 * grid, rel=1e-9, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(REPEATS)
def test_the_packing_band_holds_every_member_and_is_their_min_and_max(members):
    stored = {"travel_m": np.zeros(3), "force_top_N": np.zeros(3)}
    for k, m in enumerate(members):
        stored[f"member_travel_m_{k}"], stored[f"member_force_top_N_{k}"] = _line(*m)
    band = packing_band(stored)
    if len(members) < 2:
        assert band is None  # one packing has no band
        return
    grid, lo, hi, n = band
    assert n == len(members) and grid[-1] == pytest.approx(min(m[1] for m in members) * 1e-3)
    scales = [m[0] for m in members]
    assert lo == pytest.approx(min(scales) * 1.2e5 * grid, abs=1e-9)
    assert hi == pytest.approx(max(scales) * 1.2e5 * grid, abs=1e-9)


def _labels(fig) -> list[str]:
    return fig.axes[0].get_legend_handles_labels()[1]


def test_the_figure_draws_the_band_from_a_stored_npz_with_members_and_none_without(tmp_path):
    (tmp_path / "stages").mkdir()
    (tmp_path / "curves").mkdir()
    x, f = _line(1.0, 0.6, 50)
    members = {f"member_{q}_{k}": v for k, s in enumerate((0.9, 1.0, 1.1))
               for q, v in zip(("travel_m", "force_top_N"), _line(s, 0.6, 50))}
    np.savez(tmp_path / "curves" / "with.npz", travel_m=x, force_top_N=f, **members)
    np.savez(tmp_path / "curves" / "single.npz", travel_m=x, force_top_N=f)
    res = StudyResults(tmp_path)
    measured = [(f"s{i}", *_line(s, e, 40)) for i, (s, e) in enumerate([(0.8, 0.5), (1.2, 0.7), (1.0, 0.6)])]
    with_band = calibrated_curve(measured, res.curve("with"), None)
    assert len(member_curves(res.curve("with"))) == 3
    assert any(lab.startswith("DEM packing band (min-max of 3 packings)") for lab in _labels(with_band))
    # the curve drawn is the first member's; the point is the members' mean, and the legend says so
    pt = {"crushing_displacement_m": 0.5e-3, "crushing_load_N": 40.0}
    labels = _labels(calibrated_curve(measured, res.curve("with"), None, pt))
    assert "DEM, calibrated parameters (packing 1 of 3, top platen)" in labels
    assert "DEM crushing point (mean of 3 packings)" in labels
    single = calibrated_curve(measured, res.curve("single"), None)
    assert not any("band" in lab for lab in _labels(single)) and "DEM, calibrated parameters (top platen)" in \
        _labels(single)
    # the bold mean lies between the faint repeats at every travel
    mean_line = next(ln for ln in single.axes[0].lines if ln.get_label() == "measured mean")
    xm, ym = mean_line.get_data()
    reps = np.array([np.interp(xm / 1e3, c[1], c[2]) for c in measured])
    assert np.all(ym >= reps.min(axis=0) - 1e-9) and np.all(ym <= reps.max(axis=0) + 1e-9)


def test_a_study_with_too_few_runs_shows_a_line_instead_of_the_sensitivity_table(tmp_path):
    root = make_study(tmp_path / "few", upto="screening", failure_rate=0.6)
    con = sqlite3.connect(root / "store.sqlite")
    ok = con.execute("SELECT count(*) FROM runs WHERE status='ok'").fetchone()[0]
    con.close()
    assert ok < 5 + 2  # the table needs factors + 2 runs: too few here
    # the section that holds the table (the whole report of such a study: test_report's missing stages)
    ctx = ReportContext(StudyResults(root))
    html = "".join(uncertainty.section(ctx).blocks)
    assert "No sensitivity table: " in html and f"{ok} runs are too few" in html
    assert not any(t.name.startswith("sensitivity") for t in ctx.tables)


def test_a_damaged_run_curve_is_left_out_of_the_sensitivity_table_and_named(tmp_path):
    root = make_study(tmp_path / "ok", upto="screening")
    ctx = ReportContext(StudyResults(root))
    uncertainty.section(ctx)
    shown = next(t for t in ctx.tables if t.name == "sensitivity")
    assert (shown.frame["n"] == 12).all()  # the 12 screening runs, all ok
    damaged = sorted((root / "curves").glob("*.npz"))[3]
    damaged.write_bytes(b"PK\x03\x04 not a zip any more")
    ctx = ReportContext(StudyResults(root))
    html = "".join(uncertainty.section(ctx).blocks)
    # the other 11 runs still give the table; the damaged file is named, not a failed section
    shown = next(t for t in ctx.tables if t.name == "sensitivity")
    assert (shown.frame["n"] == 11).all()
    assert damaged.name in html and "This section failed" not in html
