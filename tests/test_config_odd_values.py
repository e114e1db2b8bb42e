"""Odd values in a study config or on the command line that the config fuzzer
(tests/test_fuzz_config.py) found giving a traceback, or accepted and then not used as written:
each is one line naming the file, the key and the value, with exit status 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.core.errors import BondcalError

from study_helpers import write_study

CURVE = "Displacement (mm),Force (N)\n" + "".join(f"{x / 100:.3f},{(x if x < 45 else 10) * 1.3:.3f}\n"
                                                 for x in range(80))
VALUES = "crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668\n"


def _study_with_curves(d: Path, patterns_toml: str) -> Path:
    """The analytic test study reading its targets from ``curves = <patterns_toml>`` (one curve file in tests/)."""
    toml = write_study(d)
    (d / "tests").mkdir()
    (d / "tests" / "c1.csv").write_text(CURVE)
    toml.write_text(toml.read_text().replace(VALUES, f"curves = {patterns_toml}\n"))
    return toml


def _one_error_line(capsys, rc, *names):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    for n in names:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string (control characters escaped)."""
    return '"' + "".join(f"\\u{ord(c):04x}" if ord(c) < 0x20 or c in '"\\\x7f' else c for c in text) + '"'


NUL_TEXT = st.tuples(st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"), max_size=8),
                     st.sampled_from(["", "*.csv", "/x.csv"])).map(lambda t: t[0] + "\0" + t[1])


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(NUL_TEXT)
def test_a_nul_character_in_a_curve_pattern_is_one_line(tmp_path_factory, capsys, pattern):
    """``curves = ["a\\u0000b"]`` was a ValueError traceback (embedded null byte) from os.stat."""
    d = tmp_path_factory.mktemp("nul")
    toml = _study_with_curves(d, f"[{_toml_string(pattern)}]")
    rc = main(["run", str(toml), "--until", "targets", "--no-progress"])
    _one_error_line(capsys, rc, str(toml), "[target] curves", "NUL", repr(pattern))


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(NUL_TEXT)
def test_a_nul_character_in_the_packing_file_is_one_line(tmp_path_factory, capsys, name):
    """``"packing.file" = "a\\u0000b"`` was accepted by the config and then a ValueError traceback."""
    d = tmp_path_factory.mktemp("nulpack")
    toml = d / "m.toml"
    toml.write_text(f'[model]\n"packing.file" = {_toml_string(name)}\n')
    rc = main(["simulate", str(toml)])
    _one_error_line(capsys, rc, "m.toml", "packing.file", "NUL")


def test_a_nul_character_in_the_reader_encoding_is_one_line(tmp_path, capsys):
    """``[target.reader] encoding = "utf\\u00008"`` was a ValueError traceback from codecs.lookup."""
    toml = _study_with_curves(tmp_path, '["tests/*.csv"]')
    toml.write_text(toml.read_text() + '\n[target.reader]\nencoding = "utf\\u00008"\n')
    rc = main(["run", str(toml), "--until", "targets", "--no-progress"])
    _one_error_line(capsys, rc, str(toml), "encoding", repr("utf\x008"))


@pytest.mark.parametrize("pattern", ["y" * 300 + "/*.csv",  # a part longer than NAME_MAX: OSError
                                     "x/" * 1500 + "*.csv"])  # thousands of parts: RecursionError
def test_a_glob_the_file_system_cannot_take_is_one_line(tmp_path, capsys, pattern):
    """Such a pattern was a traceback from pathlib's glob, in ``[target] curves`` and in ``bondcal target``."""
    toml = _study_with_curves(tmp_path, f"[{_toml_string(pattern)}]")
    rc = main(["run", str(toml), "--until", "targets", "--no-progress"])
    _one_error_line(capsys, rc, str(toml), "[target] curves", pattern[:40])
    rc = main(["target", pattern])
    _one_error_line(capsys, rc, pattern[:40])


def test_the_glob_errors_are_bondcal_errors(tmp_path):
    from bondcal.experiment.readers import glob_matches

    with pytest.raises(BondcalError, match="File name too long"):
        glob_matches(Path("z" * 300) / "*.csv", root=tmp_path)


def _raw_study():
    import tomllib

    from study_helpers import TEMPLATE

    return tomllib.loads(TEMPLATE.format(levels=3, chunk=4, engine="", extra=""))


def _put(raw, table: str, key: str, value) -> None:
    """``value`` into ``[factors.KEY] high``, ``[ascent.base|step]`` or ``[ascent.limits|factorial_range]`` high."""
    if table == "factors":
        raw["factors"][key]["high"] = value
    elif table in ("base", "step"):
        raw["ascent"].setdefault(table, {})[key] = value
    else:
        raw["ascent"][table] = {key: [raw["factors"][key]["low"], value]}


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(["factors", "base", "step", "limits", "factorial_range"]),
       st.sampled_from(["bond.radius", "bond.critical_normal_stress", "bond.normal_stiffness_per_area"]),
       st.floats(min_value=1.0000001e150, max_value=1.7e308))
def test_a_factor_value_beyond_the_designs_magnitude_is_refused_at_load(table, key, value):
    """``[factors] high = 1e308`` (or a base, step, limit or factorial range of it) passed the config and
    was refused at the screening or the ascent stage in a line naming no file; a step of 1e308 made NaN
    factor values with a numpy warning. Now ``load`` refuses it, naming the file, the key and the value."""
    from bondcal.core.errors import ConfigError
    from bondcal.doe.designs import MAX_FACTOR_MAGNITUDE
    from bondcal.study.config import validate

    raw = _raw_study()
    _put(raw, table, key, value)
    assert value > MAX_FACTOR_MAGNITUDE
    with pytest.raises(ConfigError) as e:
        validate(raw, "my/study.toml")
    msg = str(e.value)
    assert "my/study.toml" in msg and key in msg and repr(value) in msg, msg


@pytest.mark.parametrize("table", ["factors", "factorial_range"])
def test_a_range_too_narrow_for_a_design_is_refused_at_load(table):
    """A range whose levels round together in 10 digits was refused only at the screening (or factorial) stage."""
    from bondcal.core.errors import ConfigError
    from bondcal.study.config import validate

    raw = _raw_study()
    low = raw["factors"]["bond.critical_normal_stress"]["low"]
    _put(raw, table, "bond.critical_normal_stress", low * (1 + 1e-12))
    with pytest.raises(ConfigError, match=r"my/study.toml \[.*bond.critical_normal_stress\]: .*too narrow"):
        validate(raw, "my/study.toml")


LONG = "n" * 300  # one name longer than NAME_MAX (255 bytes on every file system bondcal runs on)


@pytest.mark.parametrize("argv, option", [
    (["run", "{long}/study.toml", "--no-progress"], ""), (["status", "{long}"], ""), (["report", "{long}"], ""),
    (["init", "{d}/{long}"], ""), (["export", "{d}/study", "--out", "{d}/{long}/x"], "--out"),
    (["export", "{d}/study", "--out={d}/{long}"], "--out"), (["sensitivity", "{long}"], ""),
    (["design", "pb", "--factor", "X1=1:2", "--factor", "X2=3:4", "--out", "{d}/{long}.csv"], "--out"),
    (["target", "{d}/study/c.csv", "--plot", "{d}/{long}.png"], "--plot"),
    (["target", "{d}/study/c.csv", "--csv", "{d}/{long}.csv"], "--csv"),
])
def test_a_path_with_a_name_too_long_is_one_line_naming_the_option(tmp_path, capsys, argv, option):
    """A path given on the command line with one name over the file system's limit was an
    ``OSError: [Errno 36] File name too long`` traceback from the command's first look at it."""
    write_study(tmp_path / "study")
    (tmp_path / "study" / "c.csv").write_text(CURVE)
    args = [a.format(d=tmp_path, long=LONG) for a in argv]
    before = sorted(tmp_path.rglob("*"))
    rc = main(args)
    line = _one_error_line(capsys, rc, LONG[:40], "longer than the file system allows")
    assert line.startswith(f"bondcal {argv[0]}: error: {option}")
    assert sorted(tmp_path.rglob("*")) == before  # nothing written


@pytest.mark.parametrize("argv, option", [
    (["anova", "{d}/r.csv", "--factors", "X1,X2", "--responses", "Y1"], "--csv"),
    (["anova", "{d}/r.csv", "--factors", "X1,X2", "--responses", "Y1"], "--plot"),
    (["design", "pb", "--factor", "X1=1:2", "--factor", "X2=3:4"], "--out"),
    (["export", "{d}/study"], "--out"), (["sensitivity", "{d}/study"], "--csv"),
    (["export-design", "{d}/study", "--stage", "screening"], "--out"),
    (["train", "{d}/r.csv", "--factors", "X1,X2", "--responses", "Y1", "--model", "rsm", "--out", "{d}/m.json"],
     "--plot"),
    (["simulate"], "--curve"), (["simulate"], "--gif"), (["packing"], "--output"), (["packing"], "--vtk"),
])
@pytest.mark.parametrize("empty", ["", "  "])
def test_an_empty_output_option_is_refused_not_taken_as_not_given(tmp_path, capsys, argv, option, empty):
    """``--csv ''`` (an unset shell variable) wrote no file without a word (``design --out ''`` printed the
    design instead, ``export --out ''`` wrote the default folder); ``target`` already refused it."""
    write_study(tmp_path / "study")
    (tmp_path / "r.csv").write_text("X1,X2,Y1\n" + "".join(f"{i % 2},{i // 2 % 2},{1 + i * 0.1}\n" for i in range(8)))
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(SystemExit) as e:
        main([a.format(d=tmp_path) for a in argv] + [option, empty])
    _one_error_line(capsys, e.value.code, option, "must not be empty")
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.parametrize("runs", ["0", "-0"])
def test_design_pb_runs_0_is_refused_not_the_default_12(capsys, runs):
    """``bondcal design pb --runs 0`` wrote the default 12-run design (``runs or 12``)."""
    rc = main(["design", "pb", "--factor", "X1=1:2", "--factor", "X2=3:4", "--runs", runs])
    captured = capsys.readouterr()
    assert rc == 2 and captured.out == "", captured.out[:200]  # no design written
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "error" in lines[0] and "runs" in lines[0] and "Got 0" in lines[0], lines


@pytest.mark.parametrize("profile", ["edem", "fast", "series"])
def test_an_unused_model_value_of_a_factor_is_not_blamed_on_another_factor(tmp_path, profile):
    """``[model] "bond.radius" = 3`` beside ``[factors."bond.radius"]`` (a value no run takes: the factor
    is always set by the design) was refused as ``[factors."bond.normal_stiffness_per_area"] low = 6.4e+09:
    a bond radius of 3 m ...``: the box's check held the other factors at their model values."""
    import tomllib

    from bondcal.study.config import load
    from bondcal.study.template import write_study as init

    toml = init(tmp_path / "s", profile)
    doc = tomllib.loads(toml.read_text())
    assert "bond.radius" in doc["factors"] and "bond.radius" not in doc.get("model", {})
    toml.write_text(toml.read_text().replace("[model]\n", '[model]\n"bond.radius" = 3.0\n', 1))
    config = load(toml)
    assert config.model["bond.radius"] == 3.0 and config.factors["bond.radius"][1] < 1e-3


@pytest.mark.parametrize("engine, typo, meant", [("analytic", "n_sampels", "n_samples"), ("external", "lable", "label"),
                                                 ("builtin", "threads", None)])
def test_an_unknown_engine_option_is_refused_at_load(tmp_path, capsys, engine, typo, meant):
    """``[engine] lable = "x"`` passed ``load`` (so ``bondcal status`` said nothing) and the targets
    stage ran before the first campaign refused it; now load refuses it, naming the file and the key."""
    toml = write_study(tmp_path / "s")
    text = toml.read_text().replace('name = "analytic"', f'name = "{engine}"\n{typo} = 1')
    toml.write_text(text)
    rc = main(["status", str(tmp_path / "s")])
    line = _one_error_line(capsys, rc, str(toml), f"'{typo}'", f"engine '{engine}'")
    assert meant is None or f"Did you mean '{meant}'" in line
    assert not (tmp_path / "s" / "stages").exists()


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(st.characters(min_codepoint=1, max_codepoint=0x9f), min_size=1, max_size=6).filter(
    lambda t: any(ord(c) < 0x20 or 0x7f <= ord(c) <= 0x9f for c in t)))
def test_an_unknown_key_with_control_characters_is_shown_escaped(tmp_path_factory, capsys, key):
    """A misspelt key holding a terminal's escape sequence (``"\\u001b[2J"``, clear the screen) or a line
    break was printed as it is, so the terminal ran it; the name is now shown as Python writes it."""
    d = tmp_path_factory.mktemp("ctl")
    toml = write_study(d)
    toml.write_text(toml.read_text().replace("[factorial]\n", f"[factorial]\n{_toml_string(key)} = 3\n"))
    rc = main(["status", str(d)])
    line = _one_error_line(capsys, rc, str(toml), repr(key)[1:-1])
    assert not any(ord(c) < 0x20 or 0x7f <= ord(c) <= 0x9f for c in line), repr(line)


@pytest.mark.parametrize("where", ["stages", "stages/factorial", "curves", "/dev/null", "study.toml/x"])
def test_export_design_out_is_checked_as_every_output_folder(tmp_path, capsys, where):
    """``export-design --out DIR/stages`` wrote design.csv, results.csv and model.json into the study's own
    stages/ (a stage folder to be, or curves/); its --out was the one output folder not checked."""
    from bondcal.study.store import Store

    toml = write_study(tmp_path / "s", engine="")
    toml.write_text(toml.read_text().replace('name = "analytic"', 'name = "external"'))
    assert main(["run", str(toml), "--no-progress"]) == 3  # the screening planned, pending for the external engine
    with Store.open(tmp_path / "s", readonly=True) as store:
        assert store.pending("screening")
    capsys.readouterr()
    out = where if where.startswith("/") else str(tmp_path / "s" / where)
    before = sorted((tmp_path / "s").rglob("*"))
    rc = main(["export-design", str(tmp_path / "s"), "--stage", "screening", "--out", out])
    _one_error_line(capsys, rc, "--out", out)
    assert sorted((tmp_path / "s").rglob("*")) == before


@pytest.mark.parametrize("key, value", [("packing.bond_radius_reference", 1e-300), ("packing.bond_radius_reference", 1e-9)])
def test_a_model_value_no_run_can_take_is_blamed_on_the_model_not_a_factor(tmp_path, key, value):
    """``[model] "packing.bond_radius_reference" = 1e-300`` (every bond 5e292 m wide) was refused as
    ``[factors."bond.normal_stiffness_per_area"] low = 6.4e+09: a bond radius of ...``: the first
    factor's end, which is fine; the line now names [model]."""
    from bondcal.core.errors import ConfigError
    from bondcal.study.config import load
    from bondcal.study.template import write_study as init

    toml = init(tmp_path / "s", "edem")
    toml.write_text(toml.read_text().replace("[model]\n", f'[model]\n"{key}" = {value!r}\n', 1))
    with pytest.raises(ConfigError) as e:
        load(toml)
    assert f"{toml} [model]: " in str(e.value) and "[factors" not in str(e.value) and key in str(e.value), str(e.value)


@pytest.mark.parametrize("folds", ["-1", "0", "1", "31", "1000"])
def test_train_folds_out_of_range_names_the_option(tmp_path, capsys, folds):
    """``train --model auto --folds -1`` said "The 'k' parameter of compare_surrogates must be ...":
    a name the command line does not have."""
    data = tmp_path / "d.csv"
    data.write_text("a,b,y\n" + "".join(f"{i % 5},{i % 3},{i * 0.1}\n" for i in range(30)))
    rc = main(["train", str(data), "--factors", "a,b", "--responses", "y", "--model", "auto", "--folds", folds,
               "--out", str(tmp_path / "m.json")])
    _one_error_line(capsys, rc, "'--folds'", f"Got {folds}")
    assert not (tmp_path / "m.json").exists()


@pytest.mark.parametrize("how", ["same glob", "one file", "a link"])
def test_a_curve_in_two_series_is_refused_naming_both(tmp_path, how):
    """The series profile with the second series' glob copied from the first: both size classes were
    fitted to the same 20 curves without a word (one list of curves refuses a file given twice)."""
    import os

    from bondcal.core.errors import ConfigError
    from bondcal.study.config import load
    from bondcal.study.template import SERIES
    from bondcal.study.template import write_study as init

    toml = init(tmp_path / "s", "series")
    first, second = SERIES[0]["curves"][0], SERIES[1]["curves"][0]
    shared = sorted((tmp_path / "s").glob(first))[3]
    if how == "same glob":
        given = first
    elif how == "one file":
        given = str(shared.relative_to(tmp_path / "s"))
    else:
        os.symlink(shared, tmp_path / "s" / "alias.csv")
        given = "alias.csv"
    toml.write_text(toml.read_text().replace(f'curves = ["{second}"]', f'curves = ["{second}", "{given}"]'))
    with pytest.raises(ConfigError) as e:
        load(toml)
    msg = str(e.value)
    assert str(toml) in msg and SERIES[0]["name"] in msg and SERIES[1]["name"] in msg and "both series" in msg, msg


@pytest.mark.parametrize("center", ["-1", "-7"])
def test_design_bbd_negative_center_is_one_line(capsys, center):
    """``bondcal design bbd --center -1`` was ``ValueError: negative dimensions are not allowed`` from numpy."""
    rc = main(["design", "bbd", "--factor", "X1=1:2", "--factor", "X2=3:4", "--factor", "X3=5:6", "--center", center])
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if ln.strip()]
    assert rc == 2 and captured.out == "" and len(lines) == 1, captured.err
    assert "center" in lines[0] and f"Got {center}" in lines[0], lines


def test_a_misspelt_series_name_key_is_named_with_the_key_meant(tmp_path):
    """``naem = "d3.35"`` in a [[target.series]] table said "'name' must be ... Got None instead.", not
    which key was written."""
    from bondcal.core.errors import ConfigError
    from bondcal.study.config import load
    from bondcal.study.template import SERIES
    from bondcal.study.template import write_study as init

    toml = init(tmp_path / "s", "series")
    toml.write_text(toml.read_text().replace(f'name = "{SERIES[2]["name"]}"', f'naem = "{SERIES[2]["name"]}"'))
    with pytest.raises(ConfigError) as e:
        load(toml)
    assert str(toml) in str(e.value) and "'naem'" in str(e.value) and "Did you mean 'name'" in str(e.value), str(e.value)


@settings(max_examples=15, deadline=None)
@given(st.text(st.characters(blacklist_categories=("Cs",)), max_size=12), st.booleans())
def test_a_study_name_with_a_control_character_is_refused_any_other_kept(name, control):
    """``[study] name = "a\\u0000b\\u001b[31m"`` was accepted and written raw into report.html (a NUL made
    it a binary file) and onto the terminal; a name of any other characters is kept as written."""
    import unicodedata

    from bondcal.core.errors import ConfigError
    from bondcal.study.config import validate

    raw = _raw_study()
    if control:
        name += "\x1b[2J"
    raw["study"]["name"] = name
    if any(unicodedata.category(c) == "Cc" for c in name):
        with pytest.raises(ConfigError) as e:
            validate(raw, "my/study.toml")
        assert "my/study.toml" in str(e.value) and "study.name" in str(e.value) and repr(name) in str(e.value)
    else:
        assert validate(raw, "my/study.toml")["study"]["name"] == name
