"""Tester exports a lab hands in, as a hostile user would: units, plausibility, tare, separators.

Every expected value is derived from the SYNTHETIC curve the test writes, not from the reader.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from bondcal.experiment import curvegen, read_curves


@pytest.fixture(scope="module")
def curve():
    return curvegen.tester_curve(np.random.default_rng(7))


def _write(path, header, xs, fs, sep=",", fmt="{:.6f}", decimal="."):
    lines = [header]
    for a, b in zip(xs, fs):
        lines.append(sep.join(fmt.format(v).replace(".", decimal) for v in (a, b)))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# --- units -------------------------------------------------------------------------------------

@pytest.mark.parametrize("header, sep, force_scale", [
    ("Weg (mm);Kraft (daN)", ";", 10.0),           # Zwick / European, decanewton
    ("Standard travel [mm]\tStandard force [daN]", "\t", 10.0),
    ("Extension (mm),Load (cN)", ",", 1e-2),       # fibre testers, centinewton
    ("Extension (mm),Load (kp)", ",", 9.80665),    # kilopond, the old German kgf
])
def test_common_tester_force_units_are_read(tmp_path, curve, header, sep, force_scale):
    p = _write(tmp_path / "u.csv", header, curve.displacement_m * 1e3, curve.force_N / force_scale, sep=sep,
               fmt="{:.8f}")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, curve.force_N, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("unit", ["µm", "μm", "um", "microns"])  # micro sign U+00B5 and Greek mu U+03BC
def test_micrometre_spellings_in_names_and_units_rows(tmp_path, curve, unit):
    x_um = curve.displacement_m * 1e6
    (c,) = read_curves(_write(tmp_path / "a.csv", f"Deformation ({unit}),Force (N)", x_um, curve.force_N))
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-11)
    p = _write(tmp_path / "b.txt", f"Deformation\tForce\n{unit}\tN", x_um, curve.force_N, sep="\t")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-11)


def test_a_daN_units_row_and_an_inch_column(tmp_path, curve):
    p = _write(tmp_path / "in.txt", "Position\tLoad\nin\tdaN", curve.displacement_m / 0.0254,
               curve.force_N / 10, sep="\t", fmt="{:.9f}")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.displacement_m, curve.displacement_m, atol=1e-10)
    np.testing.assert_allclose(c.force_N, curve.force_N, atol=1e-7)


# --- plausibility of the crushing point ----------------------------------------------------------

def test_millimetres_under_a_metre_header_are_warned_of(tmp_path, curve, capsys):
    from bondcal.cli import main

    p = _write(tmp_path / "m.csv", "Displacement (m),Force (N)", curve.displacement_m * 1e3, curve.force_N)
    assert main(["target", str(p), "--json"]) == 0
    err = capsys.readouterr().err.strip()
    mm = (curve.crushing_displacement_m * 1e3) * 1e3  # the file's mm read as m, in mm
    assert err.count("\n") == 0 and "m.csv" in err and "'Displacement'" in err and "--displacement-unit" in err
    said = float(re.search(r"crushing displacement ([\d.]+) mm", err).group(1))
    assert said == pytest.approx(mm, rel=0.01)  # about 450 mm: the detector's point, within 10 um of the known
    assert main(["target", str(p), "--displacement-unit", "mm"]) == 0
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("scale", [1.0, 1e-297, 1e-307])  # metres under a mm header; a subnormal travel
def test_a_crushing_displacement_under_a_micrometre_is_warned_of(tmp_path, curve, capsys, scale):
    """Metres written under a ``mm`` header gave 0.45 um, and a travel of 1e-310 m 4e-314 m,
    silently: no granule crushes within a micrometre of travel."""
    from bondcal.cli import main

    p = _write(tmp_path / "s.csv", "Displacement (mm),Force (N)", curve.displacement_m * scale, curve.force_N,
               fmt="{:.17g}")
    assert main(["target", str(p), "--json"]) == 0
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "s.csv" in err and "implausibly small" in err and "--displacement-unit" in err
    said = float(re.search(r"crushing displacement ([-\d.e+]+) mm", err).group(1))
    # the file holds scale x the generator's travel in m; read as mm, that number is the mm said
    assert said == pytest.approx(curve.crushing_displacement_m * scale, rel=0.02)
    if scale == 1.0:  # the file is in metres: said so, no warning
        assert main(["target", str(p), "--displacement-unit", "m"]) == 0
        assert "warning" not in capsys.readouterr().err


def test_newtons_under_a_kilonewton_header_are_warned_of(tmp_path, curve, capsys):
    from bondcal.cli import main

    p = _write(tmp_path / "kn.csv", "Displacement (mm),Force (kN)", curve.displacement_m * 1e3, curve.force_N)
    assert main(["target", str(p)]) == 0
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "kn.csv" in err and "'Force'" in err and "--force-unit" in err
    said = float(re.search(r"crushing load ([\d.e+]+) N", err).group(1))
    assert said == pytest.approx(curve.crushing_load_N * 1e3, rel=0.01)  # 58 N read as 58 kN


def test_a_folder_of_wrong_units_warns_in_a_few_lines(tmp_path, curve, capsys):
    from bondcal.cli import main

    for k in range(8):  # eight tests, not eight copies of one (a copy is a warning of its own)
        _write(tmp_path / f"s{k}.csv", "Displacement (m),Force (N)", curve.displacement_m * 1e3,
               curve.force_N * (1 + 1e-3 * k))
    assert main(["target", str(tmp_path)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and "5 more warnings" in err[-1]


# --- an untared load cell ------------------------------------------------------------------------

@pytest.mark.parametrize("offset", [12.0, -4.0])
def test_a_force_offset_is_warned_of_and_tare_subtracts_it(tmp_path, offset):
    from bondcal.experiment import compute_targets

    c = curvegen.tester_curve(np.random.default_rng(3), noise_N=0.2, clip_at_zero=False)
    p = _write(tmp_path / "t.csv", "Displacement (mm),Force (N)", c.displacement_m * 1e3, c.force_N + offset)
    curves = read_curves(p)
    plain = compute_targets(curves)
    assert plain.load_N == pytest.approx(c.crushing_load_N + offset, abs=1e-5)  # the offset is in the load
    (w,) = plain.warnings
    assert "t.csv" in w and "--tare" in w
    assert float(re.search(r"force reads (-?[\d.]+) N", w).group(1)) == pytest.approx(offset, abs=0.1)
    tared = compute_targets(curves, tare=True)
    assert len(tared.warnings) == 1 and "subtracted" in tared.warnings[0]
    # unclipped noise: the baseline's median is the offset within a few tenths of the noise
    assert tared.load_N == pytest.approx(c.crushing_load_N, abs=0.1)
    assert tared.displacement_m == pytest.approx(c.crushing_displacement_m, abs=10e-6)
    assert tared.per_curve["offset_N"][0] == pytest.approx(offset, abs=0.1)


def test_no_offset_warning_on_tared_or_preloaded_records(tmp_path):
    from bondcal.experiment import compute_targets

    rng = np.random.default_rng(5)
    tared = curvegen.tester_curve(rng)                                   # noise clipped at zero
    preload = curvegen.tester_curve(rng, approach_m=0.0, preload_N=0.5)  # starts loaded, rising
    for k, c in enumerate((tared, preload)):
        _write(tmp_path / f"c{k}.csv", "Displacement (mm),Force (N)", c.displacement_m * 1e3, c.force_N)
    assert compute_targets(read_curves(tmp_path)).warnings == []


def test_tare_flag_reaches_the_cli(tmp_path, capsys):
    import json

    from bondcal.cli import main

    c = curvegen.tester_curve(np.random.default_rng(3), noise_N=0.2, clip_at_zero=False)
    p = _write(tmp_path / "t.csv", "Displacement (mm),Force (N)", c.displacement_m * 1e3, c.force_N + 12.0)
    assert main(["target", str(p), "--json", "--tare", "--plot", str(tmp_path / "t.png")]) == 0
    out = capsys.readouterr()
    d = json.loads(out.out)
    assert d["settings"]["tare"] is True and d["load_N"] == pytest.approx(c.crushing_load_N, abs=0.1)
    assert "warning" in out.err and "12" in out.err


# --- thousands separators ------------------------------------------------------------------------

def _grouped(v: float, dec: str) -> str:
    """``v`` with two decimals and thousands separators, ``dec`` the decimal mark (1040.6 ->
    '1.040,60' or '1,040.60')."""
    text = f"{v:,.2f}"
    return text if dec == "." else text.translate(str.maketrans(",.", ".,"))


@pytest.mark.parametrize("sep, dec", [(";", ","), ("\t", ","), (";", "."), ("\t", "."), (",", ".")])
def test_thousands_separators_are_read(tmp_path, curve, sep, dec):
    f = curve.force_N * 25.0  # up to ~1.5 kN: every curve crosses 1,000
    x = curve.displacement_m * 1e3
    q = '"' if sep == "," else ""
    rows = ["Displacement (mm)" + sep + "Force (N)"]
    rows += [f"{x_:.5f}".replace(".", dec) + sep + q + _grouped(f_, dec) + q for x_, f_ in zip(x, f)]
    (tmp_path / "g.csv").write_text("\n".join(rows) + "\n")
    (c,) = read_curves(tmp_path / "g.csv")
    assert any(abs(v) >= 1000 for v in f)
    np.testing.assert_allclose(c.force_N, np.round(f, 2), atol=1e-9)
    np.testing.assert_allclose(c.displacement_m, np.round(x, 5) * 1e-3, atol=1e-12)


@pytest.mark.parametrize("sep", [";", "\t"])
def test_a_grouped_column_takes_the_decimal_mark_of_the_file(tmp_path, sep):
    """'1.234' in a file whose other cells have decimal commas is 1234, not 1.234 (and '1,234' in a
    dot-decimal file likewise): read silently as 1.234 before."""
    forces = [0, 1234, 2345, 1000]
    p = tmp_path / "dc.csv"
    dot_groups = ["0", "1.234", "2.345", "1.000"]  # decimal-comma locale: dots separate thousands
    p.write_text("Weg (mm)" + sep + "Kraft (N)\n" + "".join(f"0,{k + 1}{sep}{v}\n" for k, v in enumerate(dot_groups)))
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, forces)
    np.testing.assert_allclose(c.displacement_m, [1e-4, 2e-4, 3e-4, 4e-4])
    p.write_text("Weg (mm)" + sep + "Kraft (N)\n" + "".join(f"0.{k + 1}{sep}{v:,d}\n" for k, v in enumerate(forces)))
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, forces)


def test_an_ambiguous_grouped_column_is_refused_in_one_line(tmp_path):
    from bondcal.core.errors import InputFileError

    p = tmp_path / "amb.csv"
    p.write_text("Weg (mm);Kraft (N)\n1;1,234\n2;2,345\n3;1,500\n")
    with pytest.raises(InputFileError, match=r"row 2, column 2 .*'1,234' is 1.234 if ',' is the decimal mark, "
                                             r"or 1234 if it separates thousands") as info:
        read_curves(p)
    assert "\n" not in str(info.value)
    p.write_text("Weg (mm);Kraft (N)\n1;1.234\n2;2.345,5\n3;0,5\n")  # the column shows its comma: 1234
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, [1234, 2345.5, 0.5])


# --- found by the sweep --------------------------------------------------------------------------

def test_a_file_name_too_long_is_one_line(tmp_path, capsys, monkeypatch):
    """Python 3.11's Path.is_dir raises ENAMETOOLONG: it was an OSError traceback."""
    from bondcal.cli import main

    monkeypatch.chdir(tmp_path)
    name = "M" * 300 + ".csv"
    assert main(["target", name]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "cannot read the tester curve file" in err and "Traceback" not in err


def test_a_long_file_name_in_a_study_is_one_line(tmp_path, capsys):
    from bondcal.cli import main
    from bondcal.study.template import write_study

    cfg = write_study(tmp_path / "s", "quick")
    text = cfg.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("curves = "))
    cfg.write_text(text.replace(line, f'curves = ["{"M" * 300}.csv"]'))
    assert main(["run", str(cfg), "--until", "targets"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "File name too long" in err


def test_a_results_summary_table_says_so(tmp_path):
    from bondcal.core.errors import InputFileError
    from bondcal.experiment import compute_targets

    p = tmp_path / "summary.csv"
    p.write_text("Specimen,Max Force (N),Displacement at Max Force (mm)\n1,58.2,0.45\n2,57.1,0.44\n")
    with pytest.raises(InputFileError, match=r"column 3 \('Displacement at Max Force \(mm\)'\) names both .*results "
                                             r"table"):
        read_curves(p)
    p.write_text("Specimen,Max Force (N),Extension at break (mm)\n1,58.2,0.45\n2,57.1,0.44\n")
    with pytest.raises(InputFileError, match=r"curve '1': no crushing point: .*only 1 samples: a results table"):
        compute_targets(read_curves(p))
