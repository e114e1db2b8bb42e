"""Tester-export readers: every layout reads back to the curve it was written from (SI units)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import BondcalError, ConfigError, InputFileError
from bondcal.experiment import read_curves
from bondcal.experiment.readers import FORCE_UNITS, LENGTH_UNITS, split_name_unit

FIXTURES = Path(__file__).parent / "fixtures" / "testers"


def _load_generator():
    spec = importlib.util.spec_from_file_location("make_fixtures", FIXTURES / "make_fixtures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GEN = _load_generator()
BASE = GEN.base_curves()

# file, layout it must be recognised as, base curves it holds, force resolution written (N)
CASES = [
    ("bluehill2_specimen_1.csv", "bluehill2", [0], 1e-5),
    ("bluehill_universal.csv", "bluehill-universal", [0], 1e-4),
    ("testxpert_de.txt", "testxpert", [0], 1e-5),
    ("testxpert_en.txt", "testxpert", [0], 1e-5),
    ("trapezium.csv", "trapezium", [0, 1, 2], 1e-4),
    ("mts_testsuite.csv", "mts", [0], 1e-4),
    ("mts_testsuite.txt", "mts", [0], 1e-4),
    ("plain.csv", "plain", [0], 1e-4),
    ("specimen_column.xlsx", None, [0, 1, 2], 1e-5),
]


@pytest.mark.parametrize("name, layout, which, resolution", CASES)
def test_each_layout_reads_back_the_written_curve(name, layout, which, resolution):
    curves = read_curves(FIXTURES / name)
    assert len(curves) == len(which)
    for curve, k in zip(curves, which):
        base = BASE[k]
        assert curve.source == str(FIXTURES / name)
        if layout is not None:
            assert curve.metadata["layout"] == layout
        # written to 1e-5 mm or better; compression positive whatever the file's sign
        np.testing.assert_allclose(curve.displacement_m, base.displacement_m, rtol=0, atol=1e-8)
        np.testing.assert_allclose(curve.force_N, base.force_N, rtol=0, atol=resolution / 2 + 1e-12)


def test_names_come_from_the_header_and_are_unique():
    curves = read_curves(sorted(FIXTURES.glob("*.*[!y]")))
    names = [c.name for c in curves]
    assert len(set(names)) == len(names)
    assert "Granulat 3" in names and "試料2" in names and "Specimen 4" in names


def test_clashing_names_are_qualified_by_file(tmp_path):
    src = (FIXTURES / "bluehill2_specimen_1.csv").read_text()
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / f"{d}.csv").write_text(src)
    (tmp_path / "b" / "a.csv").write_text(src)
    names = [c.name for c in read_curves([tmp_path / "a", tmp_path / "b"])]
    assert names == ["a:Specimen 1", "a:Specimen 1#2", "b:Specimen 1"]


def test_german_channels_prefer_standard_travel_and_skip_strain_in_percent():
    (c,) = read_curves(FIXTURES / "testxpert_de.txt")
    assert c.metadata["columns"]["displacement"] == "Standardweg"
    assert c.metadata["columns"]["force"] == "Standardkraft"
    np.testing.assert_allclose(c.time_s, BASE[0].time_s, atol=1e-3)


@pytest.mark.parametrize("names, chosen", [
    (["Crosshead travel", "Axial Displacement", "Axial Force"], "Axial Displacement"),
    (["Traversenweg", "Standardweg", "Standardkraft"], "Standardweg"),
    (["Strain", "Position", "Load"], "Position"),
])
def test_the_most_specific_travel_channel_wins(tmp_path, names, chosen):
    p = tmp_path / "c.csv"
    p.write_text(",".join(f"{n} (mm)" if i < 2 else f"{n} (N)" for i, n in enumerate(names))
                 + "\n0,0,0\n0.1,0.1,3\n0.2,0.2,0\n")
    (c,) = read_curves(p)
    assert c.metadata["columns"]["displacement"] == chosen


def test_negative_compression_is_turned_positive():
    (c,) = read_curves(FIXTURES / "mts_testsuite.csv")
    assert set(c.metadata["sign_flipped"]) == {"force", "displacement"}
    assert c.force_N.max() > 40 and c.displacement_m.max() > 0


def test_explicit_columns_and_units_override_the_header():
    (c,) = read_curves(FIXTURES / "mts_testsuite.csv", displacement_column="Crosshead",
                       force_column="3", force_unit="N")
    # Crosshead falls from 40 mm: flipped, it is the travel plus a constant offset
    np.testing.assert_allclose(c.displacement_m - c.displacement_m[0], BASE[0].displacement_m, atol=1e-8)
    np.testing.assert_allclose(c.force_N, BASE[0].force_N * 1e-3, atol=1e-7)


def test_forced_layout_and_encoding():
    curves = read_curves(FIXTURES / "trapezium.csv", layout="trapezium", encoding="shift_jis")
    assert [c.metadata["layout"] for c in curves] == ["trapezium"] * 3


def test_folder_is_read_in_natural_order(tmp_path):
    for k in (10, 2, 1):
        (tmp_path / f"run_{k}.csv").write_text("Extension (mm),Load (N)\n0,0\n0.1,1\n0.2,0.1\n")
    assert [c.name for c in read_curves(tmp_path)] == ["run_1", "run_2", "run_10"]


def test_decimal_comma_semicolon_and_specimen_column(tmp_path):
    p = tmp_path / "de.csv"
    p.write_text("Probe;Weg [mm];Kraft [kN]\nA;0,0;0,0\nA;0,1;0,002\nB;0,0;0,0\nB;0,2;0,004\n",
                 encoding="cp1252")
    a, b = read_curves(p)
    assert (a.name, b.name) == ("A", "B")
    np.testing.assert_allclose(b.displacement_m, [0.0, 0.2e-3])
    np.testing.assert_allclose(b.force_N, [0.0, 4.0])


def _workbook(path, sheets):
    import pandas as pd

    with pd.ExcelWriter(path) as wr:
        for name, frame in sheets.items():
            pd.DataFrame(frame).to_excel(wr, sheet_name=name, index=False)
    return path


def test_a_workbook_gives_a_curve_per_sheet_and_skips_settings_and_results(tmp_path):
    rng = np.random.default_rng(3)
    curves = {f"Specimen {k}": (np.sort(rng.uniform(0, 0.6, 40)), rng.uniform(0, 60, 40)) for k in (1, 2, 3)}
    sheets = {"Settings": {"Key": ["Operator", "Speed"], "Value": ["Jane", "0.05 mm/s"]},
              "Empty": {}}
    sheets |= {name: {"Extension (mm)": x, "Load (kN)": f / 1e3} for name, (x, f) in curves.items()}
    sheets["Results"] = {"Specimen": list(curves), "Extension at max (mm)": [0.4, 0.5, 0.45],
                         "Maximum load (N)": [50.0, 60.0, 55.0]}
    got = read_curves(_workbook(tmp_path / "run.xlsx", sheets))
    assert [c.name for c in got] == list(curves)  # every specimen, not only the first sheet's
    for c in got:
        x, f = curves[c.name]
        assert c.metadata["sheet"] == c.name
        np.testing.assert_allclose(c.displacement_m, x * 1e-3)
        np.testing.assert_allclose(c.force_N, f)


def test_a_bad_cell_in_a_later_sheet_names_the_sheet(tmp_path):
    good = {"Extension (mm)": [0.0, 0.1, 0.2], "Load (N)": [0.0, 5.0, 1.0]}
    bad = {"Extension (mm)": [0.0, 0.1, 0.2], "Load (N)": [0.0, "abc", 1.0]}
    p = _workbook(tmp_path / "two.xlsx", {"S1": good, "S2": bad})
    with pytest.raises(InputFileError, match=r"two\.xlsx, sheet 'S2', row 3, column 2 .*'abc' is not a number"):
        read_curves(p)
    with pytest.raises(InputFileError, match=r"the workbook is empty"):
        read_curves(_workbook(tmp_path / "none.xlsx", {"A": {}, "B": {}}))
    (c,) = read_curves(_workbook(tmp_path / "later.xlsx", {"Info": {}, "Data": good}))
    assert c.name == "later" and c.metadata["sheet"] == "Data"  # one curve sheet: the file's name


def test_a_workbook_is_read_without_padding_it_to_its_declared_size(tmp_path, monkeypatch):
    import openpyxl

    book = openpyxl.Workbook()
    ws = book.active
    ws.append(["Extension (mm)", "Load (N)"])
    for k in range(40):
        ws.append([k * 0.01, float(k)])
    ws["XFD60"] = "x"  # one far cell: padded, the sheet would be 60 x 16384 cells
    book.save(tmp_path / "far.xlsx")
    (c,) = read_curves(tmp_path / "far.xlsx")
    np.testing.assert_allclose(c.displacement_m, np.arange(40) * 1e-5)
    np.testing.assert_allclose(c.force_N, np.arange(40.0))
    # the cells a workbook may hold are bounded as a text file's bytes are (here 10,000 cells)
    monkeypatch.setenv("BONDCAL_MAX_DATA_BYTES", "20000")
    with pytest.raises(InputFileError, match=r"far\.xlsx, sheet 'Sheet', row 60: more than 10000 cells"
                                             r".*BONDCAL_MAX_DATA_BYTES"):
        read_curves(tmp_path / "far.xlsx")


def _with_part(src, dst, name, data, content_type=None):
    """The workbook ``src`` written to ``dst`` with the part ``name`` added (``content_type``: its
    [Content_Types].xml override, so that openpyxl reads it)."""
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            part = zin.read(info.filename)
            if info.filename == "[Content_Types].xml" and content_type:
                part = part.replace(b"</Types>", f'<Override PartName="/{name}" ContentType="{content_type}"/>'
                                    f"</Types>".encode())
            zout.writestr(info.filename, part)
        zout.writestr(name, data)
    return dst


def test_a_workbook_that_unpacks_beyond_the_limit_is_refused_before_it_is_parsed(tmp_path, monkeypatch):
    """A 1.5 MB workbook whose shared strings unpack to 1.5 GB took 3 GB of memory and 16 s in
    openpyxl (which parses them whole) before failing; 15 MB of them would take 30 GB. The sizes
    the zip declares are checked first (here against a limit of 100 kB)."""
    import openpyxl

    book = openpyxl.Workbook()
    ws = book.active
    ws.append(["Extension (mm)", "Load (N)"])
    for k in range(40):
        ws.append([k * 0.01, float(k)])
    book.save(tmp_path / "ok.xlsx")
    monkeypatch.setenv("BONDCAL_MAX_DATA_BYTES", "100000")
    assert len(read_curves(tmp_path / "ok.xlsx")) == 1
    sst = (b'<sst xmlns="http://schemas.openxmlformats.org/spreadsheetml/2006/main" count="1" uniqueCount="1">'
           b"<si><t>" + b"a" * 200_000 + b"</t></si></sst>")
    kind = "application/vnd.openxmlformats-officedocument.spreadsheetml.sharedStrings+xml"
    bomb = _with_part(tmp_path / "ok.xlsx", tmp_path / "bomb.xlsx", "xl/sharedStrings.xml", sst, kind)
    assert bomb.stat().st_size < 20_000  # the file is small; its part is not
    with pytest.raises(InputFileError, match=r"bomb\.xlsx: its part xl/sharedStrings\.xml unpacks to 200\d+ "
                                             r"bytes, more than 100000;.*BONDCAL_MAX_DATA_BYTES"):
        read_curves(bomb)
    sheets = _with_part(tmp_path / "ok.xlsx", tmp_path / "sheets.xlsx", "xl/worksheets/extra.xml", b" " * 900_000)
    with pytest.raises(InputFileError, match=r"sheets\.xlsx: it unpacks to 9\d+ bytes, more than 800000 \(8 x"):
        read_curves(sheets)


def test_one_very_wide_row_costs_its_cells_not_rows_times_its_width(tmp_path):
    """A 1 MB file: 3000 rows, the first with 200,000 empty cells after its two numbers. Padded
    to a rectangle (pandas' C reader) that is 6e8 cells, gigabytes; read, it is a few MB."""
    import subprocess
    import sys

    x = np.arange(3000) * 1e-3
    f = np.where(x < 0.5, 100 * x, 1.0)
    rows = [f"{a:.4f},{b:.4f}" for a, b in zip(x, f)]
    rows[0] += "," * 200_000
    p = tmp_path / "wide.csv"
    p.write_text("Extension (mm),Load (N)\n" + "\n".join(rows) + "\n")
    code = ("import resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))\n"
            "from bondcal.experiment import read_curves\n"
            "(c,) = read_curves(sys.argv[1])\n"
            "print(len(c), c.force_N.max(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n")
    out = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    n, peak, rss_kb = out.stdout.split()
    assert int(n) == 3000 and float(peak) == pytest.approx(f.max())
    assert int(rss_kb) < 700_000  # the imports take about 150 MB; padding filled the 2 GiB (1.86 GB)


def test_utf16_export_with_bom(tmp_path):
    p = tmp_path / "u16.txt"
    p.write_text("Probenbezeichnung:\tGranulat 9\nStandardweg\tStandardkraft\nmm\tN\n0,0\t0,0\n0,1\t5,5\n0,2\t0,1\n",
                 encoding="utf-16")
    (c,) = read_curves(p)
    assert c.name == "Granulat 9" and c.metadata["encoding"] == "utf-16"
    np.testing.assert_allclose(c.force_N, [0.0, 5.5, 0.1])


def test_whitespace_columns_with_spaced_names(tmp_path):
    p = tmp_path / "mts.dat"
    p.write_text("Specimen Name:   S9\n\nRunning Time    Axial Displacement    Axial Force\n"
                 "sec    mm    tf\n0.0  0.00  0.0\n1.0  0.05  2.5\n2.0  0.10  0.3\n")
    with pytest.raises(InputFileError, match="unknown force unit 'tf' in column 3 \\('Axial Force'\\)"):
        read_curves(p)
    (c,) = read_curves(p, force_unit="kN")
    assert c.name == "S9"
    np.testing.assert_allclose(c.force_N, [0.0, 2500.0, 300.0])
    np.testing.assert_allclose(c.displacement_m, [0.0, 0.05e-3, 0.1e-3])


def test_specimen_column_by_flag(tmp_path):
    p = tmp_path / "runs.csv"
    p.write_text("Run,Travel (mm),Force (N)\nr1,0,0\nr1,0.1,3\nr2,0,0\nr2,0.1,4\nr2,0.2,5\n")
    assert len(read_curves(p)) == 1  # 'Run' is not a specimen name: one curve
    a, b = read_curves(p, specimen_column="run")
    assert (a.name, len(a), b.name, len(b)) == ("r1", 2, "r2", 3)
    assert b.metadata["rows"] == [4, 6]


def test_headerless_two_columns_need_units(tmp_path):
    p = tmp_path / "raw.txt"
    p.write_text("0.0 0.0\n0.5 1.5\n1.0 0.2\n")
    with pytest.raises(InputFileError, match="no unit for the displacement"):
        read_curves(p)
    (c,) = read_curves(p, displacement_unit="mm", force_unit="lbf")
    np.testing.assert_allclose(c.force_N, np.array([0, 1.5, 0.2]) * 4.4482216152605)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 70), sep=st.sampled_from([",", ";", "\t"]), comma=st.booleans(),
       above=st.lists(st.sampled_from(["Compression test", "Operator: Jane", "Probe 7", ""]), max_size=3))
def test_a_short_file_with_a_title_finds_its_delimiter(tmp_path_factory, n, sep, comma, above):
    """A slow test logged at 1 Hz has a dozen rows: its title and metadata lines, which lack the
    delimiter, are then among the lines the delimiter is judged on."""
    if comma and sep == ",":
        sep = ";"
    x = np.round(np.linspace(0, 0.6, n), 4)
    f = np.round(100 * x, 3)

    def num(v):
        return repr(float(v)).replace(".", ",") if comma else repr(float(v))

    text = "\n".join([*above, f"Extension (mm){sep}Load (N)", *(f"{num(a)}{sep}{num(b)}" for a, b in zip(x, f))])
    p = tmp_path_factory.mktemp("short") / "short.csv"
    p.write_text(text + "\n")
    (c,) = read_curves(p)
    assert c.metadata["delimiter"] == sep
    np.testing.assert_allclose(c.displacement_m, x * 1e-3)
    np.testing.assert_allclose(c.force_N, f)


@pytest.mark.parametrize("text, pattern", [
    ("Extension (mm),Load (N)\n" + "".join(f"1.5,{k}\n" for k in range(20)),
     r"plain\.csv: the displacement column 1 \('Extension \(mm\)'\) reads 1.5 mm on all 20 rows"),
    ("Standardkraft\tDehnung\nN\tmm\n" + "".join(f"{k},5\t0,000\n" for k in range(9)),
     r"column 2 \('Dehnung \(mm\)'\) reads 0 mm on all 9 rows: it did not record the travel"),
    ("Specimen,Position (mm),Force (N)\n" + "".join(f"A,{k * 0.1},{k}\n" for k in range(5))
     + "".join(f"B,3,{k}\n" for k in range(5)), r"reads 3 mm on all 5 rows for specimen 'B'"),
])
def test_a_travel_channel_that_never_moves_is_refused(tmp_path, text, pattern):
    """A displacement that is the same on every row (a channel not connected, the wrong column)
    gave 0 mm of crushing displacement."""
    with pytest.raises(InputFileError, match=pattern):
        read_curves(_write(tmp_path, text, "plain.csv"))


@pytest.mark.parametrize("cell, name, unit", [("Load (kN)", "Load", "kN"), ("Kraft [N]", "Kraft", "N"),
                                              ("force_N", "force", "N"), ("Extension", "Extension", None)])
def test_split_name_unit(cell, name, unit):
    assert split_name_unit(cell) == (name, unit)


@settings(max_examples=25, deadline=None)
@given(dunit=st.sampled_from(["m", "mm", "um", "in"]), funit=st.sampled_from(["N", "kN", "mN", "lbf"]),
       sep=st.sampled_from([",", ";", "\t"]), negative=st.booleans(), units_row=st.booleans(),
       comma=st.booleans())
def test_any_units_sign_and_delimiter_round_trip(tmp_path_factory, dunit, funit, sep, negative,
                                                 units_row, comma):
    if comma and sep == ",":
        comma = False
    base = BASE[1]
    sign = -1.0 if negative else 1.0
    x = sign * base.displacement_m / LENGTH_UNITS[dunit.lower()]
    f = sign * base.force_N / FORCE_UNITS[funit.lower()]
    head = ([f"Travel{sep}Force", f"{dunit}{sep}{funit}"] if units_row
            else [f"Travel ({dunit}){sep}Force ({funit})"])
    body = [f"{float(a)!r}{sep}{float(b)!r}" for a, b in zip(x, f)]
    if comma:
        body = [r.replace(".", ",") for r in body]
    p = tmp_path_factory.mktemp("rt") / "c.csv"
    p.write_text("\n".join(["Operator: test", ""] + head + body) + "\n")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.displacement_m, base.displacement_m, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(c.force_N, base.force_N, rtol=1e-12, atol=1e-15)


# newtons per unit by definition: g_n = 9.80665 m/s2, 1 lb = 0.45359237 kg, 1 ozf = lbf / 16
_LBF = 0.45359237 * 9.80665


@pytest.mark.parametrize("unit, newtons", [("gf", 9.80665e-3), ("g", 9.80665e-3), ("kg", 9.80665),
                                           ("lb", _LBF), ("lbs", _LBF), ("ozf", _LBF / 16), ("kip", 1000 * _LBF)])
def test_force_in_gram_pound_ounce_force_and_kip(tmp_path, unit, newtons):
    """A texture analyser's ``Force (g)`` / ``Distance (mm)``; US exports in lb, ozf, kip."""
    f = np.array([0.0, 1.0, 20.0, 58.0, 3.0])
    text = f"Force ({unit})\tDistance (mm)\tTime (sec)\n" + "".join(
        f"{float(v / newtons)!r}\t{k * 0.1}\t{k}\n" for k, v in enumerate(f))
    (c,) = read_curves(_write(tmp_path, text, "ta.txt"))
    np.testing.assert_allclose(c.force_N, f, rtol=1e-12)
    np.testing.assert_allclose(c.displacement_m, np.arange(5) * 1e-4)


def test_a_force_in_mn_capitals_is_ambiguous(tmp_path):
    """Units are read case-blind (LOAD (KN), DISP (MM)), so MN would be millinewtons: 1e9 off if
    the file meant meganewtons."""
    p = _write(tmp_path, "Extension (mm),Load (MN)\n0,0\n0.1,5\n0.2,1\n")
    with pytest.raises(InputFileError, match=r"force unit 'MN' of column 2 \('Load'\) is a meganewton, "
                                             r"or a millinewton in capitals.*--force-unit"):
        read_curves(p)
    (c,) = read_curves(p, force_unit="mN")
    np.testing.assert_allclose(c.force_N, [0, 5e-3, 1e-3])
    with pytest.raises(InputFileError, match=r"force unit 'MN' given with --force-unit is a meganewton"):
        read_curves(p, force_unit="MN")


# ---- bad input: one line, naming the file, row or column and the value


def _write(tmp_path, text, name="bad.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, pattern", [
    ("Extension (mm),Load (N)\n0,0\n0.1,abc\n0.2,0\n", r"bad\.csv, row 3, column 2 \('Load \(N\)'.*'abc' is not a number"),
    ("Extension (mm),Load (N)\n0,0\n0.1,\n0.2,0\n", r"row 3, column 2 .*an empty cell"),
    ("Extension (mm),Load (N)\n0,0\n0.1,nan\n0.2,0\n", r"row 3, column 2 .*'nan' is not a number"),
    # a number beyond the float range, written or after the unit conversion, is not infinity
    ("Extension (mm),Load (N)\n0,0\n0.1,1e400\n0.2,0\n", r"row 3, column 2 .*'1e400' is beyond the range"),
    ("Weg (mm);Kraft (N)\n0;0\n0,1;-2,5E+309\n0,2;0\n", r"row 3, column 2 .*'-2,5E\+309' is beyond the range"),
    ("Extension (mm),Load (kN)\n0,0\n0.1,1e306\n0.2,0\n", r"row 3, column 2 \('Load \(kN\)'.*1e\+306 kN is beyond"),
    # a cell longer than the csv module's field limit, in the header or in the data
    ("Extension (mm),Load (N)\n0,0\n0.1," + "1" * 200_000 + "\n", r"bad\.csv, row 3: field larger than field limit"),
    ("x" * 200_000 + ",x\nExtension (mm),Load (N)\n0,0\n0.1,1\n0.2,0\n", r"bad\.csv, row 1: field larger than field limit"),
    ("Extension (mm),Load (N)\n" + "0.1,1\n" * 600 + "0.2,\"" + "1" * 200_000 + "\"\n",
     r"bad\.csv, row 602: field larger than field limit"),
    ("Extension (mm),Time (s)\n0,0\n0.1,1\n", r"row 1: no force column found .*--force-column"),
    ("Time (s),Load (N)\n0,0\n0.1,1\n", r"row 1: no displacement column found"),
    ("Extension (mm),Load (N),Force (N)\n0,0,0\n0.1,1,1\n", r"columns 2 \('Load \(N\)'\) and 3 \('Force \(N\)'\) all look like the force"),
    ("Extension (furlong),Load (N)\n0,0\n0.1,1\n", r"unknown displacement unit 'furlong' in column 1"),
    ("Extension (mm),Load (dN)\n0,0\n0.1,1\n", r"unknown force unit 'dN'.*known: N, daN.*--force-unit"),
    ("Extension,Load\n0,0\n0.1,1\n", r"no unit for the displacement column 1"),
    ("Operator,Jane\n", r"no numeric data rows"),
    ("", r"the file is empty"),
])
def test_bad_files_give_one_line_errors(tmp_path, text, pattern):
    p = _write(tmp_path, text)
    with pytest.raises(InputFileError, match=pattern) as info:
        read_curves(p)
    assert "\n" not in str(info.value)


def test_long_file_reports_the_file_row_of_a_bad_cell(tmp_path):
    rows = ["Test: long", "", "Time\tExtension\tLoad", "s\tmm\tN"]
    rows += [f"{k * 0.02:.2f}\t{k * 0.001:.4f}\t{k * 0.1:.3f}" for k in range(3000)]
    rows[2500] = rows[2500].rsplit("\t", 1)[0] + "\t12.5x"
    p = _write(tmp_path, "\n".join(rows) + "\n", "long.txt")
    with pytest.raises(InputFileError, match=r"long.txt, row 2501, column 3 \('Load \(N\)'.*'12.5x'"):
        read_curves(p)
    rows[2500] = rows[2501]
    (c,) = read_curves(_write(tmp_path, "\n".join(rows) + "\n", "long.txt"))
    assert len(c) == 3000 and c.metadata["rows"] == [5, 3004]


def test_a_title_naming_both_quantities_is_not_the_header(tmp_path):
    p = _write(tmp_path, '"Title:","Load-displacement curve"\n"Extension","Load"\n"(mm)","(N)"\n0,0\n0.1,2\n0.2,0\n')
    (c,) = read_curves(p)
    assert c.metadata["header"] == {"Title": "Load-displacement curve"}
    np.testing.assert_allclose(c.force_N, [0, 2, 0])


def test_column_number_out_of_range(tmp_path):
    p = _write(tmp_path, "0 0\n1 2\n2 0\n")
    with pytest.raises(InputFileError, match="--force-column 5 is not a column of the file, which has 2"):
        read_curves(p, force_column=5, displacement_unit="mm", force_unit="N")


def test_named_column_missing_suggests_the_nearest(tmp_path):
    p = _write(tmp_path, "Extension (mm),Load (N)\n0,0\n0.1,1\n")
    with pytest.raises(InputFileError, match="no column named 'Lode'.*Did you mean 'Load'"):
        read_curves(p, force_column="Lode")


def test_missing_file_and_unknown_layout(tmp_path):
    with pytest.raises(InputFileError, match="nothere.csv: file does not exist"):
        read_curves(tmp_path / "nothere.csv")
    with pytest.raises(ConfigError, match="Unknown layout 'bluehil2'.*Did you mean 'bluehill2'"):
        read_curves(FIXTURES / "plain.csv", layout="bluehil2")
    assert issubclass(InputFileError, BondcalError)


@pytest.mark.parametrize("encoding", ["punycode", "utf-32", "ascii"])
def test_an_encoding_that_cannot_decode_the_file_is_one_line(tmp_path, encoding):
    """Codecs fail in their own ways (punycode raises a bare UnicodeError): always one line."""
    p = _write(tmp_path, "Weg (µm),Kraft (N)\n0,0\n1,5\n2,1\n")
    with pytest.raises(InputFileError, match=rf"bad\.csv: cannot be decoded as {encoding}.*--encoding") as info:
        read_curves(p, encoding=encoding)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("options, pattern", [
    ({"displacement_column": "5"}, r"row 1: --displacement-column 5 is no column of the names row \(columns: 1 'Extension"),
    ({"specimen_column": "3"}, r"row 1: --specimen-column 3 is no column of the names row"),
    ({"displacement_column": "2", "force_column": "2", "displacement_unit": "mm"},
     r"column 2 is taken for both the displacement and the force"),
])
def test_column_numbers_out_of_range_or_taken_twice(tmp_path, options, pattern):
    """A column number beyond the names row is not a 'column named 5'; the force read as its own
    travel gave a misleading 'travel jumps back' or unit error."""
    p = _write(tmp_path, "Extension (mm),Load (N)\n0,0\n0.1,5\n0.2,9\n0.3,1\n")
    with pytest.raises(InputFileError, match=pattern):
        read_curves(p, **options)
    headerless = _write(tmp_path, "0,0\n0.1,5\n0.2,9\n0.3,1\n", "raw.csv")
    with pytest.raises(InputFileError, match=r"raw\.csv: column 1 is taken for both"):
        read_curves(headerless, displacement_column=1, force_column=1, displacement_unit="mm", force_unit="N")


def test_a_missing_column_lists_at_most_20_columns(tmp_path):
    names = ",".join(f"Channel {k} (V)" for k in range(500))
    p = _write(tmp_path, f"{names}\n" + ",".join(["1"] * 500) + "\n")
    with pytest.raises(InputFileError, match=r"no displacement column found \(columns: 1 'Channel 0 \(V\)'.*"
                                             r"20 'Channel 19 \(V\)', \.\.\. \(500 in all\)\)") as info:
        read_curves(p)
    assert len(str(info.value)) < 800


@settings(max_examples=20, deadline=None)
@given(n=st.integers(2, 4), sep=st.sampled_from([",", ";", "\t"]), negative=st.booleans(),
       labelled=st.booleans(), seed=st.integers(0, 2**16))
def test_specimens_stacked_in_blocks_are_one_curve_each(tmp_path_factory, n, sep, negative, labelled, seed):
    """MTS / testXpert write several specimens one below the other, each under its own metadata
    and a copy of the names and units rows (it was 'row 125 ... 'Specimen: B' is not a number')."""
    rng = np.random.default_rng(seed)
    sign = -1.0 if negative else 1.0
    blocks, truth = [], []
    for k in range(n):
        m = int(rng.integers(20, 60))
        x = np.round(np.sort(rng.uniform(0, 0.6, m)), 5)
        f = np.round(rng.uniform(0, 60, m), 4)
        truth.append((x, f))
        meta = [f"Specimen:{sep}S{k + 1}" if labelled else "Test run", "", f"Time{sep}Extension{sep}Load", f"s{sep}mm{sep}kN"]
        blocks.append("\n".join(meta + [f"{j * 0.1:.1f}{sep}{float(sign * a)!r}{sep}{float(sign * b / 1e3)!r}" for j, (a, b) in enumerate(zip(x, f))]))
    p = tmp_path_factory.mktemp("stacked") / "runs.csv"
    p.write_text("\n\n".join(blocks) + "\n")
    curves = read_curves(p)
    assert [c.name for c in curves] == ([f"S{k + 1}" for k in range(n)] if labelled else [f"runs {k + 1}" for k in range(n)])
    for c, (x, f) in zip(curves, truth):
        np.testing.assert_allclose(c.displacement_m, x * 1e-3, rtol=1e-12)
        np.testing.assert_allclose(c.force_N, f, rtol=1e-12)


def test_a_header_repeated_per_page_continues_the_curve(tmp_path):
    x = np.arange(200) * 1e-3
    f = np.where(x < 0.15, 300 * x, 2.0)
    rows = [f"{float(a)!r},{float(b)!r}" for a, b in zip(x, f)]
    text = "Extension (mm),Load (N)\n" + "\n".join(rows[:80]) + "\nPage 2\nExtension (mm),Load (N)\n" + "\n".join(rows[80:])
    (c,) = read_curves(_write(tmp_path, text + "\n", "paged.csv"))
    np.testing.assert_allclose(c.displacement_m, x * 1e-3)
    np.testing.assert_allclose(c.force_N, f)


def test_a_header_row_of_a_million_names_is_refused_quickly(tmp_path):
    """Each name is matched against the keyword lists: 300,000 of them took 15 s (a 64 MiB file
    of them half an hour)."""
    import time

    body = "".join(f"{k * 0.01},{k}\n" for k in range(50))
    p = _write(tmp_path, "Extension (mm),Load (N)" + ",x" * 300_000 + "\n" + body, "wide.csv")
    t0 = time.process_time()
    with pytest.raises(InputFileError, match=r"wide\.csv, row 1: 300002 cells of text, more than the 10000"):
        read_curves(p)
    assert time.process_time() - t0 < 5
    import openpyxl

    book = openpyxl.Workbook()
    book.active.title = "Data"
    book.active.append(["Operator", *["x"] * 10_001])
    book.create_sheet("Other").append(["Extension (mm)", "Load (N)"])
    book.save(tmp_path / "wide.xlsx")
    with pytest.raises(InputFileError, match=r"wide\.xlsx, sheet 'Data', row 1: 10002 cells of text"):
        read_curves(tmp_path / "wide.xlsx")


def test_two_channels_of_one_specimen_are_not_two_specimens_side_by_side(tmp_path):
    """Extension / Load beside Compressive extension / Compressive load (both sign conventions
    of one test) read as two specimens: n = 2 with a standard deviation of 0."""
    x = np.linspace(0, 0.6, 30)
    f = 100 * x
    rows = [f"{a / 0.05!r},{-a!r},{-b!r},{a!r},{b!r}" for a, b in zip(x.tolist(), f.tolist())]
    p = _write(tmp_path, "Time (s),Extension (mm),Load (N),Compressive extension (mm),Compressive load (N)\n"
               + "\n".join(rows) + "\n", "bh.csv")
    with pytest.raises(InputFileError, match=r"columns 2 \('Extension \(mm\)'\) and 4 \('Compressive extension "
                                             r"\(mm\)'\) all look like the displacement"):
        read_curves(p)
    (c,) = read_curves(p, displacement_column="Compressive extension", force_column="Compressive load")
    np.testing.assert_allclose(c.force_N, f)
    # numbered or identical names side by side are specimens
    rows = [f"{a!r},{b!r},{a!r},{2 * b!r}" for a, b in zip(x.tolist(), f.tolist())]
    a, b = read_curves(_write(tmp_path, "Extension 1 (mm),Load 1 (N),Extension 2 (mm),Load 2 (N)\n"
                              + "\n".join(rows) + "\n", "two.csv"))
    np.testing.assert_allclose(b.force_N, 2 * f)


def test_a_file_given_twice_is_refused(tmp_path):
    """``bondcal target tests/*.csv tests/run_1.csv`` counted run_1 twice: the mean biased
    towards it and the interval narrowed, silently. Copies of a file are other files."""
    for k in (1, 2):
        (tmp_path / f"run_{k}.csv").write_text("Extension (mm),Load (N)\n0,0\n0.1,1\n0.2,0.1\n")
    with pytest.raises(InputFileError, match=r"run_1\.csv: given twice; each repeat must count once"):
        read_curves([tmp_path / "*.csv", tmp_path / "run_1.csv"])
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "link.csv").symlink_to(tmp_path / "run_2.csv")
    with pytest.raises(InputFileError, match=r"link\.csv: given as '.*run_2\.csv' and '.*link\.csv'"):
        read_curves([tmp_path, tmp_path / "sub"])
    (tmp_path / "sub" / "link.csv").unlink()
    (tmp_path / "sub" / "copy.csv").write_text((tmp_path / "run_2.csv").read_text())
    assert len(read_curves([tmp_path, tmp_path / "sub"])) == 3


def test_a_hard_link_to_a_file_given_is_the_same_file(tmp_path):
    """A hard link (``ln run_1.csv copy.csv``, or a backup tool's) has its own real path: a folder
    holding both counted the curve twice, silently (n = 3 from 2 tests)."""
    import os

    for k in (1, 2):
        (tmp_path / f"run_{k}.csv").write_text("Extension (mm),Load (N)\n0,0\n0.1,1\n0.2,0.1\n")
    os.link(tmp_path / "run_1.csv", tmp_path / "also_1.csv")
    with pytest.raises(InputFileError, match=r"run_1\.csv: given as '.*also_1\.csv' and '.*run_1\.csv' "
                                             r"\(hard links to one file\); each repeat must count once"):
        read_curves(tmp_path)
    (tmp_path / "also_1.csv").unlink()
    assert len(read_curves(tmp_path)) == 2


@settings(max_examples=15, deadline=None)
@given(n=st.integers(120, 400), seed=st.integers(0, 2**16))
def test_decimal_commas_only_in_the_middle_of_a_column(tmp_path_factory, n, seed):
    """Whole numbers at both ends (0 mN before contact, a rounded tail) and decimal commas only in
    between: the comma was looked for in the first and last 50 cells (an AssertionError)."""
    rng = np.random.default_rng(seed)
    f = np.round(rng.uniform(1, 60, n), 2)
    f[:60] = 0.0
    f[-60:] = np.round(f[-60:])
    x = np.arange(n, dtype=float)
    text = "Weg (µm);Kraft (mN)\n" + "".join(
        f"{a:.0f};{b:.0f}\n" if b == round(b) else f"{a:.0f};{b:.2f}\n".replace(".", ",") for a, b in zip(x, f))
    p = tmp_path_factory.mktemp("mid") / "mid.csv"
    p.write_text(text, encoding="cp1252")
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, f * 1e-3, rtol=1e-12)
    np.testing.assert_allclose(c.displacement_m, x * 1e-6)


def test_an_old_xls_workbook_says_what_it_is(tmp_path):
    p = tmp_path / "run.xls"
    p.write_bytes(b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1" + bytes(4096))
    with pytest.raises(InputFileError, match=r"run\.xls: an Excel 97-2003 workbook \(\.xls\).*save it as \.xlsx or CSV"):
        read_curves(p)


def test_a_glob_matching_folders_takes_their_curve_files(tmp_path):
    """``bondcal target 'tests/d*'`` as the shell's ``tests/d*``: folders, not 'is a folder'."""
    for d, k in (("d3.35", 2), ("d3.98", 10), ("empty", 0)):
        (tmp_path / d).mkdir()
        for j in range(1, k + 1):
            (tmp_path / d / f"run_{j}.csv").write_text("Extension (mm),Load (N)\n0,0\n0.1,1\n0.2,0.1\n")
    got = read_curves(str(tmp_path / "*"))
    assert [Path(c.source).relative_to(tmp_path).as_posix() for c in got] == (
        ["d3.35/run_1.csv", "d3.35/run_2.csv"] + [f"d3.98/run_{j}.csv" for j in range(1, 11)])
    with pytest.raises(InputFileError, match=r"empty\*: no file matches this pattern"):
        read_curves(str(tmp_path / "empty*"))


@pytest.mark.parametrize("travel, unit, read", [("Stauchung", "µm", True), ("Stauchung", "%", False),
                                                ("Compression", "mm", True), ("Compression", "mm/mm", False),
                                                ("Distance", "mm", True), ("Verschiebung", "mm", True)])
def test_compression_and_distance_channels_are_the_travel_in_a_length_unit(tmp_path, travel, unit, read):
    """German 'Stauchung' and 'Compression' are a travel in µm or mm and a strain in %."""
    p = _write(tmp_path, f"Zeit (s);{travel} ({unit});Druckkraft (N)\n0;0;0\n1;10;5\n2;20;1\n", "de.csv")
    if read:
        (c,) = read_curves(p)
        assert c.metadata["columns"]["displacement"] == travel
        np.testing.assert_allclose(c.displacement_m, np.array([0, 10, 20]) * LENGTH_UNITS[unit])
    else:
        with pytest.raises(InputFileError, match="no displacement column found"):
            read_curves(p)


def test_a_return_stroke_beyond_the_start_keeps_the_travel_positive(tmp_path):
    """MTS crosshead: down from 25 mm in compression, back up to 30 mm after the test."""
    x = np.r_[np.linspace(0, 0.6, 61), np.linspace(0.6, -5, 50)]
    f = np.r_[100 * np.linspace(0, 0.6, 61), np.zeros(50)]
    text = "Crosshead (mm),Axial Force (kN)\n" + "".join(f"{25 - a!r},{-b / 1e3!r}\n" for a, b in zip(x.tolist(), f.tolist()))
    (c,) = read_curves(_write(tmp_path, text, "mts.csv"))
    assert c.metadata["sign_flipped"] == ["force", "displacement"]
    np.testing.assert_allclose(c.displacement_m - c.displacement_m[0], x * 1e-3, atol=1e-12)
    np.testing.assert_allclose(c.force_N, f, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(3, 80), time=st.booleans(), seed=st.integers(0, 2**16))
def test_decimal_commas_in_a_comma_separated_file_are_refused(tmp_path_factory, n, time, seed):
    """``12,5,3,25`` under ``Weg (µm),Kraft (N)``: every number split in two at its decimal comma,
    and the halves read as the columns (12 µm, 5 N), silently or with a misleading error."""
    rng = np.random.default_rng(seed)
    x = np.sort(rng.uniform(1, 600, n))
    f = rng.uniform(1, 60, n)
    head = ("Zeit (s)," if time else "") + "Weg (µm),Kraft (N)"
    lines = [("," .join(([f"{k * 0.1:.1f}"] if time else []) + [f"{a:.2f}", f"{b:.3f}"])).replace(".", ",")
             for k, (a, b) in enumerate(zip(x, f))]
    p = tmp_path_factory.mktemp("dc") / "de.csv"
    p.write_text(head + "\n" + "\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match=r"de\.csv, row 2: values beyond the [23] columns the names row 1 "
                                             r"names: decimal commas in a comma-separated file"):
        read_curves(p)
    quoted = [",".join(([f'"{k * 0.1:.1f}"'.replace(".", ",")] if time else [])
                       + [f'"{a:.2f}"'.replace(".", ","), f'"{b:.3f}"'.replace(".", ",")])
              for k, (a, b) in enumerate(zip(x, f))]
    p.write_text(head + "\n" + "\n".join(quoted) + "\n")  # quoted, each is one number
    (c,) = read_curves(p)
    np.testing.assert_allclose(c.force_N, np.round(f, 3), rtol=1e-12)


def test_no_numbers_says_how_the_fields_were_split(tmp_path):
    """``--layout testxpert`` (tab-separated) on a comma CSV: the split is what went wrong."""
    p = _write(tmp_path, "Extension (mm),Load (N)\n0,0\n0.1,5\n0.2,1\n")
    with pytest.raises(InputFileError, match=r"no numeric data rows found \(fields split at tabs; --delimiter"):
        read_curves(p, layout="testxpert")
    with pytest.raises(InputFileError, match=r"no numeric data rows found \(fields split at '\|'"):
        read_curves(p, delimiter="|")


@pytest.mark.parametrize("encoding", ["utf-16-le", "utf-16-be"])
def test_utf16_without_a_byte_order_mark(tmp_path, encoding):
    """Some exports write UTF-16 without its mark: it was 'no numeric data rows found'."""
    p = tmp_path / "u16.txt"
    p.write_bytes("Standardweg\tStandardkraft\nmm\tN\n0,0\t0,0\n0,1\t5,5\n0,2\t0,1\n".encode(encoding))
    (c,) = read_curves(p)
    assert c.metadata["encoding"] == encoding
    np.testing.assert_allclose(c.force_N, [0.0, 5.5, 0.1])


@pytest.mark.parametrize("tail", [b"\x00", b"\x00\xdc", b"\x00\xd8\x41\x00"])
def test_a_byte_order_mark_on_what_is_no_utf16_is_one_line(tmp_path, tail):
    """An odd byte count, a lone surrogate: the decoder's error was a traceback."""
    p = tmp_path / "bad.csv"
    p.write_bytes(b"\xff\xfe" + "Extension (mm),Load (N)\n0,0\n".encode("utf-16-le") + tail)
    with pytest.raises(InputFileError, match=r"bad\.csv: looks like UTF-16 text but cannot be decoded as it "
                                             r"at byte \d+ \(.*--encoding"):
        read_curves(p)


@pytest.mark.parametrize("encoding", ["utf-32", "utf-32-le", "utf-32-be", "utf-16", "utf-16-le", "utf-16-be"])
def test_utf32_and_utf16_with_and_without_a_byte_order_mark(tmp_path, encoding):
    """UTF-32 with its byte-order mark (``ff fe 00 00``, which starts like UTF-16's) was decoded as
    UTF-16 and read as 'no numeric data rows'; without one, as Windows-1252 with NULs."""
    text = "Extension (µm),Load (N)\n" + "".join(f"{k},{k * (30 - k) / 10}\n" for k in range(31))
    p = tmp_path / "u.csv"
    p.write_bytes(text.encode(encoding))
    (c,) = read_curves(p)
    assert c.metadata["encoding"].startswith(encoding[:6])
    np.testing.assert_allclose(c.displacement_m, np.arange(31) * 1e-6)
    np.testing.assert_allclose(c.force_N, [k * (30 - k) / 10 for k in range(31)])


@pytest.mark.parametrize("where", ["head", "row", "block", "tail"])
def test_nul_bytes_in_a_text_export_are_one_line_naming_the_row(tmp_path, where):
    """A block of zero bytes (what a crash or an interrupted copy leaves) was written into the
    error line as 4 kB of NULs, read as an empty cell, or skipped at the top and the end."""
    lines = ["Extension (mm),Load (N)"] + [f"{k / 100},{k * (60 - k) / 10}" for k in range(61)]
    zeros = "\x00" * 4096
    at = {"head": 0, "row": 20, "block": 20, "tail": len(lines)}[where]
    if where == "row":
        lines[at] = lines[at][:3] + zeros + lines[at][3:]
    else:
        lines.insert(at, zeros)
    p = tmp_path / "z.csv"
    p.write_bytes(("\n".join(lines) + "\n").encode())
    with pytest.raises(InputFileError) as exc:
        read_curves(p)
    msg = str(exc.value)
    assert "\x00" not in msg and f"z.csv, row {at + 1}: 4096 NUL bytes" in msg and "--encoding" in msg


def test_one_very_wide_line_is_not_handed_to_pandas(tmp_path):
    """A names row and one line of 300,000 cells (1.2 MB): pandas built a frame of 300,000
    columns, 15 s of CPU (a million cells: 90 s and 4.4 GB; a 100 MB line would not fit in
    memory). It is split in Python and refused as values beyond the named columns."""
    import time

    p = _write(tmp_path, "Extension (mm),Load (N)\n" + ",".join(["0.1"] * 300_000) + "\n", "wide.csv")
    t0 = time.process_time()
    with pytest.raises(InputFileError, match=r"wide\.csv, row 2: values beyond the 2 columns"):
        read_curves(p)
    assert time.process_time() - t0 < 5.0


def test_an_overlong_cell_of_a_whitespace_file_is_one_line_as_in_a_delimited_one(tmp_path):
    """A comma file refuses a cell beyond the csv module's limit (131,072 characters); a file split
    at whitespace took one as a name and matched it against every keyword (5 MB: 6 s, 64 MB
    about 80 s)."""
    import time

    rows = "\n".join(f"{k / 100}  {k * (60 - k) / 10}" for k in range(61))
    p = _write(tmp_path, " ".join(["word"] * 60_000) + "\nExtension (mm)  Load (N)\n" + rows + "\n", "t.txt")
    t0 = time.process_time()
    with pytest.raises(InputFileError, match=r"t\.txt, row 1: a cell of more than 131072 characters"):
        read_curves(p)
    assert time.process_time() - t0 < 2.0


def test_stacked_blocks_read_in_linear_time(tmp_path):
    """Joining each continued block (a header repeated on every row) to the one before copied
    the samples every time: 200,000 one-row blocks took 20 s of CPU (500,000 a minute), now 2-3."""
    import time

    n = 200_000
    x = np.arange(n) * 1e-3
    p = _write(tmp_path, "".join(f"Extension (mm),Load (N)\n{a!r},{a % 7!r}\n" for a in x.tolist()), "blocks.csv")
    t0 = time.process_time()
    (c,) = read_curves(p)
    assert time.process_time() - t0 < 9.0
    np.testing.assert_allclose(c.displacement_m, x * 1e-3)
    assert c.metadata["rows"] == [2, 2 * n]


def test_hidden_and_office_owner_files_are_no_curves(tmp_path):
    """A Mac leaves ``._run_1.csv`` (AppleDouble, binary) beside each file on a USB stick, Excel
    ``~$book.xlsx`` while a workbook is open: a folder or a glob read them, and failed on them."""
    for k in (1, 2):
        (tmp_path / f"run_{k}.csv").write_text("Extension (mm),Load (N)\n0,0\n0.1,1\n0.2,0.1\n")
        (tmp_path / f"._run_{k}.csv").write_bytes(b"\x00\x05\x16\x07" + bytes(200))
    (tmp_path / "~$book.xlsx").write_bytes(b"\x00" * 162)
    for asked in (tmp_path, str(tmp_path / "*"), str(tmp_path / "*.csv"), str(tmp_path / "**" / "*.csv")):
        assert [c.name for c in read_curves(asked)] == ["run_1", "run_2"]
    with pytest.raises(InputFileError, match=r"\._run_1\.csv"):  # asked for by name: read, and refused
        read_curves(tmp_path / "._run_1.csv")
    with pytest.raises(InputFileError, match=r"\._run_1\.csv"):  # a pattern for hidden files finds them
        read_curves(str(tmp_path / ".*.csv"))
