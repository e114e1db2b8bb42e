"""Sequential calibration and parameter uncertainty in the study, as a user runs them: through the
CLI, on the analytic (closed-form) engine.

``[calibration] method = "sequential"``: every proposal a stored run, resumable, the same points on
any executor, batches exported and imported for the external engine; the paper's stages "not used";
the posterior's intervals printed and reported; a target outside the box ends with the
out-of-reach line and exit status 4; bad settings are one line and exit 2.
"""

from __future__ import annotations

import csv
import json
import re
import sqlite3
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bondcal.cli import main
from bondcal.columns import RESPONSE_NAMES
from bondcal.core.parameters import resolve
from bondcal.engines.analytic import AnalyticEngine
from bondcal.study.stages.sequential import ENSEMBLE_SD

from study_helpers import write_study

SEQUENTIAL = '[calibration]\nmethod = "sequential"\n[sequential]\nbatch_size = 2\n'
PAPER_STAGES = ("screening", "ascent", "factorial", "surrogate", "inverse", "verification")


def _sequential(d: Path, extra: str = "", engine: str = "") -> Path:
    return write_study(d, engine=engine, extra=SEQUENTIAL + extra)


def _points(d: Path, stage: str = "sequential") -> list[tuple[str, str]]:
    """(run id, point JSON) of the stage's plan, in run order."""
    con = sqlite3.connect(d / "store.sqlite")
    try:
        return con.execute("SELECT p.run_id, r.point FROM plan p JOIN runs r USING (run_key) WHERE p.stage=? "
                           "ORDER BY p.run", (stage,)).fetchall()
    finally:
        con.close()


def _attempts(d: Path) -> list[int]:
    con = sqlite3.connect(d / "store.sqlite")
    try:
        return [a for (a,) in con.execute("SELECT attempts FROM runs")]
    finally:
        con.close()


@pytest.fixture(scope="module")
def done(tmp_path_factory) -> tuple[Path, int, str]:
    """A sequential study run to the end through the CLI: its folder, exit status and output."""
    import io
    from contextlib import redirect_stdout

    d = tmp_path_factory.mktemp("seq") / "study"
    buf = io.StringIO()
    with redirect_stdout(buf), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # every warning a user would see on the terminal
        rc = main(["run", str(_sequential(d)), "--no-progress"])
    WARNED[:] = [f"{w.filename}:{w.lineno}: {w.category.__name__}: {w.message}" for w in caught]
    return d, rc, buf.getvalue()


WARNED: list[str] = []  # the warnings of the `done` study


def test_a_sequential_study_warns_nothing(done):
    # emcee's autocorrelation estimate divided by a stuck walker's zero variance on every study
    assert not WARNED, WARNED


# ------------------------------------------------------------------------------ the method ------
def test_a_sequential_study_reaches_the_tolerance_and_prints_the_intervals(done):
    d, rc, out = done
    assert rc == 0
    stop = json.loads((d / "stages/sequential/stop.json").read_text())
    best = json.loads((d / "stages/sequential/best.json").read_text())
    runs = pd.read_csv(d / "stages/sequential/results.csv")
    assert stop["reason"] == "tolerance" and best["rel_error_weighted"] <= 0.01
    assert len(runs) == stop["runs"] <= 25 and (runs["status"] == "ok").all()
    assert runs["batch"].tolist()[: stop["n_init"]] == [1] * stop["n_init"]  # the start, then batches of 2
    assert all(n <= 2 for n in stop["batches"][1:])
    assert best["rel_error_weighted"] == pytest.approx(runs["rel_error_weighted"].min())
    iv = pd.read_csv(d / "stages/uncertainty/intervals.csv").set_index("factor")
    assert list(iv.index) == list(best["parameters"])  # the five factors of [factors]
    for k, v in best["parameters"].items():  # each printed with its interval and what the test says
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(f"{k} ="))
        assert line.strip().startswith(f"{k} = {v:.6g}")
        assert f"95 % interval [{iv.loc[k, 'ci95_low']:.4g}, {iv.loc[k, 'ci95_high']:.4g}]" in line
        assert iv.loc[k, "status"] in line
    assert (iv["ci95_low"] < iv["ci95_high"]).all()
    assert set(iv["status"]) <= {"pinned down", "weakly constrained", "not identified"}
    # nothing of the paper's workflow was simulated or written
    assert {p for p, _ in _points(d)} == set(runs["run_id"])
    assert not any((d / "stages" / s).exists() for s in PAPER_STAGES)


def test_status_and_report_show_the_paper_stages_not_used(done, capsys):
    d, _, _ = done
    capsys.readouterr()
    assert main(["status", str(d)]) == 0
    rows = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()[2:] if ln.strip()}
    for s in PAPER_STAGES:
        assert "not used" in rows[s], rows[s]
    for s in ("targets", "sequential", "uncertainty", "report"):
        assert rows[s].split()[1] == "done"
    html = (d / "report/report.html").read_text(encoding="utf-8")
    secs = dict(re.findall(r'<section id="([a-z]+)" data-complete="(true|false)"', html))
    assert all(v == "true" for v in secs.values()), secs
    for s in ("screening", "ascent", "factorial", "surrogate", "inverse"):
        body = html.split(f'<section id="{s}"', 1)[1].split("</section>", 1)[0]
        assert "Not used" in body and "sequential" in body
    unc = html.split('<section id="uncertainty"', 1)[1].split("</section>", 1)[0]
    for part in ('id="fig-convergence"', 'id="fig-corner"', 'id="table-parameter_intervals"',
                 'id="table-parameter_correlation"'):
        assert part in unc
    iv = pd.read_csv(d / "stages/uncertainty/intervals.csv")
    for sentence in iv["sentence"]:  # the identifiability sentences, in words
        assert sentence.replace("'", "&#x27;") in html
    table = pd.read_csv(d / "report/tables/calibrated_parameters.csv")
    assert {"ci95_low", "ci95_high", "status"} <= set(table.columns) and table["ci95_low"].notna().all()
    conv = pd.read_csv(d / "stages/uncertainty/convergence.csv")
    runs = pd.read_csv(d / "stages/sequential/results.csv")
    np.testing.assert_allclose(conv["best_rel_error_weighted"], np.fmin.accumulate(runs["rel_error_weighted"]))
    assert "within the tolerance" in html.split('<section id="summary"', 1)[1].split("</section>", 1)[0]


#: EDEM Creator's fields of the Hertz-Mindlin with Bonding model and the unit its users type each in
#: (the paper's Table 2 gives X5, the bonded disk radius, in mm).
EDEM_FIELDS = {"bond.normal_stiffness_per_area": ("Normal Stiffness per unit Area", "N/m^3", 1.0),
               "bond.shear_stiffness_per_area": ("Shear Stiffness per unit Area", "N/m^3", 1.0),
               "bond.critical_normal_stress": ("Critical Normal Stress", "Pa", 1.0),
               "bond.critical_shear_stress": ("Critical Shear Stress", "Pa", 1.0),
               "bond.radius": ("Bonded Disk Radius", "mm", 1e3)}


def test_the_calibrated_set_says_which_edem_field_each_value_goes_to_in_edems_unit(done):
    """A user taking the calibrated set to EDEM found SI keys only (bond.radius in m, where EDEM's
    Bonded Disk Radius is typed in mm): each row now names its EDEM field and its value there."""
    d, _, _ = done
    best = json.loads((d / "stages/sequential/best.json").read_text())["parameters"]
    table = pd.read_csv(d / "report/tables/calibrated_parameters.csv", keep_default_na=False).set_index("key")
    assert set(best) == set(EDEM_FIELDS)
    for key, (field, unit, scale) in EDEM_FIELDS.items():
        row = table.loc[key]
        assert (row["edem_field"], row["edem_unit"]) == (field, unit)
        assert float(row["edem_value"]) == pytest.approx(best[key] * scale, rel=1e-9)
    html = (d / "report/report.html").read_text(encoding="utf-8")
    assert "Bonded Disk Scale" in html.split('<section id="calibrated"', 1)[1].split("</section>", 1)[0]


def test_the_same_study_gives_the_same_report_files(done):
    from bondcal.report import build_report

    d, _, _ = done
    build_report(d)
    files = sorted(p for p in (d / "report").rglob("*") if p.suffix in (".csv", ".png", ".svg"))
    first = {p: p.read_bytes() for p in files}
    (d / "report" / "figures" / "inputs.json").unlink()  # every figure drawn again, none kept (figcache)
    build_report(d)
    assert {"convergence.png", "corner.svg", "parameter_intervals.csv"} <= {p.name for p in files}
    assert [p.name for p in files if p.read_bytes() != first[p]] == []


def test_an_interrupted_study_proposes_the_same_points(done, tmp_path, monkeypatch):
    d0, _, _ = done
    from bondcal.study.campaign import Campaigns

    calls = {"n": 0}
    real = Campaigns.__call__

    def interrupted(self, stage, points):
        calls["n"] += 1
        if calls["n"] == 2:  # the start is stored; Ctrl-C with the first proposal half simulated
            real(self, stage, points[:-1])
            raise KeyboardInterrupt
        return real(self, stage, points)

    d = tmp_path / "study"
    p = _sequential(d)
    monkeypatch.setattr(Campaigns, "__call__", interrupted)
    assert main(["run", str(p), "--no-progress"]) == 130
    monkeypatch.setattr(Campaigns, "__call__", real)
    assert main(["run", str(p), "--no-progress", "--until", "uncertainty"]) == 0  # the report proposes nothing
    assert _points(d) == _points(d0)  # the same proposals, in the same order
    assert set(_attempts(d)) == {1}  # nothing simulated twice


def test_dask_and_one_worker_store_the_same_runs(done, tmp_path):
    d0, _, _ = done
    d = tmp_path / "study"
    assert main(["run", str(_sequential(d)), "--no-progress", "--executor", "dask", "--workers", "2",
                 "--until", "sequential"]) == 0
    assert _points(d) == _points(d0)
    a = pd.read_csv(d / "stages/sequential/results.csv")
    b = pd.read_csv(d0 / "stages/sequential/results.csv")
    pd.testing.assert_frame_equal(a.drop(columns="wall_s"), b.drop(columns="wall_s"))


def test_the_external_engine_gets_each_batch_exported_and_imported(done, tmp_path, capsys):
    """Exit 3 at each new batch; after import-results the next `bondcal run` proposes the next one."""
    d0, _, _ = done
    d = tmp_path / "study"
    p = _sequential(d)
    p.write_text(p.read_text().replace('name = "analytic"', 'name = "external"'))
    engine, model, rounds = AnalyticEngine(), resolve({}), 0
    while (rc := main(["run", str(p), "--no-progress", "--until", "uncertainty"])) == 3:  # the report imports nothing
        rounds += 1
        assert main(["export-design", str(d), "--stage", "sequential"]) == 0
        rows = list(csv.reader((d / "external/sequential/design.csv").open()))
        header, units, body = rows[0], rows[1], rows[2:]
        scale = {"mm": 1e-3}
        points = [{k: float(v) * scale.get(u, 1.0) for k, u, v in zip(header[1:], units[1:], r[1:])} for r in body]
        res = engine.evaluate(model, points)
        table = d / f"batch{rounds}.csv"
        table.write_text("run_id,crushing_displacement,crushing_load\nunit,m,N\n" + "".join(
            f"{r[0]},{x.crushing_displacement_m!r},{x.crushing_load_N!r}\n" for r, x in zip(body, res)))
        assert main(["import-results", str(d), str(table)]) == 0
        assert rounds < 20
    assert rc == 0 and rounds == len(json.loads((d0 / "stages/sequential/stop.json").read_text())["batches"])
    capsys.readouterr()
    got = pd.read_csv(d / "stages/sequential/results.csv")
    want = pd.read_csv(d0 / "stages/sequential/results.csv")
    np.testing.assert_allclose(got[list(RESPONSE_NAMES)], want[list(RESPONSE_NAMES)], rtol=1e-12)


# ----------------------------------------------------------------------------- out of reach -----
def test_a_target_outside_the_box_ends_with_the_out_of_reach_line(tmp_path, capsys):
    p = _sequential(tmp_path / "s", extra="max_runs = 14\n")
    p.write_text(p.read_text().replace("crushing_load_N = 58.668", "crushing_load_N = 600.0"))
    capsys.readouterr()
    assert main(["run", str(p), "--no-progress", "--until", "uncertainty"]) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bondcal run: the target is out of reach (exit status 4)")
    assert "crushing_load_N cannot be reached inside the box" in err[0]
    info = json.loads((tmp_path / "s/stages/uncertainty/uncertainty.json").read_text())
    diag = info["diagnosis"]
    # the load's largest effect is the bond radius (the analytic engine's power law), raised out of the box
    assert (diag["response"], diag["factor"], diag["direction"]) == ("crushing_load_N", "bond.radius", "raise")
    assert "raising bond.radius (X5) above its upper bound" in err[0]
    assert json.loads((tmp_path / "s/stages/sequential/stop.json").read_text())["reason"] in ("budget", "stalled")
    # running again changes nothing and says the same
    assert main(["run", str(p), "--no-progress", "--until", "uncertainty"]) == 4
    assert capsys.readouterr().err.strip() == err[0]
    # the report's summary says it in words
    assert main(["report", str(tmp_path / "s")]) == 0
    html = (tmp_path / "s/report/report.html").read_text(encoding="utf-8")
    summary = html.split('<section id="summary"', 1)[1].split("</section>", 1)[0]
    assert "Out of reach" in summary and "crushing_load_N cannot be reached inside the box" in summary


def test_the_paper_workflow_says_when_its_calibrated_set_misses_the_tolerance(tmp_path, capsys):
    p = write_study(tmp_path / "p", extra="[calibration]\ntolerance = 0.02\n")
    p.write_text(p.read_text().replace("crushing_load_N = 58.668", "crushing_load_N = 600.0"))
    capsys.readouterr()
    assert main(["run", str(p), "--no-progress", "--until", "uncertainty"]) == 4
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "> tolerance 2 %" in err and "crushing_load_N cannot be reached" in err
    info = json.loads((tmp_path / "p/stages/uncertainty/uncertainty.json").read_text())
    levels = pd.read_csv(tmp_path / "p/stages/factorial/levels.csv")
    assert set(info["box"]) == set(levels["factor"])  # the box the inverse searched: the factorial's


# ------------------------------------------------------------------------------ bad input -------
@pytest.mark.parametrize("extra,match", [
    ("[calibration]\ntolerance = 0\n", "calibration.tolerance"),
    ("[calibration]\ntolerance = -0.01\n", "calibration.tolerance"),
    ('[calibration]\nmethod = "sequential"\n[sequential]\nmax_runs = 6\n', "sequential.max_runs"),
    ('[calibration]\nmethod = "sequential"\n[sequential]\nn_init = 12\nmax_runs = 11\n', "sequential.max_runs"),
    ('[calibration]\nmethod = "sequential"\n[model]\n"packing.ensemble" = 0\n', "packing.ensemble"),
    ('[calibration]\nmethod = "sequentail"\n', "calibration.method"),
])
def test_bad_settings_are_one_line_and_exit_2(tmp_path, capsys, extra, match):
    p = write_study(tmp_path / "b", extra=extra)
    capsys.readouterr()
    assert main(["run", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and match in err and str(p) in err
    assert not (tmp_path / "b/store.sqlite").exists()  # refused before anything ran


# ---------------------------------------------------------------- the fast profile, ensembles ----
def test_init_fast_writes_a_sequential_study_in_the_paper_box(tmp_path, capsys):
    from bondcal.study.config import load
    from bondcal.study.template import EDEM_MODEL, PAPER_FACTORS

    assert main(["init", str(tmp_path / "f"), "--profile", "fast"]) == 0
    c = load(tmp_path / "f")
    assert c["calibration"]["method"] == "sequential" and c["calibration"]["tolerance"] == 0.01
    assert c["sequential"]["max_runs"] == 40 and c["sequential"]["stall_runs"] == 0 and c.engine_name == "builtin"
    assert c.factors == {k: pytest.approx(v) for k, v in PAPER_FACTORS.items()}
    assert c.model_overrides == EDEM_MODEL and len(c.curve_paths()) == 20


def test_the_posterior_takes_the_packing_spread_of_the_ensemble(done):
    """The ensemble's s.d. (stored per run by the built-in engine) widens the intervals."""
    from bondcal.study.files import StageFolder
    from bondcal.study.stages.targets import TargetsOutcome
    from bondcal.study.stages.uncertainty import assess

    d, _, _ = done
    runs = pd.read_csv(d / "stages/sequential/results.csv")
    best = json.loads((d / "stages/sequential/best.json").read_text())
    targets = TargetsOutcome.load(StageFolder(d, "targets"))
    box = {k: tuple(v) for k, v in json.loads((d / "stages/uncertainty/uncertainty.json").read_text())["box"].items()}
    kw = {"weights": [0.5, 0.5], "tolerance": 0.01, "seed": 3}
    spread = [{"ensemble_size": 3, "ensemble_n_ok": 3, ENSEMBLE_SD["crushing_displacement_m"]: 0.1 * y1,
               ENSEMBLE_SD["crushing_load_N"]: 0.1 * y2}
              for y1, y2 in runs[list(RESPONSE_NAMES)].to_numpy()]
    plain = assess("sequential", box, {}, runs, [("sequential", runs)], targets, best, **kw)
    ens = assess("sequential", box, {}, runs, [("sequential", runs)], targets, best, diagnostics=spread, **kw)
    used = ens.info["posterior"]
    assert used["n_packings"] == 3 and used["packing_rel_sd"]["crushing_load_N"] == pytest.approx(0.1)
    assert plain.info["posterior"]["packing_rel_sd"] == {}
    width = lambda o: o.intervals.set_index("factor")["width_fraction"]  # noqa: E731
    assert width(ens)["bond.radius"] > width(plain)["bond.radius"]


# ------------------------------------------------------------------------- bondcal invert ------
def test_invert_intervals_from_the_models_training_runs(tmp_path, capsys):
    from scipy.stats import qmc

    from bondcal.surrogate import make_surrogate, save_surrogate

    box = {"bond.critical_shear_stress": (8e5, 1.2e6), "bond.radius": (0.16e-3, 0.24e-3)}
    U = qmc.LatinHypercube(d=2, seed=1).random(20)
    X = np.array([lo + u * (hi - lo) for u, (lo, hi) in zip(U.T, box.values())]).T
    res = AnalyticEngine().evaluate(resolve({}), [dict(zip(box, x)) for x in X])
    Y = np.array([[r.crushing_displacement_m, r.crushing_load_N] for r in res])
    model = make_surrogate("rsm").fit(X, Y, factor_names=list(box), response_names=list(RESPONSE_NAMES))
    path = tmp_path / "model.json"
    save_surrogate(model, path)
    truth = {"bond.critical_shear_stress": 1.0e6, "bond.radius": 0.2e-3}
    y = AnalyticEngine().evaluate(resolve({}), [truth])[0]
    args = ["invert", str(path), "--target", f"crushing_displacement_m={y.crushing_displacement_m!r}",
            "--target", f"crushing_load_N={y.crushing_load_N!r}", "--candidates", "1"]
    capsys.readouterr()
    assert main([*args, "--json", "--intervals", "--target-sd", "crushing_load_N=1.5", "--repeats", "20"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["intervals"]) == set(box)
    for k, iv in doc["intervals"].items():
        lo, hi = iv["ci95"]
        assert box[k][0] <= lo < hi <= box[k][1] and iv["status"] in ("pinned down", "weakly constrained",
                                                                      "not identified")
    r = doc["intervals"]["bond.radius"]["ci95"]
    assert r[0] <= truth["bond.radius"] <= r[1]
    assert main([*args, "--intervals"]) == 0
    assert "95 % intervals (posterior from the model's 20 training runs):" in capsys.readouterr().out
    for bad in (["--intervals", "--fix", "bond.radius=2e-4"], ["--target-sd", "crushing_load_N=1"],
                ["--intervals", "--target-sd", "crushing_load=1"], ["--intervals", "--repeats", "0"]):
        assert main([*args, *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("bondcal invert: error:") and "\n" not in err


def test_a_budget_spent_before_a_reachable_target_says_more_runs_should_get_there(tmp_path, capsys):
    p = _sequential(tmp_path / "s", extra="max_runs = 10\n")  # the start design alone
    capsys.readouterr()
    rc = main(["run", str(p), "--no-progress", "--until", "uncertainty"])
    info = json.loads((tmp_path / "s/stages/uncertainty/uncertainty.json").read_text())
    assert info["calibrated_error"] > 0.01 and rc == 4  # (the start design alone misses 1 % here)
    err = capsys.readouterr().err.strip()
    assert info["diagnosis"]["reachable_in_model"]
    assert err.startswith("bondcal run: the target is not reached within the tolerance (exit status 4)")
    assert "looks reachable" in err and "\n" not in err


@pytest.mark.slow
def test_builtin_engine_ensemble_spread_reaches_the_stage_and_the_posterior(tmp_path, capsys):
    """The built-in engine on 2 packings: its stored s.d. is a column of the runs and the posterior's
    packing spread (3 runs of 2 coarse packings of about 30 spheres, a few seconds)."""
    d = tmp_path / "b"
    d.mkdir()
    (d / "study.toml").write_text(
        '[study]\nseed = 1\n[target]\ncrushing_displacement_m = 0.45e-3\ncrushing_load_N = 5.0\n'
        '[factors."bond.critical_shear_stress"]\nlow = 8e5\nhigh = 1.2e6\n'
        '[factors."bond.radius"]\nlow = 0.16e-3\nhigh = 0.24e-3\n'
        '[model]\n"packing.ensemble" = 2\n"packing.sphere_radius" = 0.5e-3\n[calibration]\nmethod = "sequential"\n'
        '[sequential]\nn_init = 2\nmax_runs = 3\nbatch_size = 1\n[engine]\nname = "builtin"\n')
    rc = main(["run", str(d / "study.toml"), "--no-progress", "--until", "uncertainty"])
    assert rc in (0, 4)
    runs = pd.read_csv(d / "stages/sequential/results.csv")
    assert len(runs) == 3 and (runs["status"] == "ok").all()
    for col in ENSEMBLE_SD.values():
        assert (runs[col] > 0).all()
    used = json.loads((d / "stages/uncertainty/uncertainty.json").read_text())["posterior"]
    assert used["ok"] and used["n_packings"] == 2
    rel = runs["ensemble_sd_load_N"] / runs["crushing_load_N"]
    assert used["packing_rel_sd"]["crushing_load_N"] == pytest.approx(float(np.median(rel)), rel=1e-6)


def test_a_stored_run_within_the_tolerance_is_the_calibrated_set_and_never_exit_4(tmp_path, capsys):
    # the target is the responses of one of the study's own screening runs (a point inside the box)
    p = write_study(tmp_path / "p", extra="[calibration]\ntolerance = 1e-9\n")
    assert main(["run", str(p), "--no-progress", "--until", "screening"]) == 0
    run = pd.read_csv(tmp_path / "p/stages/screening/results.csv").iloc[5]
    text = p.read_text().replace("crushing_displacement_m = 0.45e-3",
                                 f"crushing_displacement_m = {float(run['crushing_displacement_m'])!r}")
    p.write_text(text.replace("crushing_load_N = 58.668", f"crushing_load_N = {float(run['crushing_load_N'])!r}"))
    capsys.readouterr()
    # no candidate of the surrogate is within 1e-9, the stored run is: it is the calibrated set
    assert main(["run", str(p), "--no-progress", "--until", "uncertainty"]) == 0
    out = capsys.readouterr()
    assert "out of reach" not in out.err and "not reached" not in out.err
    best = json.loads((tmp_path / "p/stages/verification/best.json").read_text())
    assert (best["source"], best["run_id"], best["candidate"]) == ("screening", run["run_id"], None)
    assert best["rel_error_weighted"] <= 1e-9 and "closer to the target in DEM" in best["reason"]
    ver = pd.read_csv(tmp_path / "p/stages/verification/results.csv")
    assert (ver["rel_error_weighted"] > 1e-9).all()  # every candidate missed it
    info = json.loads((tmp_path / "p/stages/uncertainty/uncertainty.json").read_text())
    assert info["within_tolerance"] is True
    # the report names the winner and why
    assert main(["report", str(tmp_path / "p")]) == 0
    html = (tmp_path / "p/report/report.html").read_text(encoding="utf-8")
    assert f"screening run {run['run_id']}" in html


def test_the_paper_workflow_says_before_the_factorial_that_the_target_lies_outside_the_box(tmp_path, capsys):
    p = write_study(tmp_path / "o", extra="[calibration]\ntolerance = 0.02\n")
    text = p.read_text().replace("crushing_load_N = 58.668", "crushing_load_N = 600.0")
    # the path may leave the box in the bond radius only, up to 0.27 mm
    limits = "".join(f'"{k}" = [{lo}, {hi}]\n' for k, lo, hi in (
        ("bond.normal_stiffness_per_area", 6.4e9, 9.6e9), ("bond.shear_stiffness_per_area", 1.28e10, 1.92e10),
        ("bond.critical_normal_stress", 4e5, 6e5), ("bond.critical_shear_stress", 8e5, 1.2e6),
        ("bond.radius", 0.05e-3, 0.27e-3)))
    text = text.replace("[ascent]\n", '[ascent]\nmethod = "target"\n').replace(
        '[ascent.base]\n"bond.radius" = 0.18e-3\n', "[ascent.limits]\n" + limits)
    p.write_text(text)
    capsys.readouterr()
    assert main(["run", str(p), "--no-progress", "--until", "uncertainty"]) == 4
    err = capsys.readouterr().err.strip().splitlines()
    # first, from the ascent (before the factorial): where the screening models meet the target
    assert err[0].startswith("bondcal: stage 'ascent': the screening models meet the targets outside the "
                             "screening box, at ") and "bond.radius (X5)" in err[0]
    events = [json.loads(x) for x in (tmp_path / "o/log.jsonl").read_text().splitlines()]
    told = next(i for i, e in enumerate(events) if e.get("told"))
    assert told < next(i for i, e in enumerate(events) if e.get("stage") == "factorial")
    # last, the out-of-reach line, of the box the user gave: the bond-radius limit of the ascent
    assert len(err) == 2 and err[1].startswith("bondcal run: the target is out of reach (exit status 4)")
    assert "crushing_load_N cannot be reached" in err[1] and "above its upper bound 0.27 mm" in err[1]
    steps = pd.read_csv(tmp_path / "o/stages/ascent/steps.csv")
    assert steps["bond.radius"].max() == pytest.approx(0.27e-3)  # walked out of the box to the limit


@pytest.mark.parametrize("tolerance,rounds", [(1e-12, 3), (0.5, 1)])
def test_verification_goes_on_in_rounds_while_no_point_is_within_the_tolerance(tmp_path, tolerance, rounds):
    p = write_study(tmp_path / "r", extra=f"[calibration]\ntolerance = {tolerance}\n"
                                          "[verification]\ncandidates = 2\nrounds = 3\n")
    assert main(["run", str(p), "--no-progress", "--until", "verification"]) == 0
    ver = pd.read_csv(tmp_path / "r/stages/verification/results.csv")
    # round 1: the surrogate's 2 best candidates; then 2 GP proposals a round; 1e-12 is never met, 0.5 at once
    assert ver["round"].tolist() == [r for r in range(1, rounds + 1) for _ in range(2)]
    assert ver["candidate"].tolist() == list(range(1, 2 * rounds + 1))  # each point its own number
    cands = pd.read_csv(tmp_path / "r/stages/inverse/candidates.csv")
    facs = [c for c in cands.columns if c.startswith("bond.")]
    assert ver.loc[0, facs].to_numpy(float) == pytest.approx(cands.loc[0, facs].to_numpy(float))
    for i in range(2, 2 * rounds):  # the later points are new, with the GP's predictions
        assert not any(np.allclose(ver.loc[i, facs].to_numpy(float), c) for c in cands[facs].to_numpy(float))
        assert np.isfinite(ver.loc[i, ["predicted_crushing_displacement_m", "predicted_crushing_load_N"]]
                           .to_numpy(float)).all()


def test_the_ensemble_spread_is_read_from_the_diagnostics_once_and_gives_the_log_variance():
    from bondcal.study.ensemble import EnsembleSpread

    diags = [{"ensemble_size": 3, "ensemble_n_ok": 2, ENSEMBLE_SD["crushing_displacement_m"]: 2e-5,
              ENSEMBLE_SD["crushing_load_N"]: 0.5},
             {},  # not finished, or no ensemble
             {"ensemble_size": 3, "ensemble_n_ok": 3, ENSEMBLE_SD["crushing_load_N"]: None}]
    read = []
    spread = EnsembleSpread.read(lambda keys: read.append(keys) or diags, ["a", "b", "c"])
    assert read == [["a", "b", "c"]] and spread.any and spread.n.tolist() == [2, 1, 3]
    Y = np.array([[4e-4, 5.0], [4e-4, 5.0], [4e-4, 5.0]])
    lv = spread.log_var(Y)
    assert lv[0] == pytest.approx([(2e-5 / 4e-4) ** 2 / 2, (0.5 / 5.0) ** 2 / 2]) and (lv[1:] == 0).all()
    cols = spread.columns()
    assert list(cols) == list(ENSEMBLE_SD.values()) and np.isnan(cols["ensemble_sd_load_N"][1:]).all()


def test_one_tester_curve_counts_as_a_value_in_the_likelihood():
    """One usable curve has no s.d.: its spread is the tolerance x the value, as for targets given
    as values, not 0 (which left only the packing spread in the intervals)."""
    from bondcal.experiment import compute_targets
    from bondcal.experiment.readers import Curve
    from bondcal.study.stages.targets import TargetsOutcome
    from bondcal.study.stages.uncertainty import target_spreads

    x = np.linspace(0.0, 0.8e-3, 400)
    f = np.where(x < 0.45e-3, 60.0 * (x / 0.45e-3) ** 1.5, 60.0 * np.exp(-(x - 0.45e-3) * 3e4))
    res = compute_targets([Curve("one", "one.csv", x, f)])
    tgt = TargetsOutcome({"crushing_displacement_m": res.displacement_m, "crushing_load_N": res.load_N},
                         "curves", n_curves=1, detail=res)
    sp = target_spreads(tgt, 0.01)
    for k, v in tgt.values.items():
        assert sp[k].n == 1 and sp[k].sd == pytest.approx(0.01 * v)
    two = compute_targets([Curve("a", "a.csv", x, f), Curve("b", "b.csv", x * 1.02, f * 0.97)])
    tgt2 = TargetsOutcome({"crushing_displacement_m": two.displacement_m, "crushing_load_N": two.load_N},
                          "curves", n_curves=2, detail=two)
    sp2 = target_spreads(tgt2, 0.01)
    assert sp2["crushing_load_N"].n == 2 and sp2["crushing_load_N"].sd == pytest.approx(two.std_load_N)


def test_a_study_on_one_tester_curve_reports_every_section(tmp_path, capsys):
    """One curve: no s.d. or CI; the run, the CLI table and every report section still work, and
    a table an earlier report wrote that this one does not is removed (no stale numbers)."""
    x = np.linspace(0.0, 0.8e-3, 400)
    f = np.where(x < 0.45e-3, 60.0 * (x / 0.45e-3) ** 1.5, 60.0 * np.exp(-(x - 0.45e-3) * 3e4))
    d = tmp_path / "study"
    p = _sequential(d)
    (d / "one.csv").write_text("Displacement (mm),Force (N)\n"
                               + "\n".join(f"{a * 1e3:.5f},{b:.4f}" for a, b in zip(x, f)) + "\n")
    text = p.read_text().replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668\n",
                                 'curves = ["one.csv"]\n')
    assert 'curves = ["one.csv"]' in text
    p.write_text(text)
    assert main(["target", str(d / "one.csv")]) == 0
    out = capsys.readouterr().out
    assert "n/a" in out and "1 usable curve" in out and "nan" not in out
    (d / "report" / "tables").mkdir(parents=True)
    (d / "report" / "tables" / "old_table.csv").write_text("a,b\n1,2\n")
    assert main(["run", str(p), "--no-progress"]) == 0
    html = (d / "report" / "report.html").read_text()
    assert 'data-complete="false"' not in html and "failed:" not in html
    assert not (d / "report" / "tables" / "old_table.csv").exists()
    tab = pd.read_csv(d / "report" / "tables" / "targets.csv").set_index("statistic")
    assert tab.loc["mean (target)", "crushing_load_N"] == pytest.approx(60.0, rel=0.01)
    assert np.isnan(tab.loc["standard deviation", "crushing_load_N"])
