"""Force exports of simulators bondcal was not written for: their layouts read right, or refused
in one line (docs/engines.md, "Force exports"; the SYNTHETIC files of tests/data/unseen-engines)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import InputFileError
from bondcal.engines.force_export import read_force_export

SPEED = 0.01  # platen speed (m/s)


def _curve(n=300, settle_s=0.0):
    """(time s, travel m, force N) of a clean curve: no force until 0.1 mm of travel, a 1.5-power
    rise to 60 N at 0.55 mm, then 12 N; the platen still for ``settle_s`` first."""
    t = np.linspace(0.0, 0.08, n)
    x = np.clip(t - settle_s, 0.0, None) * SPEED
    xm = x * 1e3
    f = np.where(xm < 0.1, 0.0, 60.0 * np.clip((xm - 0.1) / 0.45, 0.0, None) ** 1.5)
    return t.tolist(), x.tolist(), np.where(xm > 0.55, 12.0, f).tolist()


def _write(path, text, encoding="utf-8"):
    path.write_bytes(text.encode(encoding))
    return path


@settings(max_examples=20, deadline=None)
@given(layout=st.sampled_from(["yade", "yade-single-tab", "lammps", "percent"]), crlf=st.booleans())
def test_labels_after_a_comment_marker_name_the_columns(tmp_path_factory, layout, crlf):
    """Yade's ``plot.saveDataTxt`` writes ``# F\\t\\tt\\t\\tz`` over tab-separated data, LAMMPS
    ``fix ave/time`` ``# TimeStep v_t c_f[3]`` over space-separated data: the labels were lost (the
    header had one cell too many), so ``force_column = "F"`` was refused as no such column."""
    t, x, f = _curve()
    if layout.startswith("yade"):
        sep = "\t" if layout == "yade-single-tab" else "\t\t"
        text = f"# F{sep}t{sep}z\n" + "".join(f"{fi!r}\t{ti!r}\t{0.01 - xi!r}\n" for ti, xi, fi in zip(t, x, f))
        cols = {"force": "F", "position": "z"}
    else:
        mark = "#" if layout == "lammps" else "%"
        text = (f"{mark} Time-averaged data for fix ftop\n{mark} TimeStep v_t v_z c_f[3]\n"
                + "".join(f"{100 * k} {ti!r} {0.01 - xi!r} {-fi!r}\n" for k, (ti, xi, fi) in enumerate(zip(t, x, f))))
        cols = {"force": "c_f[3]", "position": "v_z"}
    p = _write(tmp_path_factory.mktemp("c") / "screening-001.txt", text.replace("\n", "\r\n") if crlf else text)
    curve = read_force_export(p, columns=cols)
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)
    np.testing.assert_allclose(curve.travel_m, x, atol=1e-12)


def test_quoted_labels_of_a_space_separated_export_name_the_columns(tmp_path):
    t, x, f = _curve()
    p = _write(tmp_path / "screening-001.txt",
               '"Time (s)" "Force Z (N)"\n' + "".join(f"{ti!r} {-fi!r}\n" for ti, fi in zip(t, f)))
    curve = read_force_export(p, columns={"force": "Force Z", "time": "Time"}, platen_speed_m_s=SPEED)
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)


def test_a_column_name_without_its_unit_is_that_column_not_also_a_longer_name(tmp_path):
    """``time_column = "Time"`` over ``Time Step, Time (s)``: refused as matching both (the step
    count and the time); the name of ``Time (s)`` is ``Time``."""
    t, x, f = _curve()
    p = _write(tmp_path / "screening-001.csv",
               "Time Step,Time (s),Force Z (N)\n" + "".join(f"{k},{ti!r},{-fi!r}\n" for k, (ti, fi) in enumerate(zip(t, f))))
    curve = read_force_export(p, columns={"force": "Force Z", "time": "Time"}, platen_speed_m_s=SPEED)
    np.testing.assert_allclose(curve.time_s, t, atol=1e-15)
    with pytest.raises(InputFileError, match="'Step' matches|no column named 'Step'|'Time Step'"):
        read_force_export(p, columns={"force": "Force Z", "time": "Steps"}, platen_speed_m_s=SPEED)


#: Units by their definitions (SI factors): the international inch, the standard gravity's kgf and gf.
_LENGTHS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6, "µm": 1e-6, "in": 0.0254}
_FORCES = {"N": 1.0, "mN": 1e-3, "kN": 1e3, "kgf": 9.80665, "gf": 9.80665e-3, "lbf": 0.45359237 * 9.80665}
_TIMES = {"s": 1.0, "sec": 1.0, "ms": 1e-3}


@settings(max_examples=40, deadline=None)
@given(pos_unit=st.sampled_from(sorted(_LENGTHS)), force_unit=st.sampled_from(sorted(_FORCES)),
       time_unit=st.sampled_from(sorted(_TIMES)),
       where=st.sampled_from(["brackets", "square", "units row", "bracketed units row"]), delim=st.sampled_from([",", ";", "\t"]))
def test_the_unit_a_header_writes_is_the_unit_read(tmp_path_factory, pos_unit, force_unit, time_unit, where, delim):
    """``Position Z (mm)`` was read in m (the option's default) and ``Force Z (kN)`` in N: 0.45 m
    refused as no granule's, or 0.06 N taken for 60 N. A units row was taken for the labels."""
    to_m, to_n, to_s = _LENGTHS[pos_unit], _FORCES[force_unit], _TIMES[time_unit]
    t, x, f = _curve()
    if where == "brackets":
        head = [f"Time ({time_unit}){delim}Position Z ({pos_unit}){delim}Total Force Z ({force_unit})"]
    elif where == "square":
        head = [f"Time [{time_unit}]{delim}Position Z [{pos_unit}]{delim}Total Force Z [{force_unit}]"]
    else:
        u = (lambda s: f"({s})") if where.startswith("bracketed") else (lambda s: s)
        head = [f"Time{delim}Position Z{delim}Total Force Z", delim.join(u(s) for s in (time_unit, pos_unit, force_unit))]
    rows = [delim.join(repr(v) for v in (ti / to_s, (0.01 - xi) / to_m, -fi / to_n)) for ti, xi, fi in zip(t, x, f)]
    p = _write(tmp_path_factory.mktemp("u") / "screening-001.csv", "\n".join(["EDEM export", *head, *rows]) + "\n")
    curve = read_force_export(p, columns={"force": "Force Z", "position": "Position Z", "time": "Time"})
    np.testing.assert_allclose(curve.travel_m, x, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(curve.force_N, f, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(curve.time_s, t, rtol=1e-9, atol=1e-15)
    assert curve.units == {"force": force_unit, "position": pos_unit, "time": time_unit}


def test_a_unit_option_that_contradicts_the_header_is_refused(tmp_path):
    t, x, f = _curve()
    p = _write(tmp_path / "screening-001.csv", "Position Z (mm),Force Z (N)\n"
               + "".join(f"{xi * 1e3!r},{fi!r}\n" for xi, fi in zip(x, f)))
    with pytest.raises(InputFileError, match=r"column 0 \('Position Z \(mm\)'\) is in mm by its header, but the "
                                             r"external engine's position_unit is 'm'"):
        read_force_export(p, columns={"force": 1, "position": 0}, units={"position": "m"})
    assert read_force_export(p, columns={"force": 1, "position": 0}, units={"position": "mm"}).units["position"] == "mm"


def test_a_label_unit_and_a_units_row_that_disagree_are_refused(tmp_path):
    """``Force Z (kN)`` over a units row ``N``: the units row was read, silently (a results table
    refuses the same, docs/engines.md)."""
    t, x, f = _curve()
    body = "".join(f"{xi * 1e3!r},{fi / 1e3!r}\n" for xi, fi in zip(x, f))
    p = _write(tmp_path / "screening-001.csv", "Position Z (mm),Force Z (kN)\nmm,N\n" + body)
    with pytest.raises(InputFileError, match=r"column 1 \('Force Z \(kN\)'\), the force, is in kN by its label but "
                                             r"in N by the units row"):
        read_force_export(p, columns={"force": 1, "position": 0})
    q = _write(tmp_path / "screening-002.csv", "Position Z (mm),Force Z (kN)\nmm,kN\n" + body)
    np.testing.assert_allclose(read_force_export(q, columns={"force": 1, "position": 0}).force_N, f, rtol=1e-12)


def test_a_header_unit_of_another_quantity_is_refused_and_a_bracket_that_is_no_unit_is_a_name(tmp_path):
    t, x, f = _curve()
    body = "".join(f"{xi * 1e3!r},{fi!r}\n" for xi, fi in zip(x, f))
    p = _write(tmp_path / "screening-001.csv", "Position Z (mm),Force Z (mm)\n" + body)  # the wrong column
    with pytest.raises(InputFileError, match=r"column 1 \('Force Z \(mm\)'\), the force, is in mm by its header, "
                                             r"which is no unit of a force: is it the right column\?"):
        read_force_export(p, columns={"force": 1, "position": 0})
    q = _write(tmp_path / "screening-002.csv", "Position Z (mm),Total Force (Magnitude)\n" + body)
    curve = read_force_export(q, columns={"force": "Total Force", "position": 0})
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)


def _time_force_lines(t, f):
    return [f"{ti!r},{-fi!r}" for ti, fi in zip(t, f)]


@settings(max_examples=25, deadline=None)
@given(cut=st.integers(20, 280), repeats=st.lists(st.integers(0, 299), max_size=8), header_again=st.booleans())
def test_an_export_appended_in_parts_reads_as_one_curve(tmp_path_factory, cut, repeats, header_again):
    """EDEM appends a second time range to a file of the same name: its header again mid-file
    (refused as "'Time' is not a number"), the seam's sample twice; a row written twice moved the
    crushing point (59.47 N for 59.87 N)."""
    t, x, f = _curve()
    lines = _time_force_lines(t, f)
    for k in sorted(set(repeats), reverse=True):
        lines.insert(k + 1, lines[k])
    head = ["EDEM Results Data Export", "Time (s),Top Plate Total Force Z (N)"]
    body = lines[:cut] + (head if header_again else []) + lines[cut - 1:]  # the seam's row twice
    p = _write(tmp_path_factory.mktemp("a") / "screening-001.csv", "\n".join(head + body) + "\n")
    curve = read_force_export(p, columns={"force": "Force Z", "time": "Time"}, platen_speed_m_s=SPEED)
    np.testing.assert_allclose(curve.time_s, t, atol=1e-15)
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)


@pytest.mark.parametrize("how", ["restart", "swap"])
def test_a_time_that_goes_back_is_refused_naming_its_line(tmp_path, how):
    """Two whole exports in one file (the time starts again), or rows out of order: the travel from
    time went back with them (a small swap was read as is, a restart as "several specimens")."""
    t, x, f = _curve()
    lines = _time_force_lines(t, f)
    if how == "restart":
        lines = lines + lines
        line, was, now = len(t) + 2, t[-1], t[0]
    else:
        lines[150], lines[151] = lines[151], lines[150]
        line, was, now = 153, t[151], t[150]
    p = _write(tmp_path / "screening-001.csv", "Time (s),Force Z (N)\n" + "\n".join(lines) + "\n")
    with pytest.raises(InputFileError) as err:
        read_force_export(p, columns={"force": "Force Z", "time": "Time"}, platen_speed_m_s=SPEED)
    assert f"screening-001.csv, line {line}: the time goes back from {was:g} (line {line - 1}) to {now:g}" in str(err.value)


def test_geometries_stacked_as_blocks_are_refused_saying_so(tmp_path):
    t, x, f = _curve()
    block = "\n".join(_time_force_lines(t, f))
    p = _write(tmp_path / "screening-001.csv", f"Query: Top Plate\nTime,Force Z\n{block}\n\nQuery: Bottom Plate\n"
                                               f"Time,Force Z\n{block}\n")
    with pytest.raises(InputFileError, match=rf"line {len(t) + 4}: another header \('Query: Bottom Plate'\) over the "
                                             rf"same labels: a second geometry, query or export in this file\?"):
        read_force_export(p, columns={"force": "Force Z", "time": "Time"}, platen_speed_m_s=SPEED)
    q = _write(tmp_path / "screening-002.csv", f"Query: Top Plate\nTime,Force Z\n{block}\n\nQuery: Bottom Plate\n"
                                               f"Time,Bottom Force Z,Bottom Position Z\n{block.replace(chr(10), ',0' + chr(10))},0\n")
    with pytest.raises(InputFileError, match=rf"line {len(t) + 4}: 1 values .*'Query: Bottom Plate' \(another table follows"):
        read_force_export(q, columns={"force": "Force Z", "time": "Time"}, platen_speed_m_s=SPEED)


# --- the layouts of tests/data/unseen-engines, through `bondcal import-results` ------------------

import json  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
from pathlib import Path  # noqa: E402

from bondcal.cli import main  # noqa: E402

_UNSEEN = Path(__file__).resolve().parent / "data" / "unseen-engines"
_EXPECTED = json.loads((_UNSEEN / "expected.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A quick study on the external engine with its screening runs pending."""
    d = tmp_path_factory.mktemp("unseen") / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace('name = "builtin"', 'name = "external"\nlabel = "unseen"'))
    assert main(["run", str(toml), "--no-progress"]) == 3
    return d


def _set_engine_options(d, options):
    """The study's [engine] section: the external engine with ``options`` (how files are read: not
    part of the settings key, so the same stored runs)."""
    toml = d / "study.toml"
    text = toml.read_text()
    lines = "".join(f"{k} = {json.dumps(v)}\n" for k, v in options.items())
    toml.write_text(re.sub(r'(name = "external"\nlabel = "unseen"\n)(?:\w+ = .*\n)*', lambda m: m.group(1) + lines, text))


@pytest.mark.parametrize("name", sorted(_EXPECTED))
def test_unseen_engine_layouts_store_the_crushing_points_written(study, name, tmp_path, capsys):
    """Each SYNTHETIC export (make_files.py: its layout's provenance in README.md) is imported through
    the CLI and stores the crushing point its generator computed from the values it wrote."""
    from bondcal.core.parameters import defaults
    from bondcal.study.store import Store

    assert defaults()["loading.platen_speed"] == pytest.approx(0.05)  # the time-only file's speed
    want = _EXPECTED[name]
    _set_engine_options(study, want["engine"])
    f = tmp_path / name
    shutil.copy(_UNSEEN / name, f)
    capsys.readouterr()
    assert main(["import-results", str(study), str(f)]) == 0, capsys.readouterr().err
    rid = name.split("_")[0]
    with Store.open(study, readonly=True) as store:
        row = store.runs("screening").set_index("run_id").loc[rid]
    assert row.status == "ok"
    assert row.crushing_displacement_m == pytest.approx(want["crushing_displacement_m"], abs=1e-9)
    assert row.crushing_load_N == pytest.approx(want["crushing_load_N"], rel=1e-9)


def test_the_files_are_what_the_generator_writes(tmp_path):
    """The data folder is reproducible from make_files.py (so a layout change is made there)."""
    import importlib.util

    shutil.copy(_UNSEEN / "make_files.py", tmp_path / "make_files.py")
    spec = importlib.util.spec_from_file_location("make_files_engines", tmp_path / "make_files.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main()
    for name in [*_EXPECTED, "expected.json"]:
        assert (tmp_path / name).read_bytes() == (_UNSEEN / name).read_bytes(), name


@pytest.mark.parametrize("units_row", [False, True])
def test_repeated_labels_under_geometry_names_are_named_by_their_group(tmp_path, units_row):
    """EDEM's column group per geometry: ``Total Force Z (N)`` under ``Top Plate`` and again under
    ``Bottom Plate``. Both were the same label: ``force_column`` could only be an index."""
    t, x, f = _curve()
    head = [",Top Plate,,Bottom Plate,", "Time,Position Z,Total Force Z,Position Z,Total Force Z"]
    if units_row:
        head.append("s,mm,N,mm,N")
    else:
        head[1] = "Time (s),Position Z (mm),Total Force Z (N),Position Z (mm),Total Force Z (N)"
    rows = [f"{ti!r},{5 - xi * 1e3!r},{-fi!r},0.0,{fi + 1e-4!r}" for ti, xi, fi in zip(t, x, f)]
    p = _write(tmp_path / "screening-001.csv", "\n".join(["EDEM export", *head, *rows]) + "\n")
    curve = read_force_export(p, columns={"force": "Top Plate Total Force Z", "position": "Top Plate Position Z"})
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)
    np.testing.assert_allclose(curve.travel_m, x, atol=1e-12)
    assert curve.labels[0].startswith("Time") and curve.labels[3].startswith("Bottom Plate Position Z")
    bottom = read_force_export(p, columns={"force": "Bottom Plate Total Force Z", "time": "Time"}, platen_speed_m_s=SPEED)
    np.testing.assert_allclose(bottom.force_N, np.asarray(f) + 1e-4, atol=1e-12)
    with pytest.raises(InputFileError, match=r"'Total Force Z' matches several columns for the force "
                                             r"\(2: 'Top Plate Total Force Z.*', 4: 'Bottom Plate Total Force Z.*'\)"):
        read_force_export(p, columns={"force": "Total Force Z", "time": "Time"}, platen_speed_m_s=SPEED)


@settings(max_examples=20, deadline=None)
@given(k=st.integers(120, 190))
def test_an_export_cut_inside_its_last_number_is_not_a_crushing_point(tmp_path_factory, k):
    """A file copied while EDEM wrote it ends inside a number (``0.0302,2`` of ``0.0302,29.3``): that
    one low sample was the crushing drop, and the peak before it, half the real one, was stored ok."""
    from bondcal.engines.force_export import result_from_curve

    t, x, f = _curve()
    lines = [f"{ti:.6f},{fi:.4f}" for ti, fi in zip(t, f)]
    assert f[k] > 5.0  # on the rise, so that the cut number is far below the sample before it
    cut = lines[k][:lines[k].index(",") + 2]
    d = tmp_path_factory.mktemp("cut")
    p = _write(d / "screening-001.csv", "Time (s),Force (N)\n" + "\n".join(lines[:k]) + "\n" + cut)
    curve = read_force_export(p, columns={"force": "Force", "time": "Time"}, platen_speed_m_s=SPEED)
    with pytest.raises(InputFileError, match=r"run screening-001: the drop that would mark crushing is the file's last row"):
        result_from_curve({}, curve, drop_fraction=0.3, source=str(p), run_id="screening-001")
    whole = _write(d / "screening-002.csv", "Time (s),Force (N)\n" + "\n".join(lines) + "\n")
    res = result_from_curve({}, read_force_export(whole, columns={"force": "Force", "time": "Time"},
                                                  platen_speed_m_s=SPEED), drop_fraction=0.3)
    assert res.ok and res.crushing_load_N == pytest.approx(max(float(ln.split(",")[1]) for ln in lines))


@pytest.mark.parametrize("kind", ["bz2", "gzip"])
def test_a_compressed_yade_data_file_is_read_and_one_cut_short_refused(tmp_path, kind, monkeypatch):
    """Yade's ``plot.saveDataTxt`` compresses a name ending ``.bz2``/``.gz`` (``plot.saveGnuplot``
    always writes ``.data.bz2``): refused as "no block of numeric rows"."""
    import bz2
    import gzip

    t, x, f = _curve()
    text = "# F\t\tt\t\tz\n" + "".join(f"{fi!r}\t{ti!r}\t{0.01 - xi!r}\n" for ti, xi, fi in zip(t, x, f))
    packed = bz2.compress(text.encode()) if kind == "bz2" else gzip.compress(text.encode(), mtime=0)
    p = tmp_path / f"screening-001.data.{'bz2' if kind == 'bz2' else 'gz'}"
    p.write_bytes(packed)
    curve = read_force_export(p, columns={"force": "F", "position": "z"})
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)
    p.write_bytes(packed[: len(packed) // 2])
    with pytest.raises(InputFileError, match="compressed file cut short|does not unpack"):
        read_force_export(p, columns={"force": "F", "position": "z"})
    p.write_bytes(packed)
    monkeypatch.setenv("BONDCAL_MAX_DATA_BYTES", str(len(text) // 2))  # a bomb: never unpacked past the limit
    with pytest.raises(InputFileError, match="unpacks to more than"):
        read_force_export(p, columns={"force": "F", "position": "z"})


@settings(max_examples=20, deadline=None)
@given(start=st.integers(60, 180), with_time=st.booleans())
def test_an_export_that_starts_after_first_contact_is_refused(tmp_path_factory, start, with_time):
    """An export of a time range that begins once the platen presses: the travel before its first row
    was lost without a word (0.32 mm stored for 0.45 mm); a run exported from its start is read."""
    from bondcal.engines.force_export import result_from_curve

    t, x, f = _curve()
    assert f[start] > 0.05  # the cut is past first contact
    d = tmp_path_factory.mktemp("late")
    cols = {"force": 1, "time": 0} if with_time else {"force": 1, "position": 0}
    first = t if with_time else [5e-3 - xi for xi in x]

    def export(name, k):
        return _write(d / name, "".join(f"{a!r},{-b!r}\n" for a, b in zip(first[k:], f[k:])))

    late = read_force_export(export("screening-001.csv", start), columns=cols, platen_speed_m_s=SPEED)
    with pytest.raises(InputFileError, match=rf"run screening-001: the force is already {f[start]:.4g} N at the file's first row"):
        result_from_curve({}, late, drop_fraction=0.3, run_id="screening-001")
    whole = read_force_export(export("screening-002.csv", 0), columns=cols, platen_speed_m_s=SPEED)
    c = next(k for k, v in enumerate(f) if v >= 0.05)
    peak = int(np.argmax(f))
    res = result_from_curve({}, whole, drop_fraction=0.3)
    assert res.crushing_displacement_m == pytest.approx(x[peak] - x[c], abs=1e-12)
    # a recording from first contact (its first force a small part of the peak) is read from its first row
    k = next(k for k, v in enumerate(f) if v >= 0.05)
    touching = read_force_export(export("screening-003.csv", k), columns=cols, platen_speed_m_s=SPEED)
    assert f[k] <= 0.01 * max(f)
    assert result_from_curve({}, touching, drop_fraction=0.3).crushing_displacement_m == pytest.approx(x[peak] - x[k], abs=1e-12)


def test_a_results_table_and_a_force_export_saved_as_excel_workbooks_are_imported(study, tmp_path, capsys):
    """Saved from Excel as .xlsx: the table was refused as a force export whose name names no run,
    the export as "no block of numeric rows"; a workbook of two sheets says which to keep."""
    import openpyxl

    from bondcal.study.store import Store

    _set_engine_options(study, {"force_column": "Total Force Z", "time_column": "Time"})
    book = openpyxl.Workbook()
    book.active.append(["run_id", "crushing_displacement", "crushing_load"])
    book.active.append(["unit", "mm", "N"])
    book.active.append(["screening-007", 0.47, 57.5])
    book.save(tmp_path / "results.xlsx")
    speed = 0.05  # loading.platen_speed's default
    x_mm = [0.004 * k for k in range(200)]
    f = [0.0 if x < 0.08 else (60.0 * ((x - 0.08) / 0.4) ** 1.5 if x <= 0.48 else 12.0) for x in x_mm]
    export = openpyxl.Workbook()
    export.active.append(["Time (s)", "Top Plate Total Force Z (N)"])
    for x, fi in zip(x_mm, f):
        export.active.append([x * 1e-3 / speed, -fi])
    export.save(tmp_path / "screening-008.xlsx")
    capsys.readouterr()
    assert main(["import-results", str(study), str(tmp_path / "results.xlsx"), str(tmp_path / "screening-008.xlsx")]) == 0, \
        capsys.readouterr().err
    c = next(k for k, v in enumerate(f) if v >= 0.05)
    peak = max(range(len(f)), key=f.__getitem__)
    with Store.open(study, readonly=True) as store:
        runs = store.runs("screening").set_index("run_id")
    assert (runs.loc["screening-007", "crushing_displacement_m"], runs.loc["screening-007", "crushing_load_N"]) == \
        pytest.approx((0.47e-3, 57.5))
    assert runs.loc["screening-008", "crushing_displacement_m"] == pytest.approx((x_mm[peak] - x_mm[c]) * 1e-3, abs=1e-9)
    assert runs.loc["screening-008", "crushing_load_N"] == pytest.approx(f[peak])
    export.create_sheet("Bottom Plate").append(["Time (s)", "Force"])
    export.save(tmp_path / "screening-009.xlsx")
    assert main(["import-results", str(study), str(tmp_path / "screening-009.xlsx")]) == 2
    assert "a workbook of 2 sheets with cells ('Sheet', 'Bottom Plate'); import one table" in capsys.readouterr().err


@pytest.mark.parametrize("level_names", [False, True])
def test_a_pandas_csv_of_columns_in_two_levels_names_its_columns(tmp_path, level_names):
    """edempy users write their platen forces with pandas: ``to_csv`` of (geometry, quantity) columns
    writes the geometries, the quantities, then the index's name alone (``time,,,``); the labels
    were lost, and only indices worked."""
    import pandas as pd

    t, x, f = _curve()
    cols = pd.MultiIndex.from_tuples([("Top Plate", "position"), ("Top Plate", "force"), ("Bottom Plate", "force")],
                                     names=["geometry", "quantity"] if level_names else None)
    df = pd.DataFrame({("Top Plate", "position"): np.asarray(x), ("Top Plate", "force"): -np.asarray(f),
                       ("Bottom Plate", "force"): np.asarray(f)}, index=pd.Index(t, name="time"))
    df.columns = cols
    p = tmp_path / "screening-001.csv"
    df.to_csv(p)
    curve = read_force_export(p, columns={"force": "Top Plate force", "position": "Top Plate position", "time": "time"})
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)
    np.testing.assert_allclose(curve.travel_m, x, atol=1e-12)
    np.testing.assert_allclose(curve.time_s, t, atol=1e-15)


def test_nan_in_a_column_not_read_does_not_refuse_the_file(tmp_path):
    """Yade's ``plot.addData`` fills a variable added later with NaN in the rows before it: a
    ``saveDataTxt`` file was refused for a NaN in a column that is neither force nor travel."""
    t, x, f = _curve()
    rows = [f"{fi!r}\t{'nan' if k < 40 else repr(0.1 * k)}\t{0.01 - xi!r}" for k, (xi, fi) in enumerate(zip(x, f))]
    p = _write(tmp_path / "screening-001.txt", "# F\t\tunbalanced\t\tz\n" + "\n".join(rows) + "\n")
    curve = read_force_export(p, columns={"force": "F", "position": "z"})
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)
    with pytest.raises(InputFileError, match=r"line 2, column 1 \('unbalanced'\): value nan is not finite"):
        read_force_export(p, columns={"force": "unbalanced", "position": "z"})
    # a row written twice is one sample, whatever a column not read holds (NaN is never equal to itself)
    timed = [f"{fi!r}\tnan\t{ti!r}" for ti, fi in zip(t, f)]
    q = _write(tmp_path / "screening-002.txt", "# F\t\tunbalanced\t\tt\n" + "\n".join(timed[:30] + timed[29:]) + "\n")
    again = read_force_export(q, columns={"force": "F", "time": "t"}, platen_speed_m_s=SPEED)
    np.testing.assert_allclose(again.time_s, t, atol=1e-15)


def test_a_log_with_a_footer_after_its_thermo_rows_is_read_and_a_second_run_refused(tmp_path):
    """A LAMMPS/LIGGGHTS log: text before the ``thermo`` rows (``Step Time v_ztop c_ftop[3]``) and a
    footer after them (``Loop time of ...``), refused as "9 values where the data block has 4"; a log
    of two runs (a second block of rows) is still refused."""
    t, x, f = _curve()
    thermo = [f"{100 * k} {ti!r} {0.004 - xi!r} {-fi!r}" for k, (ti, xi, fi) in enumerate(zip(t, x, f))]
    head = ["LAMMPS (29 Oct 2020)", "Created 282 atoms", "  create_atoms CPU = 0.001 seconds",
            "Per MPI rank memory allocation (min/avg/max) = 5.1 | 5.1 | 5.1 Mbytes", "Step Time v_ztop c_ftop[3]"]
    foot = ["Loop time of 0.52 on 1 procs for 30000 steps with 282 atoms", "", "Total wall time: 0:00:01"]
    p = _write(tmp_path / "screening-001.log", "\n".join(head + thermo + foot) + "\n")
    curve = read_force_export(p, columns={"force": "c_ftop[3]", "position": "v_ztop", "time": "Time"})
    np.testing.assert_allclose(curve.force_N, f, atol=1e-12)
    np.testing.assert_allclose(curve.travel_m, x, atol=1e-12)
    q = _write(tmp_path / "screening-002.log", "\n".join(head + thermo + foot[:1] + head[-1:] + thermo) + "\n")
    with pytest.raises(InputFileError, match=rf"line {len(head) + len(t) + 1}: .*Loop time of .*another table follows"):
        read_force_export(q, columns={"force": "c_ftop[3]", "position": "v_ztop"})


@pytest.mark.parametrize("delimiter", [",", ";", "\t", " "])
def test_a_workbook_is_read_by_its_cells_whatever_the_engines_delimiter(tmp_path, delimiter):
    """`[engine] delimiter = ";"` for a lab's CSV exports: every .xlsx export was "no block of
    numeric rows separated by ';'" and a results workbook "no 'run_id' column" (the sheet is read
    as tab-separated text). Now a workbook reads as the same table saved as text with that delimiter."""
    import openpyxl

    from bondcal.engines.results_table import read_results_table

    rows = [["Time", "Force"]] + [[k * 0.01, float(k if k < 30 else 1)] for k in range(50)]
    book = openpyxl.Workbook()
    for r in rows:
        book.active.append(r)
    book.save(tmp_path / "run_1.xlsx")
    _write(tmp_path / "run_1.txt", "".join(delimiter.join(map(str, r)) + "\n" for r in rows))
    cols = {"force": "Force", "time": "Time"}
    got, text = (read_force_export(tmp_path / f"run_1.{ext}", columns=cols, platen_speed_m_s=SPEED,
                                   delimiter=delimiter) for ext in ("xlsx", "txt"))
    assert np.array_equal(got.force_N, text.force_N)  # travel: time x speed, to the last bit or so
    assert np.allclose(got.travel_m, text.travel_m, rtol=1e-12, atol=0)
    table = [["run_id", "crushing_displacement_m", "crushing_load_N"], ["screening-001", 4.5e-4, 58.0]]
    book = openpyxl.Workbook()
    for r in table:
        book.active.append(r)
    book.save(tmp_path / "results.xlsx")
    _write(tmp_path / "results.txt", "".join(delimiter.join(map(str, r)) + "\n" for r in table))
    a, b = (read_results_table(tmp_path / f"results.{ext}", ["screening-001"], delimiter=delimiter)
            for ext in ("xlsx", "txt"))
    assert (a["screening-001"].crushing_displacement_m, a["screening-001"].crushing_load_N) == \
        (b["screening-001"].crushing_displacement_m, b["screening-001"].crushing_load_N) == (4.5e-4, 58.0)
