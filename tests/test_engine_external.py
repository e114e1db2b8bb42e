"""External engine: design files out, results tables and force exports back in."""

import csv
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import BondcalError, ConfigError, EngineError, InputFileError
from bondcal.core.units import UNITS
from bondcal.engines import get_engine
from bondcal.engines.external import (
    ExternalEngine,
    read_force_export,
    read_results_table,
    result_from_curve,
    run_id_of_file,
    write_design,
    write_results_template,
)

KEYS = ["bond.normal_stiffness_per_area", "bond.critical_normal_stress", "bond.radius"]


def _points(n=3):
    return {f"screening-{i + 1:03d}": {KEYS[0]: 6.4e9 + 1e9 * i, KEYS[1]: 4e5 + 1e4 * i, KEYS[2]: 0.16e-3 + 0.02e-3 * i}
            for i in range(n)}


def _write(path, text):
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- design file --------
def test_design_has_units_row_and_radius_in_mm(tmp_path):
    pts = _points()
    path = write_design(list(pts.values()), tmp_path / "design.csv", run_ids=list(pts))
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["run_id", *KEYS]
    assert rows[1] == ["unit", "N/m^3", "Pa", "mm"]
    assert [r[0] for r in rows[2:]] == list(pts)
    for r, p in zip(rows[2:], pts.values()):
        assert float(r[3]) == pytest.approx(p[KEYS[2]] * 1e3, rel=1e-12)
        assert float(r[1]) == pytest.approx(p[KEYS[0]], rel=1e-12)


@settings(max_examples=30, deadline=None)
@given(radius=st.floats(1e-5, 1e-3), stress=st.floats(1e3, 1e8),
       unit_r=st.sampled_from(["m", "mm", "um", "cm"]), unit_s=st.sampled_from(["Pa", "kPa", "MPa"]))
def test_design_round_trips_through_the_results_reader(tmp_path_factory, radius, stress, unit_r, unit_s):
    """Whatever units the design is written in, the reader gives the SI values back."""
    d = tmp_path_factory.mktemp("rt")
    pts = {"f-001": {KEYS[1]: stress, KEYS[2]: radius}}
    path = write_design(list(pts.values()), d / "design.csv", run_ids=list(pts),
                        units={KEYS[2]: unit_r, KEYS[1]: unit_s})
    # the user adds responses to the design file itself
    rows = list(csv.reader(path.open()))
    rows[0] += ["crushing_displacement", "crushing_load"]
    rows[1] += ["mm", "N"]
    rows[2] += ["0.4", "50"]
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    res = read_results_table(path, pts)["f-001"]
    assert res.ok
    assert res.crushing_displacement_m == pytest.approx(0.4e-3, rel=1e-12)
    assert res.point[KEYS[2]] == radius  # the design's point, checked against the file's column


def test_results_template_reads_back_as_nothing_until_filled(tmp_path):
    pts = _points(2)
    path = write_results_template(list(pts), tmp_path / "results.csv")
    with pytest.raises(InputFileError, match="is missing"):
        read_results_table(path, pts)
    text = path.read_text().replace("screening-001,,,,", "screening-001,0.45,60,,")
    text = text.replace("screening-002,,,,", "screening-002,,,no-crush,never dropped")
    res = read_results_table(_write(path, text), pts)
    assert res["screening-001"].crushing_load_N == 60.0
    assert res["screening-001"].crushing_displacement_m == pytest.approx(0.45e-3)
    assert res["screening-002"].status == "no-crush" and np.isnan(res["screening-002"].crushing_load_N)
    assert res["screening-002"].message == "never dropped"


# --------------------------------------------------------------------------- results table ------
@pytest.mark.parametrize("header,unit_row,factor", [
    ("run_id,crushing_displacement,crushing_load", "unit,mm,kN", (1e-3, 1e3)),
    ("run_id;crushing_displacement (mm);crushing_load [N]", None, (1e-3, 1.0)),
    ("run\tcrushing_displacement_m\tcrushing_load_N", None, (1.0, 1.0)),
    ("run_id,Y1,Y2", "unit,um,mN", (1e-6, 1e-3)),
])
def test_units_from_row_header_or_name(tmp_path, header, unit_row, factor):
    delim = ";" if ";" in header else "\t" if "\t" in header else ","
    lines = [header] + ([unit_row] if unit_row else []) + [delim.join(["screening-002", "0.5", "40"])]
    res = read_results_table(_write(tmp_path / "r.csv", "\n".join(lines) + "\n"), _points())
    assert set(res) == {"screening-002"}  # partial import: the others stay pending
    r = res["screening-002"]
    assert r.crushing_displacement_m == pytest.approx(0.5 * factor[0])
    assert r.crushing_load_N == pytest.approx(40 * factor[1])
    assert r.point == _points()["screening-002"]


@pytest.mark.parametrize("body,match", [
    ("screening-009,0.4,50", r"r\.csv, line 3: unknown run id 'screening-009'"),
    ("screening-001,0.4,50\nscreening-001,0.5,51", r"run id 'screening-001' appears twice \(lines 3 and 4\)"),
    (",0.4,50", "line 3: empty run id"),
    ("screening-001,,50", "line 3, run screening-001: crushing_displacement is missing"),
    ("screening-001,abc,50", "line 3, run screening-001: crushing_displacement is not a number: 'abc'"),
    ("screening-001,-0.4,50", "crushing_displacement must be a positive number. Got '-0.4'"),
    ("screening-001,nan,50", "must be a positive number. Got 'nan'"),
])
def test_bad_results_rows(tmp_path, body, match):
    path = _write(tmp_path / "r.csv", "run_id,crushing_displacement,crushing_load\nunit,mm,N\n" + body + "\n")
    with pytest.raises(InputFileError, match=match) as exc:
        read_results_table(path, _points())
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("header,unit_row", [
    ("run_id,crushing_displacement (mm),crushing_load (kN)", "unit,mm,N"),  # the row won: 60 kN read as 60 N
    ("run_id,crushing_displacement_m,crushing_load_N", "unit,mm,kN"),  # the row won over the name's SI unit
])
def test_two_different_units_for_one_column_are_refused(tmp_path, header, unit_row):
    path = _write(tmp_path / "r.csv", f"{header}\n{unit_row}\nscreening-001,0.45,0.06\n")
    with pytest.raises(InputFileError, match=r"is given in .* \(unit row\) and .*; which is it\?") as exc:
        read_results_table(path, _points())
    assert "\n" not in str(exc.value)


def test_unknown_unit_and_missing_unit(tmp_path):
    with pytest.raises(InputFileError, match="Unknown unit 'furlong' for column 'crushing_displacement'"):
        read_results_table(_write(tmp_path / "a.csv", "run_id,crushing_displacement,crushing_load\nunit,furlong,N\n"), _points())
    with pytest.raises(InputFileError, match="column 'crushing_load' has no unit"):
        read_results_table(_write(tmp_path / "b.csv", "run_id,crushing_displacement_m,crushing_load\ns-1,1,1\n"), _points())
    with pytest.raises(InputFileError, match="unknown status 'done'"):
        read_results_table(_write(tmp_path / "c.csv", "run_id,Y1,Y2,status\nunit,mm,N,\nscreening-001,1,1,done\n"), _points())


def test_factor_column_must_match_the_design(tmp_path):
    path = _write(tmp_path / "r.csv", "run_id,bond.radius,Y1,Y2\nunit,mm,mm,N\nscreening-001,0.24,0.4,50\n")
    with pytest.raises(InputFileError, match="bond.radius = 0.24 does not match the design"):
        read_results_table(path, _points())


# --------------------------------------------------------------------------- force export -------
def _hertz_then_drop(n_rise=400, peak_travel_mm=0.45, peak_N=60.0, offset_mm=0.02):
    """Travel (mm) and force (N): zero, a 1.5-power rise to the peak, then a drop to 20 %."""
    x = np.linspace(0.0, 0.6, 600)
    f = np.where(x < offset_mm, 0.0, peak_N * np.clip((x - offset_mm) / peak_travel_mm, 0, None) ** 1.5)
    f = np.where(x > offset_mm + peak_travel_mm, 0.2 * peak_N, f)
    return x, f


EDEM_HEADER = [
    "EDEM Results Data Export",
    "Deck: granule_compression.dem",
    "Exported: 13/12/2026 17:00",
    "",
    "Query: Top platen",
]


@settings(max_examples=25, deadline=None)
@given(delim=st.sampled_from([",", ";", "\t", " "]), n_header=st.integers(0, 5), labelled=st.booleans(),
       with_position=st.booleans(), trailing=st.booleans())
def test_edem_export_variants_give_the_same_crushing_point(tmp_path_factory, delim, n_header, labelled,
                                                           with_position, trailing):
    """Header block or none, any delimiter, labels or indices, position or time x speed."""
    d = tmp_path_factory.mktemp("fx")
    x_mm, f = _hertz_then_drop()
    speed = 0.05  # m/s
    t = x_mm * 1e-3 / speed
    lines = EDEM_HEADER[:n_header]
    labels = ["Time (s)", "Geometry Position Z (mm)", "Geometry Total Force Z (N)"]
    if labelled:
        lines.append(delim.join(f'"{lab}"' if delim == " " else lab for lab in labels) if delim != " " else
                     "Time Position_Z Force_Z")
    tail = delim if (trailing and delim != " ") else ""
    lines += [delim.join(f"{v:.9g}" for v in (ti, 10.0 - xi, -fi)) + tail for ti, xi, fi in zip(t, x_mm, f)]
    path = _write(d / "screening-001.csv", "\n".join(lines) + "\n")
    if labelled and delim != " ":
        cols = {"time": "Time", "force": "Force Z", "position": "Position Z" if with_position else None}
    else:
        cols = {"time": 0, "force": 2, "position": 1 if with_position else None}
    curve = read_force_export(path, columns=cols, units={"position": "mm", "force": "N", "time": "s"},
                              platen_speed_m_s=speed)
    assert np.all(curve.force_N >= 0)
    np.testing.assert_allclose(curve.travel_m, x_mm * 1e-3, rtol=1e-6, atol=1e-10)
    res = result_from_curve({}, curve, drop_fraction=0.3, contact_threshold_N=1e-6)
    assert res.ok
    assert res.crushing_load_N == pytest.approx(60.0, rel=1e-3)
    dx = 0.6 / 599
    assert res.crushing_displacement_m == pytest.approx(0.45e-3, abs=2 * dx * 1e-3)
    assert res.travel_m[0] <= 0 <= res.travel_m[-1]


def test_force_export_errors(tmp_path):
    x, f = _hertz_then_drop()
    body = "\n".join(f"{a},{b}" for a, b in zip(x, f))
    p = _write(tmp_path / "screening-001.csv", "Position,Force\n" + body + "\n")
    with pytest.raises(InputFileError, match="no column named 'Torque'.*0: 'Position', 1: 'Force'"):
        read_force_export(p, columns={"force": "Torque", "position": 0})
    with pytest.raises(InputFileError, match="index 5 is outside 0..1"):
        read_force_export(p, columns={"force": 5, "position": 0})
    with pytest.raises(InputFileError, match="Unknown unit 'inch'"):
        read_force_export(p, columns={"force": 1, "position": 0}, units={"position": "inch"})
    with pytest.raises(ConfigError, match="no position column"):
        read_force_export(p, columns={"force": 1, "time": 0})
    lines = ("Position,Force\n" + body).splitlines()
    lines[300] = "0.3,12..5"
    bad = _write(tmp_path / "bad.csv", "\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match=r"bad\.csv, line 301: '12\.\.5' is not a number"):
        read_force_export(bad, columns={"force": 1, "position": 0})
    with pytest.raises(InputFileError, match="no block of numeric rows"):
        read_force_export(_write(tmp_path / "e.csv", "just text\nmore text\n"), columns={"force": 1, "position": 0})


def test_blank_lines_after_a_wide_block_do_not_size_the_allocation(tmp_path):
    # 3 rows of 20,000 numbers, then a million blank lines: a 1.1 MB file asked numpy for
    # 149 GiB (lines x width floats), a MemoryError traceback
    row = ",".join(["1"] * 20_000)
    path = _write(tmp_path / "screening-001.csv", "x\n" + "\n".join([row] * 3) + "\n" * 1_000_000)
    try:
        curve = read_force_export(path, columns={"force": 1, "position": 0})
    except BondcalError:
        return  # a one-line refusal is fine too
    assert len(curve.force_N) == 3


def test_force_export_without_crushing_point(tmp_path):
    x = np.linspace(0, 0.5, 200)
    p = _write(tmp_path / "screening-002.csv", "\n".join(f"{a},{100 * a ** 1.5}" for a in x) + "\n")
    curve = read_force_export(p, columns={"force": 1, "position": 0}, units={"position": "mm"})
    with pytest.raises(InputFileError, match=r"screening-002\.csv, run screening-002: no crushing point: no drop"):
        result_from_curve({}, curve, drop_fraction=0.3, source=str(p), run_id="screening-002")
    res = result_from_curve({}, curve, drop_fraction=0.3, allow_no_crush=True)
    assert res.status == "no-crush" and np.isnan(res.crushing_load_N)


@pytest.mark.parametrize("bad", ["nan", "-inf", "1e999"])
def test_a_non_finite_force_names_its_line_and_column(tmp_path, bad):
    rows = [f"{0.01 * i:.2f},{10.0 * i}" for i in range(20)]
    rows[7] = f"0.07,{bad}"  # file line 10: two header lines above the data
    p = _write(tmp_path / "screening-001.csv", "EDEM export\nPosition Z (mm),Total Force Z (N)\n" + "\n".join(rows) + "\n")
    with pytest.raises(InputFileError) as err:
        read_force_export(p, columns={"force": "Force Z", "position": 0}, units={"position": "mm"})
    msg = str(err.value)
    assert "line 10, column 1 ('Total Force Z (N)')" in msg and "np.float64" not in msg
    assert f"value {float(bad)} is not finite" in msg


def test_run_id_from_file_name():
    ids = ["screening-001", "screening-010", "factorial-001"]
    assert run_id_of_file("out/screening-010.csv", ids) == "screening-010"
    assert run_id_of_file("screening-001_top_plate.txt", ids) == "screening-001"
    with pytest.raises(InputFileError, match="names no run of this design"):
        run_id_of_file("screening-0011.csv", ids)


# --------------------------------------------------------------------------- engine -------------
def test_a_file_name_naming_two_runs_is_refused():
    ids = ["screening-003", "screening-004"]
    with pytest.raises(InputFileError, match="names runs screening-003 and screening-004"):
        run_id_of_file("screening-003_vs_screening-004.csv", ids)  # was screening-003's, silently
    assert run_id_of_file("screening-003_top_plate.txt", ids) == "screening-003"


def test_engine_refuses_to_simulate_and_reads_files_all_or_nothing(tmp_path):
    eng = get_engine("external", label="EDEM 2022", force_column="Force", position_column="Position",
                     position_unit="mm")
    assert isinstance(eng, ExternalEngine) and eng.simulates is False
    assert eng.settings_key({}) == {"engine": "external", "label": "EDEM 2022"}
    with pytest.raises(EngineError, match="export-design"):
        eng.evaluate({}, [{}])
    pts = _points()
    table = _write(tmp_path / "r.csv", "run_id,Y1,Y2\nunit,mm,N\nscreening-001,0.4,50\n")
    x, f = _hertz_then_drop()
    curve = _write(tmp_path / "screening-002.csv", "Position,Force\n" + "\n".join(f"{a},{b}" for a, b in zip(x, f)) + "\n")
    model = {"loading.drop_fraction": 0.3, "loading.platen_speed": 0.05}
    got = eng.read_files([table, curve], pts, model)
    assert set(got) == {"screening-001", "screening-002"}
    assert got["screening-002"].crushing_load_N == pytest.approx(60, rel=1e-3)
    dup = _write(tmp_path / "r2.csv", "run_id,Y1,Y2\nunit,mm,N\nscreening-002,0.4,50\n")
    with pytest.raises(InputFileError, match="run screening-002 is also in"):
        eng.read_files([table, curve, dup], pts, model)


def test_engine_option_errors():
    with pytest.raises(BondcalError, match="Unknown unit 'parsec'"):
        ExternalEngine(units={"bond.radius": "parsec"})
    with pytest.raises(ConfigError, match="Unknown key 'bond.radios'.*Did you mean 'bond.radius'"):
        ExternalEngine(units={"bond.radios": "mm"})
    with pytest.raises(ConfigError, match="force_sign"):
        ExternalEngine(force_sign="up")


def test_every_unit_table_has_its_si_unit_at_one():
    for si, table in UNITS.items():
        assert table[si] == 1.0


# --------------------------------------------------------------------------- CLI ----------------
from bondcal.cli import main  # noqa: E402


@pytest.fixture
def external_study(tmp_path):
    """A quick study on the external engine, run until its screening runs are pending."""
    d = tmp_path / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace(
        'name = "builtin"', 'name = "external"\nlabel = "EDEM 2022"\nforce_column = "Force Z"\n'
                            'position_column = "Position Z"\nposition_unit = "mm"'))
    assert main(["run", str(toml), "--no-progress"]) == 3  # targets done, screening planned and pending
    return d


def _design(d):
    rows = list(csv.reader((d / "external" / "screening" / "design.csv").open()))
    return rows[0], rows[1], rows[2:]


def _full_table(d):
    """``(table path, {run id: bond radius mm}, write(load_of))``: a results table of every screening run exported from
    ``d``, displacement 2 x the bond radius (mm) and load ``load_of(run_id, radius_mm)`` N."""
    assert main(["export-design", str(d), "--stage", "screening"]) == 0
    header, _, body = _design(d)
    radius = {r[0]: float(r[header.index("bond.radius")]) for r in body}
    table = d / "all.csv"

    def write(load_of):
        table.write_text("run_id,crushing_displacement,crushing_load\nunit,mm,N\n" + "".join(
            f"{rid},{2 * r:.4f},{load_of(rid, r):.3f}\n" for rid, r in radius.items()))

    return table, radius, write


def _counts(d):
    from bondcal.study.store import Store

    with Store.open(d, readonly=True) as store:
        return store.counts("screening")


def test_export_import_round_trip_through_the_cli(external_study, capsys):
    d = external_study
    assert main(["export-design", str(d), "--stage", "screening"]) == 0
    header, units, body = _design(d)
    assert header[0] == "run_id" and units[header.index("bond.radius")] == "mm" and len(body) == 12
    ids = [r[0] for r in body]
    radius_mm = {r[0]: float(r[header.index("bond.radius")]) for r in body}
    # a table for the first 10 runs (made-up but plausible values), a force export for run 11
    table = d / "edem_results.csv"
    table.write_text("run_id,crushing_displacement,crushing_load\nunit,mm,N\n"
                     + "".join(f"{rid},{2 * radius_mm[rid]:.4f},{300 * radius_mm[rid]:.3f}\n" for rid in ids[:10]))
    x, f = _hertz_then_drop()
    export = d / f"{ids[10]}_top_plate.txt"
    export.write_text("\n".join(EDEM_HEADER) + "\nTime (s);Position Z (mm);Total Force Z (N)\n"
                      + "".join(f"{xi / 50:.6e};{5 - xi:.6f};{-fi:.5f}\n" for xi, fi in zip(x, f)))
    capsys.readouterr()
    assert main(["import-results", str(d), str(table), str(export)]) == 0
    out = capsys.readouterr().out
    assert "imported 11 run(s) (11 ok)" in out and f"still pending: {ids[11]}" in out
    assert _counts(d) == {"ok": 11, "pending": 1}
    # the study goes on with the imported runs and still waits for the last one
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 3
    from bondcal.study.store import Store

    with Store.open(d, readonly=True) as store:
        runs = store.runs("screening").set_index("run_id")
    assert runs.loc[ids[0], "crushing_load_N"] == pytest.approx(300 * radius_mm[ids[0]])
    assert runs.loc[ids[0], "crushing_displacement_m"] == pytest.approx(2e-3 * radius_mm[ids[0]])
    assert runs.loc[ids[10], "crushing_load_N"] == pytest.approx(60.0, rel=1e-3)
    # importing the same file again is harmless; the last run completes the stage
    assert main(["import-results", str(d), str(table)]) == 0
    assert main(["export-design", str(d), "--stage", "screening"]) == 0
    assert [r[0] for r in _design(d)[2]] == [ids[11]]
    table.write_text(f"run_id,Y1,Y2,status,message\nunit,mm,N,,\n{ids[11]},,,failed,EDEM crashed\n")
    assert main(["import-results", str(d), str(table)]) == 0
    assert _counts(d) == {"ok": 11, "failed": 1}


def test_the_exported_results_template_refuses_another_designs_results(external_study, capsys):
    """results.csv carries the design's factor columns: filled for another study's design (the same
    run ids, other points) it is refused, not stored as this design's runs."""
    d = external_study
    assert main(["export-design", str(d), "--stage", "screening"]) == 0
    header, units, body = _design(d)
    rows = list(csv.reader((d / "external" / "screening" / "results.csv").open()))
    assert rows[0][5:] == header[1:] and rows[1][5:] == units[1:]  # the design's columns and units
    assert [r[5:] for r in rows[2:]] == [r[1:] for r in body]
    for r in rows[2:]:
        r[1], r[2] = "0.45", "60"
    mine, other = d / "mine.csv", d / "other.csv"
    with mine.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    col = 5 + header.index("bond.radius") - 1
    rows[4][col] = f"{float(rows[4][col]) * 1.1:.6g}"  # another design's radius for run 3
    with other.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    capsys.readouterr()
    assert main(["import-results", str(d), str(other)]) == 2
    err = capsys.readouterr().err
    assert "run screening-003: bond.radius" in err and "another design" in err
    assert _counts(d) == {"pending": 12}
    assert main(["import-results", str(d), str(mine)]) == 0
    assert _counts(d) == {"ok": 12}


def test_overwriting_a_run_a_finished_stage_used_computes_that_stage_again(external_study, capsys):
    """--overwrite replaces a screening run after the screening is done: its ANOVA and results.csv
    must not stay those of the old value while the store holds the new one."""
    import pandas as pd

    d = external_study
    table, radius, write = _full_table(d)

    write(lambda rid, r: 300 * r * (1 + 0.01 * int(rid[-3:])))
    assert main(["import-results", str(d), str(table)]) == 0
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 3  # screening done, ascent pending
    done = d / "stages/screening/done.json"
    assert done.is_file()
    write(lambda rid, r: 300 * r * (1 + 0.01 * int(rid[-3:])) * (3.0 if rid == "screening-003" else 1.0))
    capsys.readouterr()
    assert main(["import-results", str(d), str(table), "--overwrite"]) == 0
    assert "stage(s) screening were computed from the replaced run(s)" in capsys.readouterr().err
    assert not done.exists()
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 3
    res = pd.read_csv(d / "stages/screening/results.csv").set_index("run_id")
    assert res.loc["screening-003", "crushing_load_N"] == pytest.approx(900 * radius["screening-003"] * 1.03, rel=1e-3)
    # the same values again replace nothing, and leave the stage done
    capsys.readouterr()
    assert main(["import-results", str(d), str(table), "--overwrite"]) == 0
    assert "computed from the replaced" not in capsys.readouterr().err and done.is_file()


def test_overwrite_killed_right_after_storing_leaves_no_stage_done_from_the_old_values(external_study, monkeypatch):
    """The stages computed from a replaced run are marked not done before the new values are
    stored: a kill right after the import's commit left the screening done with the old ANOVA."""
    from bondcal.study.store import Store

    d = external_study
    table, _, write_loads = _full_table(d)

    def write(scale):
        write_loads(lambda rid, r: 300 * r * (1 + 0.01 * int(rid[-3:])) * scale(rid))

    write(lambda rid: 1.0)
    assert main(["import-results", str(d), str(table)]) == 0
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 3
    done = d / "stages/screening/done.json"
    assert done.is_file()
    write(lambda rid: 3.0 if rid == "screening-003" else 1.0)
    original = Store.import_results

    def then_killed(self, *args, **kwargs):
        original(self, *args, **kwargs)
        raise KeyboardInterrupt  # the process dies right after the commit

    monkeypatch.setattr(Store, "import_results", then_killed)
    assert main(["import-results", str(d), str(table), "--overwrite"]) == 130
    assert not done.exists()


@pytest.mark.parametrize("body,match", [
    ("screening-099,0.4,50", "unknown run id 'screening-099'"),
    ("screening-001,0.4,50\nscreening-001,0.4,50", "run id 'screening-001' appears twice"),
    ("screening-001,,50", "run screening-001: crushing_displacement is missing"),
    ("screening-001,0.4,fifty", "run screening-001: crushing_load is not a number: 'fifty'"),
    ("unit-row-bad", "Unknown unit 'inches'"),
])
def test_bad_results_file_exits_2_and_stores_nothing(external_study, capsys, body, match):
    d = external_study
    table = d / "bad.csv"
    units = "inches" if body == "unit-row-bad" else "mm"
    body = "screening-001,0.4,50" if body == "unit-row-bad" else body
    # a valid row first: it must not be stored either
    table.write_text(f"run_id,crushing_displacement,crushing_load\nunit,{units},N\nscreening-002,0.4,50\n{body}\n")
    capsys.readouterr()
    assert main(["import-results", str(d), str(table)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bondcal import-results: error:") and "\n" not in err
    assert re.search(match, err) and "bad.csv" in err
    assert _counts(d) == {"pending": 12}


def test_force_export_without_crush_exits_2_unless_allowed(external_study, capsys):
    d = external_study
    x = np.linspace(0, 0.5, 200)
    f = d / "screening-003.csv"
    f.write_text("Position Z (mm),Force Z (N)\n" + "".join(f"{a},{100 * a ** 1.5}\n" for a in x))
    capsys.readouterr()
    assert main(["import-results", str(d), str(f)]) == 2
    err = capsys.readouterr().err
    assert "screening-003.csv, run screening-003: no crushing point" in err
    assert _counts(d) == {"pending": 12}
    assert main(["import-results", str(d), str(f), "--allow-no-crush"]) == 0
    assert _counts(d) == {"pending": 11, "no-crush": 1}


def test_export_design_never_replaces_a_results_table_being_filled_in(external_study, capsys):
    d = external_study
    assert main(["export-design", str(d), "--stage", "screening"]) == 0
    assert main(["export-design", str(d), "--stage", "screening"]) == 0  # unchanged since: replaced freely
    results = d / "external" / "screening" / "results.csv"
    filled = results.read_text().replace("screening-001,,,,", "screening-001,0.41,52.3,,")
    results.write_text(filled)  # the user's half-done work, not imported yet
    capsys.readouterr()
    assert main(["export-design", str(d), "--stage", "screening", "--packing"]) == 2  # was 0, the values lost
    err = [line for line in capsys.readouterr().err.splitlines()  # the packing is made before the check:
           if not line.startswith("bondcal: compiling")]  # on a cold numba cache, that notice comes first
    assert len(err) == 1 and f"{results}: not written by export-design, or edited since" in err[0]
    assert results.read_text() == filled and not (results.parent / "packing.csv").exists()  # nothing written
    assert main(["export-design", str(d), "--stage", "screening", "--overwrite"]) == 0
    assert "0.41" not in results.read_text()


def test_export_design_out_keeps_a_users_own_file_of_the_same_name(external_study, tmp_path, capsys):
    own = tmp_path / "edem-project"
    own.mkdir()
    (own / "design.csv").write_text("my EDEM design notes\n")
    capsys.readouterr()
    assert main(["export-design", str(external_study), "--stage", "screening", "--out", str(own)]) == 2
    assert (own / "design.csv").read_text() == "my EDEM design notes\n"
    assert sorted(p.name for p in own.iterdir()) == ["design.csv"]


@pytest.mark.parametrize("out", ["a file", "a file/sub"])
def test_export_design_out_that_cannot_be_a_folder_is_one_line(external_study, tmp_path, capsys, out):
    (tmp_path / "a file").write_text("x")
    capsys.readouterr()
    assert main(["export-design", str(external_study), "--stage", "screening", "--out", str(tmp_path / out)]) == 2
    err = capsys.readouterr().err  # was a FileExistsError / NotADirectoryError traceback
    assert err.count("\n") == 1 and f"--out {tmp_path / out}" in err and "not a folder" in err  # check_out_path's line


def test_export_design_bad_stage(external_study, capsys):
    assert main(["export-design", str(external_study), "--stage", "screenin"]) == 2
    assert "Did you mean 'screening'" in capsys.readouterr().err
    assert main(["export-design", str(external_study), "--stage", "factorial"]) == 2
    assert "no planned runs yet" in capsys.readouterr().err


def test_decimal_commas_with_semicolons(tmp_path):
    x, f = _hertz_then_drop()
    text = "Zeit (s);Position Z (mm);Kraft Z (N)\n" + "".join(
        f"{xi / 50:.6e};{xi:.6f};{fi:.5f}\n".replace(".", ",") for xi, fi in zip(x, f))
    curve = read_force_export(_write(tmp_path / "screening-001.csv", text), columns={"force": "Kraft", "position": 1},
                              units={"position": "mm"})
    assert result_from_curve({}, curve, drop_fraction=0.3).crushing_load_N == pytest.approx(60.0, rel=1e-3)


def test_results_table_from_excel_with_semicolons_and_decimal_commas(tmp_path):
    text = "\ufeffrun_id;crushing_displacement;crushing_load\nunit;mm;N\nscreening-001;0,45;58,7\n"
    res = read_results_table(_write(tmp_path / "r.csv", text), _points())
    assert res["screening-001"].crushing_displacement_m == pytest.approx(0.45e-3)
    assert res["screening-001"].crushing_load_N == pytest.approx(58.7)


def test_import_refused_when_the_study_engine_is_not_external(tmp_path, capsys):
    d = tmp_path / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    table = _write(tmp_path / "r.csv", "run_id,Y1,Y2\nunit,mm,N\nscreening-001,0.4,50\n")
    capsys.readouterr()
    assert main(["import-results", str(d), str(table)]) == 2
    assert "import-results stores runs of the external engine only" in capsys.readouterr().err


@settings(max_examples=25, deadline=None)
@given(order=st.permutations(list(range(6))), n=st.integers(0, 6))
def test_partial_import_returns_exactly_the_rows_given(tmp_path_factory, order, n):
    pts = _points(6)
    ids = list(pts)
    chosen = [ids[i] for i in order[:n]]
    text = "run_id,Y1,Y2\nunit,mm,N\n" + "".join(f"{rid},{0.1 + i},{10 + i}\n" for i, rid in enumerate(chosen))
    res = read_results_table(_write(tmp_path_factory.mktemp("p") / "r.csv", text), pts)
    assert list(res) == chosen
    for i, rid in enumerate(chosen):
        assert res[rid].point == pts[rid] and res[rid].crushing_load_N == 10 + i


@pytest.mark.parametrize("delim", ["\t", ";", ","])
def test_results_table_delimiter_is_the_one_every_line_has(tmp_path, delim):
    # a comma inside a tab or semicolon header's label, decimal commas in the values
    label = "message, if any" if delim != "," else "message"
    rows = [["run_id", "crushing_displacement (mm)", "crushing_load (N)", label],
            ["screening-001", "0.45", "58.7", ""], ["screening-002", "0.5", "60", "ok"]]
    if delim != ",":
        rows = [[c.replace(".", ",") for c in r] for r in rows]
    got = read_results_table(_write(tmp_path / "r.txt", "\n".join(delim.join(r) for r in rows) + "\n"), _points())
    assert got["screening-001"].crushing_displacement_m == pytest.approx(0.45e-3)
    assert got["screening-002"].crushing_load_N == pytest.approx(60.0)


def _filled_template(d, path, load=lambda rid, r: 300 * r, disp=lambda rid, r: 2 * r, rows=None, factors=True):
    """DIR/external/screening/results.csv (export-design's template) filled in mm and N; the
    radius (mm) of each run sets its values. ``factors=False`` drops the factor columns."""
    assert main(["export-design", str(d), "--stage", "screening"]) == 0
    table = list(csv.reader((d / "external" / "screening" / "results.csv").open()))
    col = table[0].index("bond.radius")
    body = [r for r in table[2:] if rows is None or r[0] in rows]
    for r in body:
        rad = float(r[col])
        r[1], r[2] = f"{disp(r[0], rad):.6g}", f"{load(r[0], rad):.6g}"
    out = [r if factors else r[:5] for r in table[:2] + body]
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(out)
    return path


@pytest.mark.parametrize("slip,column,hint", [
    ("load", "crushing load", "values in kN written as N?"),
    ("disp", "crushing displacement", "values in m written as mm?"),
])
def test_a_column_orders_of_magnitude_from_the_target_is_a_unit_slip(external_study, capsys, slip, column, hint):
    """kN typed into an N column (0.06 for 60 N), or m into a mm column, passed the 1e7 N bound and
    went into the ANOVA; now refused, naming the file, the column and the likely slip."""
    d = external_study
    kw = {"load": lambda rid, r: 0.3 * r} if slip == "load" else {"disp": lambda rid, r: 2e-3 * r}
    table = _filled_template(d, d / "slip.csv", **kw)
    capsys.readouterr()
    assert main(["import-results", str(d), str(table)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "slip.csv" in err and f"column {column}" in err and hint in err
    assert _counts(d) == {"pending": 12}
    assert main(["import-results", str(d), str(table), "--no-magnitude-check"]) == 0
    assert _counts(d) == {"ok": 12}


def test_one_slipped_row_among_plausible_ones_is_named(external_study, capsys):
    d = external_study
    table = _filled_template(d, d / "row.csv", load=lambda rid, r: 300 * r / (1000 if rid == "screening-004" else 1))
    capsys.readouterr()
    assert main(["import-results", str(d), str(table)]) == 2
    err = capsys.readouterr().err
    assert "row.csv: run screening-004: crushing load" in err and "kN written as N" in err
    assert _counts(d) == {"pending": 12}


def test_values_far_from_the_target_but_like_the_stored_runs_are_imported(external_study, capsys):
    """A model whose loads are all far below the target is a real (out-of-reach) study, not a
    slip: the rest of its runs, alike the stored ones, are imported without the flag."""
    d = external_study
    ids = [f"screening-{i:03d}" for i in range(1, 13)]
    low = {"load": lambda rid, r: 0.3 * r}
    first = _filled_template(d, d / "first.csv", rows=ids[:11], **low)
    assert main(["import-results", str(d), str(first), "--no-magnitude-check"]) == 0
    last = _filled_template(d, d / "last.csv", rows=ids[11:], **low)
    assert main(["import-results", str(d), str(last)]) == 0
    assert _counts(d) == {"ok": 12}


def test_a_table_without_factor_columns_is_imported_with_a_warning(external_study, capsys):
    """The older template (run_id and the responses only) cannot be checked against the design:
    it is imported, with one warning line saying so; the template with its factor columns is not."""
    d = external_study
    bare = _filled_template(d, d / "bare.csv", factors=False, rows=["screening-001", "screening-002"])
    capsys.readouterr()
    assert main(["import-results", str(d), str(bare)]) == 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("bondcal import-results: warning:") and "\n" not in err
    assert "bare.csv: screening-001, screening-002" in err and "bond.radius" in err
    assert "could not be checked against the design" in err
    full = _filled_template(d, d / "full.csv")
    capsys.readouterr()
    assert main(["import-results", str(d), str(full)]) == 0
    assert "warning" not in capsys.readouterr().err
    assert _counts(d) == {"ok": 12}


@pytest.mark.parametrize("opts,match", [
    ({"units": "mm"}, "'units' must be a table"),  # was ValueError: dictionary update sequence
    ({"units": {"bond.radius": 5}}, "'units' must be a table"),  # was AttributeError: 'int' ... 'strip'
    ({"delimiter": ";;"}, "'delimiter' must be one character"),  # failed only when a file was read
    ({"delimiter": 5}, "'delimiter' must be one character"),
    ({"force_column": 1.5}, "'force_column' must be a header label .* or a 0-based column index"),
    ({"force_column": -1}, "'force_column' must be"),  # refused only when a file was read
    ({"force_column": True}, "'force_column' must be"),  # was looked up as a header "True"
    ({"time_unit": 5}, "'time_unit' must be a unit name"),  # was AttributeError
])
def test_external_options_of_the_wrong_kind_are_one_line(opts, match):
    with pytest.raises(ConfigError, match=match) as exc:
        get_engine("external", **opts)
    assert "\n" not in str(exc.value)


def test_a_file_given_twice_to_import_results_is_named_as_such(external_study, capsys):
    """It was refused as "run X is also in" the very same file."""
    d = external_study
    assert main(["export-design", str(d), "--stage", "screening"]) == 0
    header, _, body = _design(d)
    table = d / "edem_results.csv"
    table.write_text("run_id,crushing_displacement,crushing_load\nunit,mm,N\n"
                     + "".join(f"{r[0]},0.4,50\n" for r in body[:3]))
    capsys.readouterr()
    assert main(["import-results", str(d), str(table), str(d / "." / "edem_results.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the same file is given twice" in err and "also in" not in err, err
    assert _counts(d) == {"pending": 12}


def test_a_link_loop_given_as_a_results_file_is_one_line(external_study, capsys):
    """Two links naming each other: the check for a file given twice resolved it, a RuntimeError traceback."""
    d = external_study
    (d / "a.csv").symlink_to(d / "b.csv")
    (d / "b.csv").symlink_to(d / "a.csv")
    capsys.readouterr()
    assert main(["import-results", str(d), str(d / "a.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"bondcal import-results: error: {d / 'a.csv'}") and "symbolic links" in err
    assert _counts(d) == {"pending": 12}


def test_blank_rows_of_a_results_table_cost_no_memory_and_keep_the_line_numbers(tmp_path):
    """A template's empty rows (",,,,,,,,,") were each split into cells before being dropped: a
    55 MB table of them took 1.6 GB and 36 s."""
    import tracemalloc

    from bondcal.engines.results_table import read_results_table

    p = tmp_path / "results.csv"
    blank = ",,,,,,,,,\n" * 300_000
    p.write_text("run_id,crushing_displacement_m,crushing_load_N,a,b,c,d,e,f,g\nr1,4e-4,50,,,,,,,\n" + blank)
    tracemalloc.start()
    try:
        got = read_results_table(p, ["r1"])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert got["r1"].crushing_load_N == 50.0
    assert peak < 15 * p.stat().st_size  # was 27 times the file
    p.write_text(p.read_text() + "r2,4e-4,50,,,,,,,\n")
    with pytest.raises(InputFileError, match=rf"line {2 + 300_000 + 1}: unknown run id 'r2'"):
        read_results_table(p, ["r1"])


@pytest.mark.parametrize("column,unit,value", [("status", "", "failed"), ("bond.radius", "mm", None)])
def test_a_column_given_twice_in_a_results_table_is_refused(external_study, capsys, column, unit, value):
    """A second status column saying 'failed' was ignored (the first, empty, made the runs ok); a
    second factor column was not the one checked against the design."""
    d = external_study
    table = _filled_template(d, d / "twice.csv")
    rows = list(csv.reader(table.open()))
    col = rows[0].index(column) if column in rows[0] else None
    body = [r + [value if value is not None else r[col]] for r in rows[2:]]
    with table.open("w", newline="") as fh:
        csv.writer(fh).writerows([rows[0] + [column], rows[1] + [unit], *body])
    capsys.readouterr()
    assert main(["import-results", str(d), str(table)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"twice.csv, line 1: two columns for {column}" in err
    assert _counts(d) == {"pending": 12}


def test_export_designs_record_is_never_a_pipe_read_nor_a_link_written_through(external_study, tmp_path, capsys):
    """.bondcal-export.json as a named pipe hung export-design (read, then written); as a link, the
    record was written into the link's target (a user's file)."""
    import os
    import subprocess
    import sys

    users = tmp_path / "notes.csv"
    users.write_text("my own notes\n")
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / ".bondcal-export.json").symlink_to(users)
    capsys.readouterr()
    assert main(["export-design", str(external_study), "--stage", "screening", "--out", str(linked)]) == 2
    assert ".bondcal-export.json: not a regular file" in capsys.readouterr().err
    assert users.read_text() == "my own notes\n" and sorted(p.name for p in linked.iterdir()) == [".bondcal-export.json"]
    piped = tmp_path / "piped"
    piped.mkdir()
    os.mkfifo(piped / ".bondcal-export.json")
    done = subprocess.run([sys.executable, "-m", "bondcal", "export-design", str(external_study), "--stage",
                           "screening", "--out", str(piped)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and ".bondcal-export.json: not a regular file" in done.stderr
    assert sorted(p.name for p in piped.iterdir()) == [".bondcal-export.json"]


def test_a_results_table_saved_as_excels_unicode_text_is_read(external_study, capsys):
    """Excel's "Unicode Text" (UTF-16 with tabs) was decoded as Latin-1: no 'run_id' column was
    seen, and the table was refused as a force export whose name names no run."""
    d = external_study
    table = _filled_template(d, d / "filled.csv")
    rows = list(csv.reader(table.open()))
    unicode_text = d / "filled.txt"
    unicode_text.write_text("\n".join("\t".join(r) for r in rows) + "\n", encoding="utf-16")
    assert main(["import-results", str(d), str(unicode_text)]) == 0, capsys.readouterr().err
    from bondcal.study.store import Store

    with Store.open(d, readonly=True) as store:
        runs = store.runs("screening").set_index("run_id")
    for r in rows[2:]:  # the values as typed (mm, N)
        assert runs.loc[r[0], "crushing_load_N"] == pytest.approx(float(r[2]))
        assert runs.loc[r[0], "crushing_displacement_m"] == pytest.approx(float(r[1]) * 1e-3)


def test_runs_bondcal_advise_leaves_pending_do_not_stop_import_results(external_study, capsys):
    """`bondcal advise` on an external study plans its candidates' runs ('advise@NAME') and exits
    3; that label was read as a test series the study lacks, so every import-results stopped, and
    export-design refused the stage the pending line named. The candidate's model is exported."""
    import json

    from bondcal.study.advise import SIZE_FACTORS, candidates
    from bondcal.study.campaign import Campaigns, PendingRuns
    from bondcal.study.config import load
    from bondcal.study.events import EventLog
    from bondcal.study.store import Store

    d = external_study
    config = load(d / "study.toml")
    name = next(iter(SIZE_FACTORS))  # a candidate granule of another size
    with Store.open(d) as store, pytest.raises(PendingRuns, match=f"export-design .* --stage advise@{name}"):
        Campaigns(config, store, EventLog(d), executor="local", workers=1, retry_failed=False,
                  progress=False)(f"advise@{name}", [{"bond.radius": 2e-4}])
    table = _filled_template(d, d / "filled.csv")  # the screening's runs, imported as before
    capsys.readouterr()
    assert main(["import-results", str(d), str(table)]) == 0, capsys.readouterr().err
    assert _counts(d) == {"ok": 12}
    assert main(["export-design", str(d), "--stage", f"advise@{name}"]) == 0, capsys.readouterr().err
    fixed = json.loads((d / "external" / f"advise@{name}" / "model.json").read_text())["fixed_parameters"]
    want = next(c for c in candidates(config)[0] if c.name == name).config.model["granule.diameter"]
    assert fixed["granule.diameter"] == pytest.approx(want) and want != config.model["granule.diameter"]


def test_a_results_table_that_is_broken_utf16_names_no_option_import_results_lacks(external_study, capsys):
    """A table that looks like UTF-16 (its byte-order mark) but does not decode was told to 'give
    the right encoding with --encoding', an option of `bondcal target` that import-results lacks."""
    bad = external_study / "broken.txt"
    bad.write_bytes(b"\xff\xfe" + "run_id\tcrushing_load_N\n".encode("utf-16-le") + b"\x00\xd8\x41\x00")  # a lone surrogate
    assert main(["import-results", str(external_study), str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and "UTF-16" in err
    assert "--encoding" not in err and "UTF-8" in err
