"""``bondcal target`` through the CLI: output, files written, and one-line errors with status 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bondcal.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "coated-fertilizer" / "tests"
FIXTURES = ROOT / "tests" / "fixtures" / "testers"


def test_json_gives_the_targets_and_every_curve(capsys, tmp_path):
    rc = main(["target", str(EXAMPLE), "--json", "--plot", str(tmp_path / "t.png"),
               "--csv", str(tmp_path / "per_curve.csv")])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n"] == 20 and len(d["per_curve"]) == 20
    assert round(d["displacement_m"] * 1e3, 3) == 0.450 and round(d["load_N"], 3) == 58.668
    assert d["ci95_load_N"][0] < d["load_N"] < d["ci95_load_N"][1]
    assert (tmp_path / "t.png").stat().st_size > 0
    assert (tmp_path / "per_curve.csv").read_text().startswith("name,source,crushing_displacement_m")


def test_table_and_options(capsys):
    rc = main(["target", str(FIXTURES / "mts_testsuite.csv"), str(FIXTURES / "trapezium.csv"),
               "--outlier", "none", "--drop-fraction", "0.5", "--contact-threshold", "0.1"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Specimen 4" in out and "試料3" in out and "mean (n = 4)" in out
    assert "drop fraction 0.5, contact threshold 0.1 N" in out


def test_glob_patterns_are_expanded(capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert main(["target", "examples/coated-fertilizer/tests/Specimen_RawData_1?.csv", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n"] == 10 and {r["name"] for r in d["per_curve"]} == {f"Specimen {k}" for k in range(10, 20)}


def test_flags_reach_the_reader(tmp_path, capsys):
    p = tmp_path / "raw.txt"
    p.write_text("0;0\n0,1;10\n0,2;20\n0,3;2\n")
    rc = main(["target", str(p), "--displacement-unit", "mm", "--force-unit", "kN", "--json",
               "--delimiter", ";", "--layout", "plain"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["load_N"] == pytest.approx(20e3) and d["displacement_m"] == pytest.approx(0.1e-3)


@pytest.mark.parametrize("argv, message", [
    (["missing.csv"], "missing.csv: file does not exist."),
    (["nothing_*.csv"], "nothing_*.csv: no file matches this pattern."),
    (["{bad}"], "row 3, column 2 ('Load (N)', the force): 'x' is not a number."),
    (["{bad}", "--drop-fraction", "1.2"], "The '--drop-fraction' parameter of bondcal target must be a float in the range (0, 1). Got 1.2 instead (a fraction: 0.01 is 1 %)."),
    (["{flat}"], "curve 'flat': no crushing point: no drop of 30% after the peak"),
    (["{bad}", "--force-unit", "tonne"], "unknown force unit 'tonne'"),
    (["{bad}", "--force-column", "Kraft"], "no column named 'Kraft' for the force"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("Extension (mm),Load (N)\n0,0\n0.1,x\n0.2,0\n")
    flat = tmp_path / "flat.csv"
    flat.write_text("Extension (mm),Load (N)\n0,0\n0.1,1\n0.2,2\n")
    argv = [a.format(bad=bad, flat=flat) for a in argv]
    assert main(["target", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bondcal target: error: ")
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err


NOISY = ROOT / "tests" / "fixtures" / "noisy"
NOISY_FILES = ["bluehill2_noisy.csv", "bluehill_universal_noisy_kN.csv", "testxpert_noisy_de.txt",
               "european_semicolon_noisy.csv"]


@pytest.mark.parametrize("name", NOISY_FILES)
def test_noisy_tester_exports_give_their_known_crushing_point(name, capsys):
    """Noise clipped at zero before contact and a small pre-drop: the point the curve was made
    with (expected.json, from the generator), not the first noise blip."""
    truth = json.loads((NOISY / "expected.json").read_text())[name]
    assert main(["target", str(NOISY / name), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["per_curve"][0]
    assert row["crushing_displacement_m"] == pytest.approx(truth["crushing_displacement_m"], abs=0.01e-3)
    assert row["crushing_load_N"] == pytest.approx(truth["crushing_load_N"], rel=0.005)
    assert row["noise_floor_N"] == pytest.approx(truth["noise_N"], rel=0.3)


def test_noisy_exports_together_with_toe_compensation_and_plot(capsys, tmp_path):
    files = [str(NOISY / n) for n in NOISY_FILES]
    assert main(["target", *files, "--json", "--outlier", "none"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert plain["n"] == 4 and abs(plain["displacement_m"] - 0.45e-3) < 0.01e-3
    assert abs(plain["load_N"] - 58.3) < 0.5
    png = tmp_path / "noisy.png"
    assert main(["target", *files, "--json", "--toe-compensation", "--plot", str(png)]) == 0
    toe = json.loads(capsys.readouterr().out)
    assert toe["settings"]["toe_compensation"] is True and png.stat().st_size > 0
    for a, b in zip(plain["per_curve"], toe["per_curve"]):  # the toe's travel is left out
        assert b["crushing_displacement_m"] < a["crushing_displacement_m"]
        assert b["origin_m"] > b["contact_m"] and b["crushing_load_N"] == a["crushing_load_N"]


@pytest.mark.parametrize("flag, value, message", [
    ("--noise-factor", "0", "The '--noise-factor' parameter of bondcal target must be a float in the range (0, 1000]"),
    ("--sustain-samples", "0", "The '--sustain-samples' parameter of bondcal target must be an int"),
    ("--noise-floor", "-0.1", "The '--noise-floor' parameter of bondcal target must be a float in the range [0, 1e+07] N"),
])
def test_bad_detector_options_are_one_line_and_exit_2(flag, value, message, capsys):
    assert main(["target", str(NOISY / NOISY_FILES[0]), flag, value]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_two_specimens_in_one_file_are_refused_naming_the_file(tmp_path, capsys):
    one = (NOISY / "european_semicolon_noisy.csv").read_text().splitlines()
    data = [ln for ln in one if ln[:1].isdigit()]
    path = tmp_path / "two_granules.csv"
    path.write_text("\n".join(one + data) + "\n")  # a second specimen appended, travel from 0
    assert main(["target", str(path)]) == 2
    err = capsys.readouterr().err
    assert "two_granules.csv: curve 'Granulat 21': no crushing point: the travel jumps back" in err
    assert "several specimens" in err and err.count("\n") == 1


@pytest.mark.parametrize("flag", ["--csv", "--plot"])
def test_an_output_that_is_an_input_is_refused_and_the_input_kept(flag, tmp_path, capsys):
    """``bondcal target run.csv --csv run.csv`` replaced the measurement with the table."""
    src = (EXAMPLE / "Specimen_RawData_1.csv").read_text()
    run = tmp_path / "run.csv"
    run.write_text(src)
    assert main(["target", str(tmp_path), flag, str(run)]) == 2
    err = capsys.readouterr().err
    assert f"{flag} {run} is one of the curve files read" in err and err.count("\n") == 1
    assert run.read_text() == src


@pytest.mark.parametrize("link", ["hard", "symbolic"])
def test_an_output_that_is_a_link_to_an_input_is_refused_and_the_input_kept(link, tmp_path, capsys):
    """``--csv out.csv`` with out.csv a hard link to a curve file (its own real path) wrote the
    table over the measurement."""
    import os

    src = (EXAMPLE / "Specimen_RawData_1.csv").read_text()
    run = tmp_path / "tests" / "run.csv"
    run.parent.mkdir()
    run.write_text(src)
    out = tmp_path / "out.csv"
    os.link(run, out) if link == "hard" else out.symlink_to(run)
    assert main(["target", str(run.parent), "--csv", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--csv {out} is one of the curve files read" in err and err.count("\n") == 1
    assert run.read_text() == src


def test_a_file_name_with_a_line_break_keeps_the_error_on_one_line(tmp_path, capsys):
    (tmp_path / "a\nb.csv").write_text("Extension (mm),Load (N)\n0,0\n0.1,x\n")
    assert main(["target", str(tmp_path / "*.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a\\nb.csv, row 3, column 2" in err


def test_a_copy_of_a_curve_is_a_warning_naming_both_files(tmp_path, capsys):
    """A second copy of one export (``Specimen_RawData_1 (1).csv``) counted as a second test and
    narrowed the spread without a word; it is now a warning naming the copy and its original."""
    import shutil

    originals = sorted(EXAMPLE.glob("Specimen_RawData_*.csv"))[:3]
    for p in originals:
        shutil.copy(p, tmp_path / p.name)
    copy = tmp_path / (originals[0].stem + " (1).csv")
    shutil.copy(originals[0], copy)
    assert main(["target", str(tmp_path / "*.csv"), "--json"]) == 0
    out = capsys.readouterr()
    warned = [w for w in json.loads(out.out)["warnings"] if "same samples" in w]
    assert len(warned) == 1 and copy.name in warned[0] and originals[0].name in warned[0]
    assert main(["target", *(str(tmp_path / p.name) for p in originals), "--json"]) == 0
    assert not [w for w in json.loads(capsys.readouterr().out)["warnings"] if "same samples" in w]


def test_a_confidence_interval_that_reaches_zero_is_said_to_bound_nothing(capsys):
    """Two repeats: Student's t (12.7 at 1 df) makes the CI of the mean wider than the mean."""
    from scipy import stats

    assert main(["target", str(EXAMPLE), "--json"]) == 0
    per = sorted(json.loads(capsys.readouterr().out)["per_curve"], key=lambda r: r["crushing_load_N"])
    pair = [per[0], per[-1]]
    loads = [r["crushing_load_N"] for r in pair]
    half = stats.t.ppf(0.975, 1) * abs(loads[1] - loads[0]) / 2 ** 0.5 / 2 ** 0.5
    assert sum(loads) / 2 - half <= 0  # the pair's CI reaches below 0 N, computed here
    files = [str(EXAMPLE / f"{Path(r['source']).name}") for r in pair]
    assert main(["target", *files]) == 0
    assert "reaches 0 or below" in capsys.readouterr().out
    assert main(["target", str(EXAMPLE)]) == 0  # 20 repeats: the CI bounds the mean
    assert "reaches 0 or below" not in capsys.readouterr().out


@pytest.mark.parametrize("features", [False, True])
def test_a_post_peak_window_without_features_is_one_warning(capsys, features):
    """`target --post-peak-window 1e-4` without --features changed nothing, without a word; now it
    is one warning line. With --features the window changes the output and nothing is said."""
    files = [str(p) for p in sorted(EXAMPLE.glob("*.csv"))[:3]]
    argv = ["target", *files, "--json", *(["--features"] if features else [])]
    assert main(argv) == 0
    plain = capsys.readouterr().out
    assert main(argv + ["--post-peak-window", "1e-4"]) == 0
    out, err = capsys.readouterr()
    said = [ln for ln in err.splitlines() if "--post-peak-window" in ln]
    if out == plain:
        assert said == ["bondcal target: warning: --post-peak-window is used with --features only (ignored)."]
    else:
        assert said == []
    assert (out == plain) is not features
