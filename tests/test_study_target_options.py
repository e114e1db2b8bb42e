"""The [target] table passes the crushing detector's options to the targets stage."""

from __future__ import annotations

from bondcal.cli import main
from bondcal.study import Study
from bondcal.study.template import write_study


def _targets(tmp_path, name, edit=None):
    cfg = write_study(tmp_path / name, "quick")
    if edit:
        cfg.write_text(cfg.read_text().replace(*edit))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    return Study.from_toml(cfg).results("targets")


def test_toe_compensation_reaches_the_targets_stage(tmp_path):
    plain = _targets(tmp_path, "plain")
    toe = _targets(tmp_path, "toe", ("toe_compensation = false", "toe_compensation = true"))
    assert len(plain) == len(toe) == 20
    # the same peaks, measured from another origin
    assert (plain["crushing_load_N"] == toe["crushing_load_N"]).all()
    assert not (plain["crushing_displacement_m"] == toe["crushing_displacement_m"]).all()


def test_a_bad_detector_option_is_one_line(tmp_path, capsys):
    cfg = write_study(tmp_path / "bad", "quick")
    cfg.write_text(cfg.read_text().replace("sustain_samples = 3", "sustain_samples = 0"))
    assert main(["run", str(cfg), "--until", "targets"]) == 2
    err = capsys.readouterr().err.strip()
    assert "sustain_samples" in err and err.count("\n") == 0


def test_curves_take_wildcard_folders_and_folders_in_natural_order(tmp_path):
    """As ``bondcal target`` takes them: a wildcard folder part (it matched no file) and a folder
    (it 'did not exist'), in natural order (``_2`` before ``_10``, ``run2/`` before ``run10/``)."""
    from pathlib import Path

    cfg = write_study(tmp_path / "s", "quick")
    tests = cfg.parent / "tests"
    for k in range(1, 21):
        sub = tests / ("run2" if k <= 10 else "run10")
        sub.mkdir(exist_ok=True)
        (tests / f"Specimen_RawData_{k}.csv").rename(sub / f"Specimen_RawData_{k}.csv")
    text = cfg.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("curves = "))
    cfg.write_text(text.replace(line, 'curves = ["tests/*/Specimen_RawData_*.csv"]'))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    got = Study.from_toml(cfg).results("targets")
    assert [Path(s).relative_to("tests").as_posix() for s in got["source"]] == (  # the study folder's
        [f"run2/Specimen_RawData_{k}.csv" for k in range(1, 11)]
        + [f"run10/Specimen_RawData_{k}.csv" for k in range(11, 21)])
    cfg.write_text(text.replace(line, 'curves = ["tests/run10"]'))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    got = Study.from_toml(cfg).results("targets")
    assert [Path(s).name for s in got["source"]] == [f"Specimen_RawData_{k}.csv" for k in range(11, 21)]
    cfg.write_text(text.replace(line, 'curves = ["tests/run*"]'))  # folders matched: their files
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    assert len(Study.from_toml(cfg).results("targets")) == 20


def test_a_curve_path_with_brackets_that_exists_is_a_name_not_a_pattern(tmp_path):
    """``tests [2024]/Specimen_RawData_1.csv`` matched no file: '[2024]' read as a glob class."""
    cfg = write_study(tmp_path / "s", "quick")
    tests = cfg.parent / "tests"
    (cfg.parent / "tests [2024]").mkdir()
    for k in (1, 2, 3):
        (tests / f"Specimen_RawData_{k}.csv").rename(cfg.parent / "tests [2024]" / f"Specimen_RawData_{k}.csv")
    text = cfg.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("curves = "))
    cfg.write_text(text.replace(line, 'curves = ["tests [2024]/Specimen_RawData_1.csv", "tests [2024]/Specimen_RawData_2.csv"]'))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    assert len(Study.from_toml(cfg).results("targets")) == 2


def test_curves_in_mm_read_as_metres_are_refused_against_the_granule(tmp_path, capsys):
    """0.45 mm read as 0.45 m passes the 1 m bound of the targets stage, but not the granule's
    3.98 mm height: refused naming the file, the curve, the value and granule.diameter."""
    cfg = write_study(tmp_path / "m", "quick")
    cfg.write_text(cfg.read_text().replace("[target.reader]", '[target.reader]\ndisplacement_unit = "m"'))
    assert main(["run", str(cfg), "--until", "targets"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "Specimen_RawData_1.csv" in err[-1] and "granule.diameter = 3.98 mm" in err[-1]
    assert "displacement_unit" in err[-1]
    assert sum("warning" in ln or "implausibly large" in ln for ln in err) == 4  # 3 and a count, not 20


def test_stored_targets_are_checked_against_a_model_changed_later(tmp_path):
    from dataclasses import replace

    import pytest

    from bondcal.core.errors import ConfigError
    from bondcal.study.files import StageFolder
    from bondcal.study.stages.targets import STAGE

    cfg = write_study(tmp_path / "s", "quick")
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    study = Study.from_toml(cfg)
    outcome = STAGE.load(StageFolder(cfg.parent, "targets"))
    STAGE.check(study.config, outcome)  # 0.45 mm on 3.98 mm: fine
    small = replace(study.config, model={**study.config.model, "granule.diameter": 0.4e-3})
    with pytest.raises(ConfigError, match=r"not smaller than the granule's height, granule.diameter = 0.4 mm"):
        STAGE.check(small, outcome)


def test_tare_key_reaches_the_targets_stage(tmp_path):
    plain = _targets(tmp_path, "plain")
    tared = _targets(tmp_path, "tared", ("tare = false", "tare = true"))
    # the example curves are tared already: the subtracted baselines are noise, a few mN
    assert (abs(tared["offset_N"]) < 0.05).all()
    assert (abs(plain["crushing_load_N"] - tared["crushing_load_N"] - tared["offset_N"]) < 1e-9).all()


def _lab2_copy(src, dst):
    """``src`` (Bluehill, mm and N) as another lab exports it: semicolons, decimal commas, the
    force in gram-force, and no units in the header (they must come from the reader options)."""
    import csv

    rows = list(csv.reader(src.read_text().splitlines()))
    k = next(i for i, r in enumerate(rows) if r[:1] == ["(s)"])
    out = ["Time;Extension;Load"]
    for t, x, f in rows[k + 1:]:
        gf = float(f) / 9.80665e-3  # the definition of the gram-force
        out.append(";".join(v.replace(".", ",") for v in (t, x, repr(gf))))
    dst.write_text("\n".join(out) + "\n")


def test_a_curves_entry_as_a_table_reads_its_files_with_its_own_reader_options(tmp_path, capsys):
    """One ``[target] curves`` list whose files need different reader options: a table entry
    ``{ files = ..., force_unit = "gf", ... }`` beside plain globs. Only one ``[target.reader]``
    applied to all the files (the gram-force file read as newtons, or refused as having no unit)."""
    import pandas as pd

    cfg = write_study(tmp_path / "s", "quick")
    text = cfg.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("curves = "))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    before = Study.from_toml(cfg).results("targets")

    tests, lab2 = cfg.parent / "tests", cfg.parent / "lab2"
    lab2.mkdir()
    for k in range(11, 21):
        _lab2_copy(tests / f"Specimen_RawData_{k}.csv", lab2 / f"Specimen_RawData_{k}.csv")
        (tests / f"Specimen_RawData_{k}.csv").unlink()
    entry = '{ files = "lab2/*.csv", force_unit = "gf", displacement_unit = "mm", delimiter = ";", decimal = "," }'
    cfg.write_text(text.replace(line, f'curves = ["tests", {entry}]'))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    after = Study.from_toml(cfg).results("targets")
    assert len(after) == 20
    pd.testing.assert_series_equal(after["crushing_displacement_m"], before["crushing_displacement_m"],
                                   rtol=1e-9, atol=1e-12)
    pd.testing.assert_series_equal(after["crushing_load_N"], before["crushing_load_N"], rtol=1e-9)
    assert list(after["source"][10:]) == [f"lab2/Specimen_RawData_{k}.csv" for k in range(11, 21)]
    capsys.readouterr()  # that run's warning: half the files are still init's example curves

    for bad, words in (('{ files = "lab2/*.csv", forceunit = "gf" }', "study.toml [target.curves[2]]"),
                       ('{ force_unit = "gf" }', "study.toml [target.curves[2]]: 'files'"),
                       ('{ files = "lab2/*.csv", force_unit = "furlong" }', "study.toml [target.curves[2]]"),
                       ('{ files = ["tests/Specimen_RawData_1.csv"] }', "Specimen_RawData_1.csv: given twice")):
        cfg.write_text(text.replace(line, f'curves = ["tests", {bad}]'))
        assert main(["run", str(cfg), "--until", "targets"]) == 2, bad
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and words in err, err
        assert "forceunit" in err or "furlong" in err or "files" in err or "twice" in err


def test_a_series_curves_entry_as_a_table_takes_its_options_over_the_series_reader(tmp_path):
    import pytest

    from bondcal.core.errors import ConfigError

    assert main(["init", str(tmp_path / "s"), "--profile", "series"]) == 0
    cfg = tmp_path / "s" / "study.toml"
    text = cfg.read_text()
    old = 'curves = ["tests/d3.35/Specimen_RawData_*.csv"]'
    assert old in text
    entry = '{ files = "tests/d3.35/Specimen_RawData_[2-9].csv", force_unit = "kN" }'
    cfg.write_text(text.replace(old, f'curves = ["tests/d3.35/Specimen_RawData_1*.csv", {entry}]\n'
                                     f'reader = {{ decimal = "." }}'))
    groups = Study.from_toml(cfg).config.series[0].config.curve_groups()
    assert [len(p) for p, _ in groups] == [11, 8]
    assert groups[0][1] == {"decimal": "."} and groups[1][1] == {"decimal": ".", "force_unit": "kN"}
    cfg.write_text(text.replace(old, f'curves = [{entry.replace("force_unit", "forceunit")}]'))
    with pytest.raises(ConfigError, match=r"'forceunit' in .*study.toml \[target.series\] d3.35 \[curves\[1\]\]"):
        Study.from_toml(cfg)
