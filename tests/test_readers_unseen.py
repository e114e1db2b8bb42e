"""Exports of testers the readers were not written for: texture analysers (Stable Micro Systems
Exponent, Brookfield), Mecmesin Emperor, MTI, and text blocks before and after the raw data.

Every expected value is derived from the SYNTHETIC curve the test writes, not from the reader.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bondcal.core.errors import InputFileError
from bondcal.experiment import compute_targets, curvegen, read_curves

from paths import DATA


@pytest.fixture(scope="module")
def curve():
    return curvegen.tester_curve(np.random.default_rng(34))


def _table(xs, fs, sep, fmt="{:.6f}"):
    return "".join(f"{fmt.format(a)}{sep}{fmt.format(b)}\n" for a, b in zip(xs, fs))


def _check_point(curves, curve):
    """The crushing point of the curve written, within the detector's accuracy on noisy toes."""
    r = compute_targets(curves)
    assert r.load_N == pytest.approx(curve.crushing_load_N, abs=1e-6)
    assert r.displacement_m == pytest.approx(curve.crushing_displacement_m, abs=10e-6)


# --- a summary after the data -------------------------------------------------------------------

_TRAILERS = {
    "key/value rows": "\nPeak Force (N){s}58.0\nDistance at Peak (mm){s}0.45\n",
    "results table": "\n\nTest ID{s}Force 1 (N){s}Distance 1 (mm)\nTest 1{s}58.0{s}0.45\n",
    "end marker, no blank row": "End of test\n",
    "a title, then numbers": "\nStatistics\n{s}Mean{s}S.D.\nForce{s}58.0{s}1.2\n",
}


@pytest.mark.parametrize("sep", [",", "\t", ";"])
@pytest.mark.parametrize("trailer", list(_TRAILERS))
def test_a_summary_after_the_data_is_not_read_as_data(tmp_path, curve, sep, trailer):
    """A peak table or an end marker after the raw data was refused as "'Peak Force (N)' is not a
    number"; it is left out of the curve, and its key/value rows kept in the metadata."""
    p = tmp_path / "run.csv"
    text = f"Distance (mm){sep}Force (N)\n" + _table(curve.displacement_m * 1e3, curve.force_N, sep)
    p.write_text(text + _TRAILERS[trailer].format(s=sep), encoding="utf-8")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-9)
    np.testing.assert_allclose(c.force_N, curve.force_N, atol=1e-6)
    trailer_text = _TRAILERS[trailer].format(s=sep)
    blank = len(trailer_text) - len(trailer_text.lstrip("\n"))
    assert c.metadata["trailer_row"] == 1 + len(curve.force_N) + blank + 1  # names, data, blank rows
    _check_point([c], curve)


def test_a_summary_after_the_data_of_a_workbook_is_not_read_as_data(tmp_path, curve):
    openpyxl = pytest.importorskip("openpyxl")
    wb = openpyxl.Workbook()
    ws = wb.active
    ws.append(["Distance (mm)", "Force (N)"])
    for a, b in zip(curve.displacement_m * 1e3, curve.force_N):
        ws.append([float(a), float(b)])
    ws.append([])
    ws.append(["Peak Force (N)", 58.5])
    p = tmp_path / "run.xlsx"
    wb.save(p)
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, curve.force_N, atol=1e-9)
    assert c.metadata["trailer"] == {"Peak Force (N)": "58.5"}


@pytest.mark.parametrize("bad", ["abc", "Break"])
def test_a_word_inside_the_data_is_still_refused(tmp_path, curve, bad):
    """Only text after the last row of numbers is a summary: a word among the data rows is a bad
    cell, refused naming its row as before."""
    rows = _table(curve.displacement_m * 1e3, curve.force_N, ",").splitlines()
    rows[100] = f"{bad},1.0"
    p = tmp_path / "bad.csv"
    p.write_text("Distance (mm),Force (N)\n" + "\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(InputFileError, match=rf"row 102, column 1 .*'{bad}' is not a number"):
        read_curves(p)


def test_a_damaged_last_row_is_still_refused(tmp_path, curve):
    """A last row cut short or with a bad number (not a word) is no summary."""
    p = tmp_path / "cut.csv"
    p.write_text("Distance (mm),Force (N)\n" + _table(curve.displacement_m * 1e3, curve.force_N, ",")
                 + "0.9,#VALUE!\n", encoding="utf-8")
    with pytest.raises(InputFileError, match=r"'#VALUE!' is not a number"):
        read_curves(p)


# --- a results table above the data -------------------------------------------------------------

_RESULTS_ABOVE = {
    "one row per specimen": "Test No{s}Max Force (N){s}Deformation at Max Force (mm)\n1{s}58.0{s}0.45\n"
                            "2{s}57.1{s}0.44\n\n",
    "texture analyser's peak table": "Test ID{s}Force 1 (N){s}Distance 1 (mm)\nTest 1{s}58.0{s}0.45\n\n",
}


@pytest.mark.parametrize("sep", [",", "\t"])
@pytest.mark.parametrize("above", list(_RESULTS_ABOVE))
def test_a_results_table_above_the_raw_data_is_passed_over(tmp_path, curve, sep, above):
    """A results table above the raw data (Mecmesin, Lloyd and texture analyser exports) was taken
    for the names row: "a results table? bondcal reads the raw data", or "'Time (s)' is not a
    number"; the raw data's names row below it is read."""
    p = tmp_path / "run.csv"
    p.write_text(_RESULTS_ABOVE[above].format(s=sep) + f"Deformation (mm){sep}Force (N)\n"
                 + _table(curve.displacement_m * 1e3, curve.force_N, sep), encoding="utf-8")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-9)
    np.testing.assert_allclose(c.force_N, curve.force_N, atol=1e-6)
    _check_point([c], curve)


def test_a_results_table_alone_is_still_named_as_one(tmp_path):
    p = tmp_path / "summary.csv"
    p.write_text("Test No,Max Force (N),Deformation at Max Force (mm)\n1,58.0,0.45\n2,57.1,0.44\n", encoding="utf-8")
    with pytest.raises(InputFileError, match="results table"):
        read_curves(p)


def test_a_results_table_above_stacked_blocks(tmp_path, curve):
    """Below a results table, specimens stacked under copies of one names row are still two curves
    (a copy of the names row is a new block, not a table to look past)."""
    names = "Specimen: S{k}\nDeformation (mm),Force (N)\n"
    block = _table(curve.displacement_m * 1e3, curve.force_N, ",")
    p = tmp_path / "run.csv"
    p.write_text(_RESULTS_ABOVE["one row per specimen"].format(s=",") + names.format(k=1) + block
                 + names.format(k=2) + block, encoding="utf-8")
    curves = read_curves(p)
    assert [c.name for c in curves] == ["S1", "S2"]
    for c in curves:
        np.testing.assert_allclose(c.force_N, curve.force_N, atol=1e-6)


# --- the layouts of tests/data/unseen-testers ---------------------------------------------------

_UNSEEN = DATA / "unseen-testers"
_EXPECTED = json.loads((_UNSEEN / "expected.json").read_text(encoding="utf-8"))
#: Options a layout needs: MTI writes no units.
_OPTIONS = {"mti_load_disp.txt": {"displacement_unit": "in", "force_unit": "lbf"}}


@pytest.mark.parametrize("name", sorted(_EXPECTED))
def test_unseen_tester_layouts_give_the_crushing_points_written(name):
    """Each SYNTHETIC file gives the crushing point its generator computed from the values it
    wrote (noise-free curves: the samples themselves)."""
    curves = read_curves(_UNSEEN / name, **_OPTIONS.get(name, {}))
    assert [c.name for c in curves] == list(_EXPECTED[name])
    r = compute_targets(curves, outlier="none")
    for (_, row), (d, f) in zip(r.per_curve.iterrows(), _EXPECTED[name].values()):
        assert row.crushing_displacement_m == pytest.approx(d, abs=1e-9)
        assert row.crushing_load_N == pytest.approx(f, rel=1e-9)


def test_the_files_are_what_the_generator_writes(tmp_path):
    """The data folder is reproducible from make_files.py (so a layout change is made there)."""
    import importlib.util
    import shutil

    shutil.copy(_UNSEEN / "make_files.py", tmp_path / "make_files.py")
    spec = importlib.util.spec_from_file_location("make_files", tmp_path / "make_files.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main()
    for name in [*_EXPECTED, "expected.json"]:
        assert (tmp_path / name).read_bytes() == (_UNSEEN / name).read_bytes(), name


# --- one travel column for several specimens' forces --------------------------------------------

def test_one_travel_for_several_labelled_forces_is_several_specimens(tmp_path, curve):
    """``Distance (mm), Force (g), Force (g)`` under ``, Test 1, Test 2`` (curves exported on one
    travel axis) was refused as "columns 2 and 3 all look like the force"; each labelled force
    column is now its specimen's curve on the shared travel."""
    g = 9.80665e-3
    scale = {"Test 1": 1.0, "Test 2": 0.8, "Test 3": 1.2}
    rows = ["\t" + "\t".join(scale), "Distance (mm)\t" + "\t".join(["Force (g)"] * 3)]
    rows += [f"{x * 1e3:.6f}\t" + "\t".join(f"{f * k / g:.5f}" for k in scale.values())
             for x, f in zip(curve.displacement_m, curve.force_N)]
    p = tmp_path / "shared.txt"
    p.write_text("\n".join(rows) + "\n", encoding="utf-8")
    curves = read_curves(p)
    assert [c.name for c in curves] == list(scale)
    r = compute_targets(curves, outlier="none")
    for c, (_, row), k in zip(curves, r.per_curve.iterrows(), scale.values()):
        np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-9)
        np.testing.assert_allclose(c.force_N, curve.force_N * k, atol=1e-6)
        assert row.crushing_load_N == pytest.approx(curve.crushing_load_N * k, abs=1e-5)


@pytest.mark.parametrize("above", ["", "Channels\n", "\tTest 1\tTest 1\n", "CH0\tCH1\tCH2\n"])
def test_one_travel_for_unlabelled_forces_is_still_refused(tmp_path, curve, above):
    """Without a distinct label above each, two force columns beside one travel may be two load
    cells of one test: refused, naming the columns and what to do."""
    rows = [f"{x * 1e3:.6f}\t{f:.5f}\t{f:.5f}" for x, f in zip(curve.displacement_m, curve.force_N)]
    p = tmp_path / "two.txt"
    p.write_text(above + "Distance (mm)\tForce 1 (N)\tForce 2 (N)\n" + "\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(InputFileError, match=r"columns 2 .* and 3 .* all look like the force, beside one "
                                             r"displacement column; pick one with --force-column"):
        read_curves(p)


# --- the table names each curve apart -------------------------------------------------------------

@pytest.mark.parametrize("stem", ["exponent_side_by_side_g", "granule_batch_A_2024-03-12_TA-XTplus_export"])
def test_the_targets_table_tells_side_by_side_curves_apart(tmp_path, curve, stem):
    """Curves of one file are named ``<file>:Test 1``, ``<file>:Test 2`` when another file has a
    ``Test 1`` too; the table cut names at 28 characters, and printed two identical rows of
    ``exponent_side_by_side_g:Test``. A name is cut at its start now, after widening to 60."""
    rows = ["Test 1\t\tTest 2\t", "Distance (mm)\tForce (N)\tDistance (mm)\tForce (N)"]
    rows += [f"{x * 1e3:.6f}\t{f:.5f}\t{x * 1e3:.6f}\t{f * 0.9:.5f}" for x, f in zip(curve.displacement_m, curve.force_N)]
    for name in (stem, "other"):
        (tmp_path / f"{name}.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    curves = read_curves([tmp_path / f"{stem}.txt", tmp_path / "other.txt"])
    names = [c.name for c in curves]
    assert len(set(names)) == 4
    table = compute_targets(curves, outlier="none").to_text().splitlines()[1:5]
    shown = [line.split("   ")[0].strip() for line in table]
    assert len(set(shown)) == 4, table
    for name, text in zip(names, shown):
        assert name.endswith(text.removeprefix("...")), (name, text)


# --- thousands grouped by spaces (French, Polish, Swedish... locales) -----------------------------

def _space_grouped(v: float, space: str) -> str:
    """``v`` with two decimals, a decimal comma and ``space`` between thousands: 5 914,30."""
    whole, frac = f"{v:.2f}".split(".")
    sign = "-" if whole.startswith("-") else ""
    digits = whole.lstrip("-")
    groups = [digits[max(0, k - 3):k] for k in range(len(digits), 0, -3)][::-1]
    return sign + space.join(groups) + "," + frac


@pytest.mark.parametrize("space", [" ", "\u00a0", "\u202f", "\u2009"])
@pytest.mark.parametrize("sep", [";", "\t"])
def test_thousands_grouped_by_spaces_are_read(tmp_path, curve, space, sep):
    """A texture analyser's force in grams passes 1,000 (58 N is 5914 g); Excel in a French or
    Polish locale writes it ``5 914,30`` (a no-break space), which was refused as not a number."""
    grams = np.round(curve.force_N / 9.80665e-3, 2)
    mm = np.round(curve.displacement_m * 1e3, 4)
    rows = [f"{_space_grouped(g, space)}{sep}{f'{x:.4f}'.replace('.', ',')}" for g, x in zip(grams, mm)]
    assert any(space in r for r in rows)
    p = tmp_path / "fr.csv"
    p.write_text(f"Force (g){sep}Distance (mm)\n" + "\n".join(rows) + "\n", encoding="utf-8")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, grams * 9.80665e-3, rtol=1e-12)
    np.testing.assert_allclose(c.displacement_m, mm * 1e-3, rtol=1e-12)
    r = compute_targets([c])
    assert r.load_N == pytest.approx(grams[curve.peak_index] * 9.80665e-3, rel=1e-12)


@pytest.mark.parametrize("bad", ["12 34,5", "1 2345,6", "0 123,4"])
def test_a_badly_grouped_cell_is_still_refused(tmp_path, curve, bad):
    rows = [f"{f:.3f};{x * 1e3:.4f}".replace(".", ",") for f, x in zip(curve.force_N, curve.displacement_m)]
    rows[50] = f"{bad};0,1"
    p = tmp_path / "bad.csv"
    p.write_text("Force (N);Distance (mm)\n" + "\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(InputFileError, match=rf"row 52, column 1 .*'{bad}' is not a number"):
        read_curves(p)


def test_names_pandas_made_unique_are_side_by_side_specimens(tmp_path, curve):
    """Side-by-side specimens read with pandas and written back get ``Force (g).1``,
    ``Distance (mm).1``: the unit was not read from such a name, and the columns were refused as
    "all look like the displacement"."""
    g = 9.80665e-3
    rows = ["Force (g),Distance (mm),Force (g).1,Distance (mm).1"]
    rows += [f"{f / g:.4f},{x * 1e3:.6f},{0.9 * f / g:.4f},{x * 1e3:.6f}"
             for x, f in zip(curve.displacement_m, curve.force_N)]
    p = tmp_path / "resaved.csv"
    p.write_text("\n".join(rows) + "\n", encoding="utf-8")
    a, b = read_curves(p)
    np.testing.assert_allclose(a.force_N, curve.force_N, atol=1e-6)
    np.testing.assert_allclose(b.force_N, 0.9 * curve.force_N, atol=1e-6)
    np.testing.assert_allclose(b.displacement_m, curve.displacement_m, atol=1e-9)


# --- a force that rises again after the crushing point --------------------------------------------

def _tare_step(curve, level: float, samples: int):
    """``curve``'s force with ``level`` added to its first ``samples`` samples: the record began
    before the load cell was zeroed (or with a step in it)."""
    f = curve.force_N.copy()
    f[:samples] += level
    return f


@pytest.mark.parametrize("seed", range(3))
def test_a_tare_step_early_in_the_record_is_not_its_crushing_point(seed):
    """+3 N on the first 20 samples, then 0 (0.05 N of noise, 100 um of approach): the detector's
    first fall of 30 % was the tare step itself ("crushed" at 3 N; a warning named it). The
    loading now rises from the level after the last step between two flat levels
    (``crushing._last_step``): the curve's own point, and no warning."""
    from bondcal.experiment.readers import Curve

    curve = curvegen.tester_curve(np.random.default_rng(seed), noise_N=0.05, approach_m=100e-6, clip_at_zero=False)
    c = Curve("stepped", "stepped.csv", curve.displacement_m, _tare_step(curve, 3.0, 20), {})
    r = compute_targets([c])
    assert r.load_N == curve.crushing_load_N
    assert r.displacement_m == pytest.approx(curve.crushing_displacement_m, abs=3e-6)
    assert not [w for w in r.warnings if "rises again" in w]


def test_no_rise_again_warning_on_the_noisy_fixtures_and_generated_curves():
    from bondcal.experiment.readers import Curve

    curves = [Curve(f"c{k}", f"c{k}.csv", c.displacement_m, c.force_N, {})
              for k, c in enumerate(curvegen.random_tester_curve(np.random.default_rng(s)) for s in range(60))]
    r = compute_targets(curves)
    assert not [w for w in r.warnings if "rises again" in w]


def test_a_specimen_named_by_letters_after_numbered_ones_is_data(tmp_path, curve):
    """In a specimen column ``1, 2, A1``, the rows of ``A1`` start with a word after the last row
    of numbers, as a summary would: they are rows of numbers under a word, so they stay data."""
    rows = ["Specimen,Distance (mm),Force (N)"]
    for spec, k in (("1", 1.0), ("2", 0.9), ("A1", 1.1)):
        rows += [f"{spec},{x * 1e3:.6f},{f * k:.5f}" for x, f in zip(curve.displacement_m, curve.force_N)]
    p = tmp_path / "specimens.csv"
    p.write_text("\n".join(rows) + "\n", encoding="utf-8")
    curves = read_curves(p)
    assert [c.name for c in curves] == ["1", "2", "A1"]
    np.testing.assert_allclose(curves[2].force_N, 1.1 * curve.force_N, atol=1e-5)


def test_an_abbreviated_travel_name_yields_to_the_full_one(tmp_path, curve):
    """``Disp`` is a displacement where nothing else is, but beside ``Axial Displacement (mm)`` a
    ``Disp Transducer (V)`` channel is not a second displacement column."""
    rows = ["Axial Displacement (mm),Disp Transducer (V),Axial Force (N)"]
    rows += [f"{x * 1e3:.6f},{x * 1e3 * 2.5:.6f},{f:.5f}" for x, f in zip(curve.displacement_m, curve.force_N)]
    p = tmp_path / "mts.csv"
    p.write_text("\n".join(rows) + "\n", encoding="utf-8")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-9)
