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
