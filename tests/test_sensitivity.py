"""The feature x factor sensitivity table: known effects recovered, and a study through the CLI."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.core.errors import ConfigError
from bondcal.inference.sensitivity import MIN_EFFECT, sensitivity_table

from study_helpers import write_study

BOX = {"a": (1.0, 4.0), "b": (10.0, 20.0), "c": (-1.0, 1.0)}


def _runs(n, seed):
    """Points spread over BOX and their coded values (geometric for a and b, linear for c)."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0, 1, (n, 3))
    pts = [{"a": 1.0 * 4.0 ** zi[0], "b": 10.0 * 2.0 ** zi[1], "c": -1 + 2 * zi[2]} for zi in z]
    return pts, z, rng


def test_geometric_coding_gives_the_log_ratio_of_the_box():
    pts, _, _ = _runs(12, 0)
    feats = [{"y": p["a"] * p["b"] ** 2} for p in pts]  # ln y = ln a + 2 ln b
    eff = sensitivity_table(pts, feats, BOX).effects.set_index("factor")["effect"]
    assert eff["a"] == pytest.approx(math.log(4.0)) and eff["b"] == pytest.approx(2 * math.log(2.0))
    assert abs(eff["c"]) < 1e-9


@settings(max_examples=20, deadline=None)
@given(effects=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), seed=st.integers(0, 2**16),
       noise=st.floats(0.005, 0.1))
def test_known_effects_are_recovered_with_their_noise(effects, seed, noise):
    pts, z, rng = _runs(60, seed)
    y = np.exp(0.3 + z @ np.array(effects) + rng.normal(0, noise, len(pts)))
    t = sensitivity_table(pts, [{"y": v} for v in y], BOX)
    assert t.features.iloc[0]["noise"] == pytest.approx(noise, rel=0.5)
    eff = t.effects.set_index("factor")
    se = noise / np.sqrt(len(pts) * z.var(axis=0))  # about: z is nearly uncorrelated
    for j, (k, b) in enumerate(zip("abc", effects)):
        assert abs(eff.at[k, "effect"] - b) < 6 * se[j]
        if abs(b) > max(3 * noise, 3 * MIN_EFFECT):  # well above the noise and the floor
            assert eff.at[k, "moves"] and eff.at[k, "p_value"] < 1e-3


def test_an_effect_below_the_floor_moves_nothing_however_significant():
    pts, z, rng = _runs(60, 1)
    y = np.exp(0.5 * MIN_EFFECT * z[:, 0] + rng.normal(0, 1e-5, 60))
    eff = sensitivity_table(pts, [{"y": v} for v in y], BOX).effects.set_index("factor")
    assert eff.at["a", "p_value"] < 1e-6 and not eff.at["a", "moves"]


def test_unmoved_and_beyond_the_crushing_point():
    pts, z, rng = _runs(40, 7)
    u = np.exp(-7.7 + 0.5 * z[:, 0] + rng.normal(0, 0.01, 40))
    f = np.exp(4.0 + 0.8 * z[:, 1] + rng.normal(0, 0.01, 40))
    feats = [{"crushing_displacement_m": ui, "crushing_load_N": fi, "stiffness": fi / ui,
              "shape": fi / ui * np.exp(0.3 * zi[2] + e), "flat": 0.65}
             for ui, fi, zi, e in zip(u, f, z, rng.normal(0, 0.01, 40))]
    t = sensitivity_table(pts, feats, BOX)
    s = t.features.set_index("feature")
    assert s.at["stiffness", "moved_by"] == "a;b" and s.at["stiffness", "beyond_crushing_by"] == ""
    assert s.at["stiffness", "r2_from_crushing"] == pytest.approx(1.0)
    assert s.at["shape", "beyond_crushing_by"] == "c"  # c moves it at a fixed crushing point
    assert t.unmoved() == ["flat"]
    assert set(t.to_csv_frame().columns) >= {"feature", "factor", "effect", "p_value", "r2", "noise"}


@pytest.mark.parametrize("points, feats, match", [
    ([{"a": 1.0, "b": 10.0}] * 6, [{"y": 1.0}] * 6, "factor c"),
    ([{"a": 1.0, "b": 10.0, "c": 0.0}] * 4, [{"y": 1.0}] * 4, "too few"),
    ([{"a": 1.0, "b": 10.0, "c": 0.0}] * 6, [{"y": 1.0}] * 5, "6 points but 5"),
])
def test_bad_input_is_one_line(points, feats, match):
    with pytest.raises(ConfigError, match=match):
        sensitivity_table(points, feats, BOX)


def test_a_study_through_the_cli(tmp_path, capsys):
    """Analytic engine: its power laws are recovered, and its curve (F = 0.1 N + (F_c - 0.1 N) (u/u_c)^1.5,
    then a straight fall to 35 % over 0.15 u_c) makes every other feature a function of the crushing point."""
    study = write_study(tmp_path / "s", extra='[screening]\ndesign = "lhs"\nruns = 30')
    assert main(["run", str(study), "--until", "screening", "--no-progress"]) == 0
    capsys.readouterr()
    store = tmp_path / "s" / "store.sqlite"
    before = store.read_bytes()
    out_csv = tmp_path / "sens.csv"
    assert main(["sensitivity", str(tmp_path / "s"), "--csv", str(out_csv)]) == 0
    text = capsys.readouterr().out
    assert store.read_bytes() == before  # only read
    assert "over 30 runs" in text and "not the stored response" not in text
    t = pd.read_csv(out_csv, keep_default_na=False)
    eff = t.set_index(["feature", "factor"])
    # the engine's exponent of the load in the bond radius is 2.146 (docs of engines/analytic.py)
    assert float(eff.at[("crushing_load_N", "bond.radius"), "effect"]) == pytest.approx(2.146 * math.log(1.5), rel=0.05)
    per = t.drop_duplicates("feature").set_index("feature")
    for name in ("secant_stiffness_25_N_per_m", "secant_stiffness_75_N_per_m", "work_to_crushing_J",
                 "post_peak_drop"):
        assert per.at[name, "moved_by"] != "" and per.at[name, "beyond_crushing_by"] == ""
        assert float(per.at[name, "r2_from_crushing"]) > 0.95
    assert main(["sensitivity", str(tmp_path / "s"), "--stage", "screening"]) == 0
    assert capsys.readouterr().out == text  # every stored run is the screening's
    assert main(["sensitivity", str(tmp_path / "s"), "--stage", "nonsense"]) == 2
    err = capsys.readouterr().err
    assert "'nonsense'" in err and "screening" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, words", [
    (["sensitivity", "{d}/nope"], ["nope"]),
    (["sensitivity", "{d}"], ["no store", "bondcal run"]),
    (["sensitivity", "{d}", "--alpha", "2"], ["--alpha"]),
])
def test_bad_cli_input_is_one_line_exit_2(argv, words, tmp_path, capsys):
    write_study(tmp_path / "s")
    assert main([a.format(d=tmp_path / "s") for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and all(w in err for w in words), err


def test_an_ensembles_features_are_its_packings_mean_not_its_first_curve(tmp_path, capsys):
    """A packing ensemble's run stores one packing's curve and the mean features over its packings
    (dem/compression.py): the table reads the mean, as the calibration does. Here the analytic
    study's runs are marked as 2-packing ensembles whose stored mean secant stiffness is its curve's
    times a known power of the bond radius; the table finds that power."""
    import json
    import sqlite3

    study = write_study(tmp_path / "s", extra='[screening]\ndesign = "lhs"\nruns = 30')
    assert main(["run", str(study), "--until", "screening", "--no-progress"]) == 0
    assert main(["sensitivity", str(tmp_path / "s"), "--csv", str(tmp_path / "curve.csv")]) == 0
    con = sqlite3.connect(tmp_path / "s" / "store.sqlite")
    rows = con.execute("SELECT run_key, point, diagnostics FROM runs").fetchall()
    k50 = pd.read_csv(tmp_path / "curve.csv").set_index(["feature", "factor"])
    for key, point, diag in rows:  # the mean over "packings": the curve's features x (r / 0.2 mm)^3
        from bondcal.core.features import FEATURE_NAMES, curve_features
        from bondcal.study.store import Store

        with Store.open(tmp_path / "s", readonly=True) as store:
            r = store.result(key, curves=True)
        ft = curve_features(r.travel_m, r.force_top_N, contact_threshold_N=0.05)
        scale = (json.loads(point)["bond.radius"] / 0.2e-3) ** 3
        d = {**json.loads(diag or "{}"), "ensemble_size": 2,
             "features": {n: ft[n] * (scale if n == "secant_stiffness_50_N_per_m" else 1.0) for n in FEATURE_NAMES}}
        con.execute("UPDATE runs SET diagnostics=? WHERE run_key=?", (json.dumps(d), key))
    con.commit()
    con.close()
    capsys.readouterr()
    assert main(["sensitivity", str(tmp_path / "s"), "--csv", str(tmp_path / "mean.csv")]) == 0
    mean = pd.read_csv(tmp_path / "mean.csv").set_index(["feature", "factor"])
    at = ("secant_stiffness_50_N_per_m", "bond.radius")
    assert float(mean.at[at, "effect"]) == pytest.approx(float(k50.at[at, "effect"]) + 3 * math.log(1.5), rel=1e-6)
    other = ("work_to_crushing_J", "bond.radius")
    assert float(mean.at[other, "effect"]) == pytest.approx(float(k50.at[other, "effect"]), rel=1e-9)


def test_runs_whose_curve_files_are_gone_are_left_out_not_the_whole_table(tmp_path, capsys):
    """Some NPZ files of curves/ deleted: one missing file stopped the table (a StoreError line);
    the runs with their curve still make it, and the others are counted as left out."""
    study = write_study(tmp_path / "s", extra='[screening]\ndesign = "lhs"\nruns = 30')
    assert main(["run", str(study), "--until", "screening", "--no-progress"]) == 0
    gone = sorted((tmp_path / "s" / "curves").glob("*.npz"))[:5]
    for f in gone:
        f.unlink()
    capsys.readouterr()
    assert main(["sensitivity", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    assert "over 25 runs" in out and "5 left out (curve file missing or unreadable in curves/, first " in out
    for f in (tmp_path / "s" / "curves").glob("*.npz"):
        f.unlink()
    assert main(["sensitivity", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "30 curve file missing or unreadable" in err and len(err.strip().splitlines()) == 1


def test_max_runs_reads_only_the_sample_and_gives_the_table_of_those_runs(tmp_path, capsys):
    """``--max-runs N`` (the report's table at scale): the first N ok runs by run key make the table,
    and no other run's curve is read; the table is the one of every run when only those N have
    their curve file, and the failed runs are counted from their status."""
    import shutil
    import sqlite3

    study = write_study(tmp_path / "s", extra='[screening]\ndesign = "lhs"\nruns = 30')
    assert main(["run", str(study), "--until", "screening", "--no-progress"]) == 0
    with sqlite3.connect(tmp_path / "s" / "store.sqlite") as db:
        keys = sorted(k for (k,) in db.execute("SELECT run_key FROM runs WHERE status = 'ok'"))
        failed = keys.pop(3)  # a failed run among the first by key: not read, not in the sample
        db.execute("UPDATE runs SET status = 'failed', crushing_displacement_m = NULL, crushing_load_N = NULL "
                   "WHERE run_key = ?", (failed,))
    d2 = tmp_path / "only"
    shutil.copytree(tmp_path / "s", d2)
    for f in (d2 / "curves").glob("*.npz"):  # only the sample's curves are left in the copy
        if f.stem not in keys[:10]:
            f.unlink()
    capsys.readouterr()
    assert main(["sensitivity", str(tmp_path / "s"), "--max-runs", "10", "--csv", str(tmp_path / "a.csv")]) == 0
    out = capsys.readouterr().out
    assert "over 10 runs" in out and "1 left out (not ok)" in out and f"{len(keys) - 10} left out (not read" in out
    assert main(["sensitivity", str(d2), "--max-runs", "10", "--csv", str(tmp_path / "b.csv")]) == 0
    assert "missing or unreadable" not in capsys.readouterr().out  # the others' curves were never opened
    assert main(["sensitivity", str(d2), "--csv", str(tmp_path / "c.csv")]) == 0
    assert "over 10 runs" in capsys.readouterr().out  # every run that has its curve: the sample
    a, b, c = (pd.read_csv(tmp_path / f"{n}.csv") for n in "abc")
    pd.testing.assert_frame_equal(a, b)
    pd.testing.assert_frame_equal(a[["feature", "factor"]], c[["feature", "factor"]])
    np.testing.assert_allclose(a["effect"], c["effect"], rtol=1e-9, atol=1e-12)  # the same runs, another order
    assert main(["sensitivity", str(tmp_path / "s"), "--max-runs", "0"]) == 2
    err = capsys.readouterr().err
    assert "--max-runs" in err and len(err.strip().splitlines()) == 1


@settings(max_examples=30, deadline=None)
@given(st.integers(5, 40), st.integers(0, 10_000), st.booleans())
def test_a_table_of_the_runs_gives_the_table_its_rows_as_dicts_give(n, seed, gaps):
    """study_sensitivity hands the runs over as two tables (a column per number, not a dict per run:
    1.8 kB resident a run of 100,000); the sensitivity table is the same, number for number."""
    pts, z, rng = _runs(n, seed)
    feats = [{"crushing_displacement_m": 4e-4 * 1.2 ** zi[0], "crushing_load_N": 50.0 * 1.5 ** zi[1],
              "y": math.nan if gaps and i % 3 == 0 else float(np.exp(zi[2] + rng.normal(0, 0.1))), "flat": 2.0}
             for i, zi in enumerate(z)]
    want = sensitivity_table(pts, feats, BOX)
    got = sensitivity_table(pd.DataFrame(pts), pd.DataFrame(feats), BOX)
    pd.testing.assert_frame_equal(got.effects, want.effects)
    pd.testing.assert_frame_equal(got.features, want.features)


def test_a_table_of_runs_without_a_factors_column_is_one_line():
    with pytest.raises(ConfigError, match="no column for the factor c"):
        sensitivity_table(pd.DataFrame([{"a": 1.0, "b": 10.0}] * 6), pd.DataFrame([{"y": 1.0}] * 6), BOX)
