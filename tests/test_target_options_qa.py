"""Reader and detector options a lab needs, and hostile values of every ``bondcal target`` option.

Every expected value is derived from the SYNTHETIC curve the test writes, not from the code.
"""

from __future__ import annotations

import numpy as np
import pytest

from bondcal.core.crushing import detect_crushing
from bondcal.experiment import curvegen

# --- a force offset larger than the loading level ------------------------------------------------

@pytest.mark.parametrize("offset", [1.2, 12.0, 40.0])
def test_an_offset_above_the_loading_level_still_counts_travel_from_first_contact(offset):
    """The detector's loading level is 5 noise floors (1 N at 0.2 N of noise): an offset above it
    made the record "loaded" from its first sample, and the travel counted from the record's
    start: 62 um too long on these curves (their approach)."""
    for seed in range(5):
        c = curvegen.tester_curve(np.random.default_rng(seed), noise_N=0.2, clip_at_zero=False)
        cp = detect_crushing(c.displacement_m, c.force_N + offset)
        assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=6e-6)
        assert cp.contact_m == pytest.approx(c.contact_m, abs=6e-6)
        assert cp.load_N == pytest.approx(c.crushing_load_N + offset, abs=1e-9)  # not tared: in the load


def test_an_offset_on_a_record_with_a_short_approach_counts_from_first_contact():
    """The baseline took the median of at least 10 samples in the first third before the loading,
    so a record with fewer than about 30 samples of approach under an offset counted its travel
    from the record's start (10-70 um long on 21 of these 200 random curves). A record
    that starts above the loading level may now take 5; one that starts at 0 N is not affected
    (its start is below the loading level: the same path as before)."""
    moved = []  # the offset moves the point by more than 10 um (a curve's own miss is not the offset's)
    for seed in range(200):
        c = curvegen.random_tester_curve(np.random.default_rng(seed))
        offset = (2.0, 5.0, 10.0)[seed % 3]
        cp, cp0 = detect_crushing(c.displacement_m, c.force_N + offset), detect_crushing(c.displacement_m, c.force_N)
        assert cp.found and cp0.found
        if abs(cp.displacement_m - c.crushing_displacement_m) > max(10e-6, abs(cp0.displacement_m
                                                                             - c.crushing_displacement_m) + 5e-6):
            moved.append(seed)
    assert len(moved) <= 2, moved  # measured: 2 (approaches of 6 and 17 samples); before, 3, and 21 before that


def test_an_offset_above_the_loading_level_with_an_approach_of_8_to_14_samples():
    """An offset above the loading level, 8-14 samples of approach (16-28 um at 2 um a sample):
    the baseline's median took the first third of the samples before the loading, at least 5 of
    them, so it needed 15 samples there, and these records counted their travel from the record's
    start (44 of 80 more than 6 um long). The start checked flat (over the first two thirds before
    the loading) gave the baseline from its first 5 samples: 4 of 80 still long, whose flatness
    fit over 6 noisy samples drifts by more than the limit (the noise's own reach on so few
    samples); their flat part now comes from a change-point fit judged against that reach."""
    long = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        approach = int(rng.integers(8, 15))
        c = curvegen.tester_curve(rng, step_m=2e-6, approach_m=approach * 2e-6, noise_N=0.02, clip_at_zero=False)
        for offset in (2.0, 10.0):
            cp = detect_crushing(c.displacement_m, c.force_N + offset)
            assert cp.load_N == pytest.approx(c.crushing_load_N + offset, abs=1e-9)
            if abs(cp.displacement_m - c.crushing_displacement_m) > 6e-6:
                long.append((seed, offset))
    # measured: 0; 4 (seeds 21 and 37, both offsets) before the start's flat part came from a
    # change-point fit when the line's drift over it failed (crushing.flat_start), 44 before that
    assert not long, long


def test_a_noise_free_offset_plateau_counts_from_its_first_contact():
    x = np.arange(1000) * 1e-6                             # 1 um a sample
    rise = np.clip(x - 200e-6, 0, None)                    # contact at sample 200
    f = 12.0 + 60.0 * (rise / 450e-6) ** 1.5
    f[651:] = 12.0 + 5.0                                   # crushing at 450 um of travel, sample 650
    cp = detect_crushing(x, f)
    # first contact: 0.05 N above the plateau, where 60 (d / 450 um)^1.5 = 0.05
    d_contact = 450e-6 * (0.05 / 60.0) ** (1 / 1.5)
    first = int(np.ceil((200e-6 + d_contact) / 1e-6 - 1e-9))
    assert cp.contact_index == first
    assert cp.displacement_m == pytest.approx(650e-6 - x[first], abs=1e-12)


def test_a_record_starting_at_a_rising_preload_is_not_taken_for_an_offset():
    """A record that starts at a preload rises at once: its travel counts from its start, as the
    generator zeroes it there (the rule above must not move it)."""
    for seed in range(12):
        c = curvegen.tester_curve(np.random.default_rng(seed), approach_m=0.0, preload_N=1.0, noise_N=0.3,
                                  step_m=0.25e-6)
        cp = detect_crushing(c.displacement_m, c.force_N)
        assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=3e-6)


# --- time and force, no displacement: --crosshead-speed -----------------------------------------

def _time_only(path, c, header="Time (s),Force (N)", time_scale=1.0, rows=None):
    """``c`` as a tester recording time only writes it (time in the header's unit, force in N)."""
    t = c.time_s * time_scale
    lines = [header] + [f"{a:.6f},{b:.5f}" for a, b in zip(t, c.force_N)][: rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def slow():
    """0.05 mm/s (the generator's default speed): its travel is 0.05 mm/s x its time, exactly."""
    c = curvegen.tester_curve(np.random.default_rng(21))
    assert np.allclose(c.displacement_m, 0.05e-3 * c.time_s, atol=1e-12)
    return c


def test_a_time_only_file_is_refused_naming_its_time_column_and_the_option(tmp_path, slow, capsys):
    from bondcal.cli import main

    p = _time_only(tmp_path / "ta.csv", slow)
    assert main(["target", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no displacement column found" in err
    assert "time column 1 ('Time (s)')" in err and "--crosshead-speed" in err and "crosshead_speed_m_per_s" in err


@pytest.mark.parametrize("speed, header, scale", [
    ("0.05mm/s", "Time (s),Force (N)", 1.0),
    ("3mm/min", "Time (s),Force (N)", 1.0),
    ("5e-5m/s", "Zeit [ms];Kraft [N]", 1e3),
])
def test_crosshead_speed_makes_the_travel_from_the_time(tmp_path, slow, capsys, speed, header, scale):
    import json

    from bondcal.cli import main

    p = _time_only(tmp_path / "ta.csv", slow, header.replace(";", ","), scale)
    assert main(["target", str(p), "--crosshead-speed", speed, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    # the generator's known point, measured on its recorded travel (0.05 mm/s x time)
    assert d["displacement_m"] == pytest.approx(slow.crushing_displacement_m, abs=5e-6)
    assert d["load_N"] == pytest.approx(slow.crushing_load_N, abs=1e-5)


def test_a_time_column_without_a_unit_needs_time_unit(tmp_path, slow, capsys):
    from bondcal.cli import main

    p = _time_only(tmp_path / "t.csv", slow, "Time,Force (N)", 1e3)  # milliseconds, unlabelled
    assert main(["target", str(p), "--crosshead-speed", "0.05mm/s"]) == 2
    assert "--time-unit" in capsys.readouterr().err
    assert main(["target", str(p), "--crosshead-speed", "0.05mm/s", "--time-unit", "ms", "--json"]) == 0
    import json

    d = json.loads(capsys.readouterr().out)
    assert d["displacement_m"] == pytest.approx(slow.crushing_displacement_m, abs=5e-6)


#: Seconds in one of each unit, written out here (not read from the reader's table).
_SECONDS_IN = {"msec": 1e-3, "MSEC": 1e-3, "millisecond": 1e-3, "ms": 1e-3, "min": 60.0, "mins": 60.0,
               "minutes": 60.0, "Minute": 60.0, "h": 3600.0, "hr": 3600.0, "hours": 3600.0, "seconds": 1.0}


@pytest.mark.parametrize("unit", sorted(_SECONDS_IN))
def test_time_units_as_testers_spell_them_make_the_travel_from_the_time(tmp_path, slow, capsys, unit):
    """``Time (msec)``, ``Time (mins)``, ``--time-unit minutes``, ``--crosshead-speed 3mm/mins``:
    'msec', 'mins', 'minutes', 'hr' were refused as unknown time units (only s, sec, secs, ms, min, h)."""
    import json

    from bondcal.cli import main

    per_s = 1.0 / _SECONDS_IN[unit]
    speed = f"{0.05 / per_s!r}mm/{unit}"  # 0.05 mm/s in that unit
    files = [(_time_only(tmp_path / "name.csv", slow, f"Time ({unit}),Force (N)", per_s), []),
             (_time_only(tmp_path / "row.csv", slow, f"Time,Force\n{unit},N", per_s), []),
             (_time_only(tmp_path / "flag.csv", slow, "Time,Force (N)", per_s), ["--time-unit", unit])]
    for p, extra in files:
        for spd in ("0.05mm/s", speed):
            assert main(["target", str(p), "--crosshead-speed", spd, "--json", *extra]) == 0, (p.name, spd)
            d = json.loads(capsys.readouterr().out)
            assert d["displacement_m"] == pytest.approx(slow.crushing_displacement_m, abs=5e-6), (p.name, spd)
            assert d["load_N"] == pytest.approx(slow.crushing_load_N, abs=1e-5)


@pytest.mark.parametrize("speed, words", [
    ("0.05", "with its unit"), ("0mm/s", "> 0"), ("nanmm/s", "> 0"), ("infmm/s", "> 0"),
    ("1e308m/ms", "> 0"), ("-1mm/s", "> 0"), ("5furlong/s", "unknown unit 'furlong'"), ("", "with its unit"),
])
def test_a_bad_crosshead_speed_is_one_line(tmp_path, slow, capsys, speed, words):
    from bondcal.cli import main

    p = _time_only(tmp_path / "t.csv", slow)
    assert main(["target", str(p), f"--crosshead-speed={speed}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and words in err and "--crosshead-speed" in err


def test_crosshead_speed_refuses_a_time_that_goes_back_and_a_file_with_travel(tmp_path, slow, capsys):
    from bondcal.cli import main

    p = _time_only(tmp_path / "t.csv", slow)
    lines = p.read_text().splitlines()
    lines[41], lines[42] = lines[42], lines[41]  # rows 42 and 43 swapped: the time goes back at row 43
    p.write_text("\n".join(lines) + "\n")
    assert main(["target", str(p), "--crosshead-speed", "0.05mm/s"]) == 2
    err = capsys.readouterr().err.strip()
    assert "t.csv, row 43" in err and "goes back" in err and err.count("\n") == 0
    q = tmp_path / "x.csv"
    q.write_text("Time (s),Extension (mm),Load (N)\n" + "".join(
        f"{a},{b},{f}\n" for a, b, f in zip(slow.time_s, slow.displacement_m * 1e3, slow.force_N)))
    assert main(["target", str(q), "--crosshead-speed", "0.05mm/s"]) == 2
    err = capsys.readouterr().err
    assert "displacement column 2 ('Extension (mm)')" in err and "leave the speed out" in err
    assert main(["target", str(q), "--crosshead-speed", "0.05mm/s", "--displacement-column", "2"]) == 2
    assert "give one of them" in capsys.readouterr().err


def _two_clocks(path, c):
    """``c`` with two time columns: the test's time, and a cycle time running twice as fast from 5 s."""
    path.write_text("Time (s),Cycle time (s),Force (N)\n" + "".join(
        f"{a:.6f},{5 + 2 * a:.6f},{b:.5f}\n" for a, b in zip(c.time_s, c.force_N)), encoding="utf-8")
    return path


def test_several_time_columns_are_named_as_times_and_time_column_picks_one(tmp_path, slow, capsys):
    """Two time columns with --crosshead-speed: the line spoke of the displacement and offered
    --displacement-column, which the speed refuses; --time-column picks the time."""
    import json

    from bondcal.cli import main

    p = _two_clocks(tmp_path / "tt.csv", slow)
    assert main(["target", str(p), "--crosshead-speed", "0.05mm/s"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "look like the time" in err and "--time-column" in err
    assert "displacement" not in err
    for pick, factor in (("1", 1.0), ("Time (s)", 1.0), ("cycle time", 2.0)):
        assert main(["target", str(p), "--crosshead-speed", "0.05mm/s", "--time-column", pick, "--json"]) == 0
        d = json.loads(capsys.readouterr().out)
        # the cycle clock runs twice as fast: the travel from it is twice the recorded one
        assert d["displacement_m"] == pytest.approx(factor * slow.crushing_displacement_m, abs=factor * 5e-6), pick
        assert d["load_N"] == pytest.approx(slow.crushing_load_N, abs=1e-5)


@pytest.mark.parametrize("pick, words", [("4", "--time-column 4 is no column"), ("Zeit", "no column named 'Zeit'"),
                                          ("3", "column 3 ('Force (N)'), which is read as the force")])
def test_a_time_column_that_is_not_there_is_one_line(tmp_path, slow, capsys, pick, words):
    from bondcal.cli import main

    p = _two_clocks(tmp_path / "tt.csv", slow)
    assert main(["target", str(p), "--crosshead-speed", "0.05mm/s", "--time-column", pick]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and words in err and "tt.csv" in err


def test_time_column_in_a_study_is_checked_at_load(tmp_path):
    from bondcal.core.errors import ConfigError
    from bondcal.study import Study
    from bondcal.study.template import write_study

    cfg = write_study(tmp_path / "s", "quick")
    text = cfg.read_text()
    cfg.write_text(text.replace("[target.reader]\n", "[target.reader]\ntime_column = 1\n"))
    assert Study.from_toml(cfg).config["target"]["reader"]["time_column"] == 1
    for bad in ("true", '""', "1.5"):
        cfg.write_text(text.replace("[target.reader]\n", f"[target.reader]\ntime_column = {bad}\n"))
        with pytest.raises(ConfigError, match="time_column"):
            Study.from_toml(cfg)


def test_crosshead_speed_in_a_study(tmp_path, slow, capsys):
    from bondcal.cli import main
    from bondcal.study import Study
    from bondcal.study.template import write_study

    cfg = write_study(tmp_path / "s", "quick")
    tests = cfg.parent / "tests"
    for k in range(3):
        _time_only(tests / f"t{k}.csv", slow)
    text = cfg.read_text().replace('curves = ["tests/Specimen_RawData_*.csv"]', 'curves = ["tests/t*.csv"]')
    for bad in ("0", "-5e-5", "nan", "inf", "1e400", '"0.05mm/s"'):
        cfg.write_text(text.replace("[target.reader]\n", f"[target.reader]\ncrosshead_speed_m_per_s = {bad}\n"))
        assert main(["run", str(cfg), "--until", "targets"]) == 2, bad
        err = capsys.readouterr().err.strip()
        assert "crosshead_speed_m_per_s" in err and err.count("\n") == 0, bad
    cfg.write_text(text.replace("[target.reader]\n", "[target.reader]\ncrosshead_speed_m_per_s = 5e-5\n"))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    got = Study.from_toml(cfg).results("targets")
    assert list(got["crushing_displacement_m"]) == pytest.approx([slow.crushing_displacement_m] * 3, abs=5e-6)


# --- a strain in %, no displacement: --specimen-height -------------------------------------------

_H = 3.98e-3  # the paper's granule: between platens, its diameter is the specimen's height


def _strain_only(path, c, header="Strain (%),Force (N)", height=_H, per=100.0):
    """``c`` as a tester recording a strain (travel over ``height``, times ``per``) writes it."""
    lines = [header] + [f"{x / height * per:.9f},{f:.5f}" for x, f in zip(c.displacement_m, c.force_N)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_a_strain_only_file_is_refused_naming_the_height_option(tmp_path, slow, capsys):
    from bondcal.cli import main

    p = _strain_only(tmp_path / "s.csv", slow)
    assert main(["target", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "strain column 1 ('Strain (%)')" in err and "--specimen-height" in err
    assert main(["target", str(p), "--displacement-unit", "%"]) == 2
    assert "--specimen-height" in capsys.readouterr().err


@pytest.mark.parametrize("height, header, per", [
    ("3.98mm", "Strain (%),Force (N)", 100.0), ("0.00398 m", "Dehnung [mm/mm];Kraft [N]", 1.0),
    (f"{_H / 0.0254!r}in", "Compression (%),Load (N)", 100.0),
])
def test_specimen_height_makes_the_travel_from_the_strain(tmp_path, slow, capsys, height, header, per):
    import json

    from bondcal.cli import main

    p = _strain_only(tmp_path / "s.csv", slow, header.replace(";", ","), per=per)
    assert main(["target", str(p), "--specimen-height", height, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    # the travel is strain x height: the generator's own travel, so its known point
    assert d["displacement_m"] == pytest.approx(slow.crushing_displacement_m, abs=5e-6)
    assert d["load_N"] == pytest.approx(slow.crushing_load_N, abs=1e-5)
    q = tmp_path / "mm.csv"  # the same curve with its travel in mm: the same point
    q.write_text("Extension (mm),Force (N)\n" + "".join(
        f"{x * 1e3:.9f},{f:.5f}\n" for x, f in zip(slow.displacement_m, slow.force_N)))
    assert main(["target", str(q), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["displacement_m"] == pytest.approx(d["displacement_m"], abs=1e-9)


@pytest.mark.parametrize("args, words", [
    (["--specimen-height", "3.98"], "with its unit"), (["--specimen-height", "0mm"], "> 0"),
    (["--specimen-height", "2m"], "(0, 1] m"), (["--specimen-height", "nanmm"], "> 0"),
    (["--specimen-height", "4mm", "--crosshead-speed", "0.05mm/s"], "give one of them"),
    (["--specimen-height", "4mm", "--displacement-unit", "mm"], "known: %"),
])
def test_a_bad_specimen_height_is_one_line(tmp_path, slow, capsys, args, words):
    from bondcal.cli import main

    p = _strain_only(tmp_path / "s.csv", slow)
    assert main(["target", str(p), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and words in err


def test_specimen_height_refuses_a_file_with_a_recorded_travel(tmp_path, slow, capsys):
    from bondcal.cli import main

    q = tmp_path / "x.csv"
    q.write_text("Extension (mm),Strain (%),Load (N)\n" + "".join(
        f"{x * 1e3},{x / _H * 100},{f}\n" for x, f in zip(slow.displacement_m, slow.force_N)))
    assert main(["target", str(q), "--specimen-height", "3.98mm"]) == 2
    err = capsys.readouterr().err
    assert "displacement column 1 ('Extension (mm)')" in err and "leave the height out" in err


def test_specimen_height_in_a_study(tmp_path, slow, capsys):
    from bondcal.cli import main
    from bondcal.study import Study
    from bondcal.study.template import write_study

    cfg = write_study(tmp_path / "s", "quick")
    tests = cfg.parent / "tests"
    for k in range(3):
        _strain_only(tests / f"s{k}.csv", slow)
    text = cfg.read_text().replace('curves = ["tests/Specimen_RawData_*.csv"]', 'curves = ["tests/s*.csv"]')
    for bad in ("0", "-4e-3", "nan", "2.0", '"3.98mm"'):
        cfg.write_text(text.replace("[target.reader]\n", f"[target.reader]\nspecimen_height_m = {bad}\n"))
        assert main(["status", str(cfg)]) == 2, bad  # refused when the config is loaded
        err = capsys.readouterr().err.strip()
        assert "specimen_height_m" in err and err.count("\n") == 0, bad
    cfg.write_text(text)
    assert main(["run", str(cfg), "--until", "targets"]) == 2
    assert "[target.reader] specimen_height_m" in capsys.readouterr().err  # in the study's words
    cfg.write_text(text.replace("[target.reader]\n", f"[target.reader]\nspecimen_height_m = {_H!r}\n"))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    got = Study.from_toml(cfg).results("targets")
    assert list(got["crushing_displacement_m"]) == pytest.approx([slow.crushing_displacement_m] * 3, abs=5e-6)


# --- the decimal mark, given -------------------------------------------------------------------

def _ambiguous_curve(path, sep=";"):
    """Every force cell reads either way ('12,345' or '0'), every travel cell is an integer (um):
    contact at 50 um (1.000 N), crushing at 500 um (61.000 N), so 450 um from first contact."""
    lines = [f"Weg (um){sep}Kraft (N)"]
    for x in range(0, 601):
        f = 0.0 if x < 50 else (1.0 + 60.0 * ((x - 50) / 450) ** 1.5 if x <= 500 else 5.0)
        lines.append(f"{x}{sep}" + ("0" if f == 0 else f"{f:.3f}".replace(".", ",")))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_decimal_reads_a_file_whose_cells_cannot_show_their_mark(tmp_path, capsys):
    import json

    from bondcal.cli import main

    p = _ambiguous_curve(tmp_path / "amb.csv")
    assert main(["target", str(p)]) == 2                           # never guessed
    err = capsys.readouterr().err
    assert "row 52, column 2" in err and "'1,000' is 1.000 if" in err and "--decimal" in err
    assert main(["target", str(p), "--decimal", ",", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["displacement_m"] == pytest.approx(450e-6, abs=1e-12) and d["load_N"] == pytest.approx(61.0, abs=1e-9)
    (c,) = __import__("bondcal.experiment", fromlist=["read_curves"]).read_curves(p, decimal=".")
    assert c.force_N.max() == pytest.approx(61000.0)              # ',' separates thousands, as told


@pytest.mark.parametrize("cell, given", [("2.5", ","), ("2,5", "."), ("1.040,5", "."), ("1,040.5", ",")])
def test_decimal_refuses_a_cell_that_contradicts_it(tmp_path, capsys, cell, given):
    from bondcal.cli import main

    p = _ambiguous_curve(tmp_path / "amb.csv")
    lines = p.read_text().splitlines()
    lines[300] = lines[300].split(";")[0] + ";" + cell              # file row 301
    p.write_text("\n".join(lines) + "\n")
    assert main(["target", str(p), "--decimal", given]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "row 301, column 2" in err and f"'{cell}'" in err and "given as" in err


def test_decimal_in_a_study_and_its_bad_values(tmp_path, capsys):
    from bondcal.cli import main
    from bondcal.study import Study
    from bondcal.study.template import write_study

    cfg = write_study(tmp_path / "s", "quick")
    for k in range(3):
        _ambiguous_curve(cfg.parent / "tests" / f"a{k}.csv")
    text = cfg.read_text().replace('curves = ["tests/Specimen_RawData_*.csv"]', 'curves = ["tests/a*.csv"]')
    for bad in ('";"', '""', "1", '",,"'):
        cfg.write_text(text.replace("[target.reader]\n", f"[target.reader]\ndecimal = {bad}\n"))
        assert main(["run", str(cfg), "--until", "targets"]) == 2, bad
        err = capsys.readouterr().err.strip()
        assert "decimal" in err and err.count("\n") == 0, bad
    cfg.write_text(text.replace("[target.reader]\n", '[target.reader]\ndecimal = ","\n'))
    assert main(["run", str(cfg), "--until", "targets"]) == 0
    got = Study.from_toml(cfg).results("targets")
    assert list(got["crushing_load_N"]) == pytest.approx([61.0] * 3)


def test_a_workbook_number_is_never_read_with_thousands_separators(tmp_path):
    """A number cell of a workbook has no decimal mark of the file's: 1.234 (a float) stayed
    ambiguous (refused) or, beside text cells with decimal commas, became 1234."""
    import openpyxl

    from bondcal.experiment import read_curves

    wb = openpyxl.Workbook()
    ws = wb.active
    ws.append(["Weg (mm)", "Kraft (N)", "Bemerkung"])
    ws.append([1, 1.125, "0,5"])             # a text cell with a decimal comma elsewhere in the file
    for k in range(2, 14):
        ws.append([k, k + 0.125])            # numbers: 2.125, 3.125... ('2.125' as text reads either way)
    wb.save(tmp_path / "w.xlsx")
    (c,) = read_curves(tmp_path / "w.xlsx")
    assert c.force_N.tolist() == [k + 0.125 for k in range(1, 14)]


# --- hostile option values -----------------------------------------------------------------------

FIXTURE = "tests/fixtures/testers/bluehill2_specimen_1.csv"


@pytest.mark.parametrize("args, words", [
    (["--noise-floor", "1e308"], "--noise-floor"),          # overflowed the glitch filter (RuntimeWarning)
    (["--noise-factor", "1e308"], "--noise-factor"),
    (["--contact-threshold", "1e308"], "--contact-threshold"),
    (["--post-peak-window", "1e308", "--features"], "--post-peak-window"),  # printed "within inf um"
    (["--csv", ""], "--csv is empty"),                      # no file was written, silently
    (["--plot", " "], "--plot is empty"),
    (["--encoding", ""], "--encoding is empty"),            # taken as not given
    (["--force-unit", ""], "--force-unit is empty"),
    (["--decimal", ",", "--delimiter", ","], "given as ','"),  # a dot file read through pandas, unchecked
])
def test_hostile_cli_values_are_one_line(capsys, args, words):
    from bondcal.cli import main

    assert main(["target", FIXTURE, *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and words in err and "Warning" not in err


def test_a_sustain_longer_than_any_curve_is_to_its_end(capsys):
    """--sustain-samples 1e20 was a ValueError traceback (numpy's dimension limit); more samples
    than the curve holds means "held to the end", as a sustain of the curve's own length does."""
    import json

    from bondcal.cli import main

    n = len(__import__("bondcal.experiment", fromlist=["read_curves"]).read_curves(FIXTURE)[0])
    out = []
    for m in (str(n), "99999999999999999999"):
        assert main(["target", FIXTURE, "--sustain-samples", m, "--json"]) == 0
        d = json.loads(capsys.readouterr().out)
        out.append((d["displacement_m"], d["load_N"]))
    assert out[0] == out[1]


@pytest.mark.parametrize("kv", ['encoding = ""', 'displacement_unit = ""', 'force_unit = " "', 'layout = ""',
                                'force_column = ""'])
def test_an_empty_reader_key_is_refused_at_config_load(tmp_path, capsys, kv):
    from bondcal.cli import main
    from bondcal.study.template import write_study

    cfg = write_study(tmp_path / "s", "quick")
    cfg.write_text(cfg.read_text().replace("[target.reader]\n", f"[target.reader]\n{kv}\n"))
    assert main(["run", str(cfg), "--until", "targets"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "is empty" in err and kv.split(" =")[0] in err


@pytest.mark.parametrize("start_N, warned", [(12.0, True), (0.0, False)])
def test_a_record_that_rises_from_its_first_sample_is_warned_of(tmp_path, capsys, start_N, warned):
    """A record that starts at 12 N and rises at once (no flat start: the pre-contact offset cannot be
    measured, so neither the offset warning nor --tare applied) printed its crushing point silently,
    its travel counted from the record's start."""
    from bondcal.cli import main

    d = np.linspace(0.0, 0.6, 200)
    f = np.where(d < 0.45, 60.0 * (d / 0.45) ** 1.5, 5.0) + start_N
    (tmp_path / "c.csv").write_text("Displacement (mm),Force (N)\n"
                                    + "".join(f"{a:.4f},{b:.4f}\n" for a, b in zip(d, f)))
    assert main(["target", str(tmp_path / "c.csv")]) == 0
    err = capsys.readouterr().err
    share = f"{start_N / (60.0 + start_N):.0%}"  # of the crushing load, 60 N above the start
    assert ("began in contact" in err and f"starts at {start_N:.0f}." in err and f"({share} of" in err) == warned, err


def test_a_reader_error_in_a_study_names_the_study_keys_not_the_flags(tmp_path, capsys):
    """`bondcal target`'s flags (--displacement-column) meant nothing to a study's user, who wrote
    [target.reader] displacement_column."""
    from bondcal.cli import main

    d = tmp_path / "s"
    assert main(["init", str(d), "--profile", "fast"]) == 0
    p = d / "study.toml"
    p.write_text(p.read_text().replace("[target.reader]\n", "[target.reader]\ndisplacement_column = 3\n"
                                       "force_column = 3\n", 1))
    capsys.readouterr()
    assert main(["run", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--" not in err.replace("--no-progress", ""), err
    assert "[target.reader] displacement_column and [target.reader] force_column" in err


def test_study_words_leaves_a_message_that_names_the_study_key():
    from bondcal.study.stages.targets import study_words

    said = "give --decimal ([target.reader] decimal in a study)"
    assert study_words(said) == said
    assert study_words("raise --noise-factor or --unknown-flag") == \
        "raise [target] noise_factor or --unknown-flag"


@pytest.mark.parametrize("kv, words", [
    ('time_unit = "fortnight"', "'time_unit'"),
    ('displacement_unit = "furlong"', "unknown displacement unit 'furlong'"),
    ('force_unit = "dyn"', "unknown force unit 'dyn'"),
    ('layout = "weird"', "Unknown layout 'weird'"),
    ('encoding = "nope-enc"', "Unknown text encoding 'nope-enc'"),
    ('encoding = "rot13"', "Unknown text encoding 'rot13'"),  # a codec, but not of text
])
def test_a_reader_option_typo_is_refused_when_the_config_is_loaded(tmp_path, capsys, kv, words):
    """They passed `bondcal status` and the config load, and were refused only by the targets stage."""
    from bondcal.cli import main

    d = tmp_path / "s"
    assert main(["init", str(d), "--profile", "fast"]) == 0
    p = d / "study.toml"
    p.write_text(p.read_text().replace("[target.reader]\n", f"[target.reader]\n{kv}\n", 1))
    capsys.readouterr()
    assert main(["status", str(d)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "study.toml [target.reader]: " in err and words in err, err


@pytest.mark.parametrize("level", [-0.5, -2.0, -10.0])
def test_a_tare_step_early_in_the_approach_counts_from_first_contact(level):
    """The first 20 samples of a 100-sample approach read ``level`` more than the rest (the load
    cell tared after the record began): the baseline from the first third of the approach was
    ``level``, first contact was the step back to 0 N, and the travel 80-90 um long. The approach
    changes level by more than the loading level before the loading, which a toe cannot do: the
    level nearer the loading is the baseline."""
    for seed in range(5):
        c = curvegen.tester_curve(np.random.default_rng(seed), noise_N=0.05, approach_m=100e-6, clip_at_zero=False)
        f = c.force_N.copy()
        f[:20] += level
        cp = detect_crushing(c.displacement_m, f)
        assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=6e-6)
        assert cp.load_N == pytest.approx(c.crushing_load_N, abs=1e-9)
