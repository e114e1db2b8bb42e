"""The study report: sections, tables, figures, robustness (missing stages, corrupt files, other
store versions, atomic writes) and the CLI. No DEM: the study folder is written here from the
closed-form analytic engine through the real store, stage files as docs/layout.md lists them.
"""

from __future__ import annotations

import io
import itertools
import json
import re
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from bondcal.cli import main
from bondcal.core.errors import BondcalError
from bondcal.core.parameters import PAPER_FACTORS, resolve
from bondcal.doe.anova import screening_anova
from bondcal.engines.analytic import AnalyticEngine
from bondcal.experiment import compute_targets, read_curves
from bondcal.report import SECTION_IDS, build_report
from bondcal.report.tables import COLUMNS, Table, format_cell
from bondcal.study.files import StageFolder
from bondcal.study.stages.targets import TargetsOutcome
from bondcal.study.store import Store, settings_hash
from bondcal.surrogate.psobp import PSOBPRegressor
from bondcal.surrogate.serialize import save_surrogate

from paths import PAPER_TABLES

RESP = ["crushing_displacement_m", "crushing_load_N"]
TARGET = {"crushing_displacement_m": 0.450e-3, "crushing_load_N": 58.668}
X = PAPER_FACTORS
EXAMPLE_CURVES = Path(__file__).resolve().parents[1] / "examples" / "coated-fertilizer" / "tests"
STAGE_ORDER = ("targets", "screening", "ascent", "factorial", "surrogate", "inverse", "verification", "uncertainty")
FACTORS = "".join(f'[factors."{k}"]\nlow = {lo!r}\nhigh = {hi!r}\n' for k, lo, hi in (
    (X["X1"], 6.4e9, 9.6e9), (X["X2"], 1.28e10, 1.92e10), (X["X3"], 4e5, 6e5), (X["X4"], 8e5, 1.2e6),
    (X["X5"], 0.16e-3, 0.24e-3))) + "\n"


# ---------------------------------------------------------------------------------------------
# a synthetic study folder (analytic engine, real store, stage files per docs/layout.md)
# ---------------------------------------------------------------------------------------------
def _pb12() -> np.ndarray:
    """Plackett-Burman 12-run matrix (generator cycled, last row all minus)."""
    gen = np.array([1, 1, -1, 1, 1, 1, -1, -1, -1, 1, -1])
    rows = [np.roll(gen, i) for i in range(11)] + [-np.ones(11, int)]
    return np.array(rows)


def _rel(y: pd.DataFrame, target: dict) -> pd.DataFrame:
    e1 = (y["crushing_displacement_m"] - target["crushing_displacement_m"]).abs() / target["crushing_displacement_m"]
    e2 = (y["crushing_load_N"] - target["crushing_load_N"]).abs() / target["crushing_load_N"]
    return pd.DataFrame({"rel_error_crushing_displacement": e1, "rel_error_crushing_load": e2,
                         "rel_error_weighted": 0.5 * e1 + 0.5 * e2})


def make_study(root: Path, upto: str = "uncertainty", failure_rate: float = 0.0) -> Path:
    """Write a study folder whose stages up to ``upto`` are done (``failure_rate``: failed runs)."""
    root.mkdir(parents=True, exist_ok=True)
    stages = STAGE_ORDER[: STAGE_ORDER.index(upto) + 1]
    (root / "study.toml").write_text(
        '[study]\nname = "synthetic fertilizer"\nprofile = "quick"\nseed = 1\n\n'
        '[target]\ncurves = ["tests/*.csv"]\ndrop_fraction = 0.3\n\n' + FACTORS +
        '[engine]\nname = "analytic"\n', encoding="utf-8")
    eng = AnalyticEngine(failure_rate=failure_rate)
    model = resolve({})
    sh = settings_hash(eng.settings_key(model), model)
    log = []
    stdir = root / "stages"
    tgt = dict(TARGET)

    def event(ev, stage, **kw):
        log.append({"time": f"2026-12-13T10:{len(log):02d}:00+00:00", "event": ev, "stage": stage, **kw})

    def decide(stage, decision, value, reason):
        d = {"stage": stage, "decision": decision, "value": value, "automatic": True, "reason": reason}
        (stdir / stage / "decision.json").write_text(json.dumps(d), encoding="utf-8")
        event("decision", stage, decision=decision, value=value, automatic=True, reason=reason)

    with Store.open(root) as store:
        def campaign(stage, points):
            planned = store.plan(stage, points, sh, settings=eng.settings_key(model))
            store.record([(p.run_key, r) for p, r in zip(planned, eng.evaluate(model, points))])
            return store.runs(stage)

        for stage in stages:
            (stdir / stage).mkdir(parents=True, exist_ok=True)
            event("stage-start", stage)
            if stage == "targets":
                (root / "tests").mkdir(exist_ok=True)
                for f in sorted(EXAMPLE_CURVES.glob("*.csv"))[:8]:
                    shutil.copy(f, root / "tests" / f.name)
                curves = read_curves(sorted((root / "tests").glob("*.csv")))
                res = compute_targets(curves)
                tgt = {RESP[0]: res.displacement_m, RESP[1]: res.load_N}
                TargetsOutcome(dict(tgt), "curves", std={RESP[0]: res.std_displacement_m, RESP[1]: res.std_load_N},
                               ci95={RESP[0]: list(res.ci95_displacement_m), RESP[1]: list(res.ci95_load_N)},
                               n_curves=res.n, files=[f"tests/{Path(c.source).name}" for c in curves], detail=res,
                               curves=curves).save(StageFolder(root, stage))
            elif stage == "screening":
                pb = _pb12()
                lo = {X["X1"]: 6.4e9, X["X2"]: 1.28e10, X["X3"]: 4e5, X["X4"]: 8e5, X["X5"]: 0.16e-3}
                hi = {X["X1"]: 9.6e9, X["X2"]: 1.92e10, X["X3"]: 6e5, X["X4"]: 1.2e6, X["X5"]: 0.24e-3}
                keys = list(lo)
                pts = [{k: (hi[k] if s > 0 else lo[k]) for k, s in zip(keys, row[:5])} for row in pb]
                coded = pd.DataFrame(pb, columns=keys + [f"D{i}" for i in range(1, 7)])
                coded.insert(0, "run", np.arange(1, 13))
                coded.to_csv(stdir / stage / "coded.csv", index=False)
                pd.DataFrame(pts).assign(run=range(1, 13)).to_csv(stdir / stage / "design.csv", index=False)
                res = campaign(stage, pts)
                res.to_csv(stdir / stage / "results.csv", index=False)
                for r in RESP:
                    _anova(coded, res[r].to_numpy()).to_csv(stdir / stage / f"anova_{r}.csv", index=False)
                if (res["status"] == "ok").all():  # else the stage fits no ANOVA (the CSVs above stay)
                    fits = {r: screening_anova(coded, res[r], factors=keys, dummies=[f"D{i}" for i in range(1, 7)],
                                               response_name=r) for r in RESP}
                    (stdir / stage / "anova.json").write_text(json.dumps({r: f.to_dict() for r, f in fits.items()}))
                decide(stage, "significant_factors", [X["X1"], X["X2"], X["X4"], X["X5"]],
                       "p < 0.05 for at least one response")
            elif stage == "ascent":
                base = {X["X1"]: 8e9, X["X2"]: 1.6e10, X["X4"]: 1e6, X["X5"]: 0.18e-3}
                step = {X["X1"]: 0.8e9, X["X2"]: -0.16e10, X["X4"]: 0.1e6, X["X5"]: 0.01e-3}
                pts = [{k: base[k] + i * step[k] for k in base} for i in range(5)]
                res = campaign(stage, pts)
                res.to_csv(stdir / stage / "results.csv", index=False)
                steps = pd.concat([pd.DataFrame(pts).assign(step=range(1, 6))[["step", *base]], res[RESP], _rel(res, tgt)], axis=1)
                steps.to_csv(stdir / stage / "steps.csv", index=False)
                decide(stage, "factorial_range", {k: [pts[0][k], pts[3][k]] for k in base},
                       "steps 1 and 4 bracket the target; step 3 has the least weighted error")
            elif stage == "factorial":
                lv = {X["X1"]: [8e9, 8.8e9, 9.6e9, 10.4e9], X["X2"]: [1.6e10, 1.44e10, 1.28e10, 1.12e10],
                      X["X4"]: [1e6, 1.1e6, 1.2e6, 1.3e6], X["X5"]: [0.18e-3, 0.19e-3, 0.2e-3, 0.21e-3]}
                pd.DataFrame([{"factor": k, **{f"level{i + 1}": v for i, v in enumerate(vals)}} for k, vals in lv.items()]
                             ).to_csv(stdir / stage / "levels.csv", index=False)
                pts = [dict(zip(lv, combo)) for combo in itertools.product(*lv.values())]
                pd.DataFrame(pts).assign(run=range(1, len(pts) + 1)).to_csv(stdir / stage / "design.csv", index=False)
                campaign(stage, pts).to_csv(stdir / stage / "results.csv", index=False)
            elif stage == "surrogate":
                res = pd.read_csv(stdir / "factorial" / "results.csv")
                facs = [X[k] for k in ("X1", "X2", "X4", "X5")]
                net = PSOBPRegressor(hidden=5, pso_particles=8, pso_iterations=8, max_epochs=40, seed=0)
                net.fit(res[facs].to_numpy(float), res[RESP].to_numpy(float), factor_names=facs, response_names=RESP)
                save_surrogate(net, stdir / stage / "model.json")
                pd.DataFrame({"hidden": range(4, 14), "validation_mse": np.linspace(0.02, 0.004, 10)}
                             ).to_csv(stdir / stage / "hidden_trials.csv", index=False)
                pd.DataFrame({"kind": ["pso-bp", "bp", "gp", "rsm"], "cv_rmse_crushing_load_N": [0.8, 1.1, 0.7, 1.5]}
                             ).to_csv(stdir / stage / "comparison.csv", index=False)
                decide(stage, "hidden", 5, "least validation error among j = sqrt(i + k) + z, z = 1..10")
            elif stage == "inverse":
                t6 = pd.read_csv(PAPER_TABLES / "table6_verification.csv")
                cand = pd.DataFrame({"candidate": t6["no"], X["X1"]: t6["X1"], X["X2"]: t6["X2"],
                                     X["X4"]: t6["X4"], X["X5"]: t6["X5"] * 1e-3,
                                     "predicted_crushing_displacement_m": TARGET["crushing_displacement_m"],
                                     "predicted_crushing_load_N": TARGET["crushing_load_N"], "objective": 1e-4})
                cand.to_csv(stdir / stage / "candidates.csv", index=False)
            elif stage == "verification":
                cand = pd.read_csv(stdir / "inverse" / "candidates.csv")
                facs = [X[k] for k in ("X1", "X2", "X4", "X5")]
                pts = cand[facs].to_dict("records")
                res = campaign(stage, pts)
                res.insert(1, "candidate", cand["candidate"])
                for r in RESP:
                    res[f"predicted_{r}"] = cand[f"predicted_{r}"]
                res = pd.concat([res, _rel(res, tgt)], axis=1)
                res.to_csv(stdir / stage / "results.csv", index=False)
                b = res.loc[res["rel_error_weighted"].idxmin()]
                json.dump({"candidate": int(b["candidate"]), "parameters": {k: float(b[k]) for k in facs},
                           "responses": {r: float(b[r]) for r in RESP},
                           "rel_error_weighted": float(b["rel_error_weighted"]), "run_id": b["run_id"]},
                          open(stdir / stage / "best.json", "w"))
            elif stage == "uncertainty":  # the stage's own function on these runs (posterior, convergence)
                from bondcal.study.stages.uncertainty import assess

                res = {s: pd.read_csv(stdir / s / "results.csv") for s in ("screening", "ascent", "factorial",
                                                                           "verification")}
                levels = pd.read_csv(stdir / "factorial" / "levels.csv").set_index("factor")
                box = {k: (float(v.min()), float(v.max())) for k, v in levels.iterrows()}
                runs = pd.concat([res["factorial"], res["verification"]], ignore_index=True)
                assess("paper", box, {}, runs, list(res.items()), TargetsOutcome.load(StageFolder(root, "targets")),
                       json.load(open(stdir / "verification" / "best.json")), weights=[0.5, 0.5], tolerance=0.01,
                       seed=1).save(StageFolder(root, stage))
            event("stage-done", stage)
    (root / "log.jsonl").write_text("".join(json.dumps(e) + "\n" for e in log), encoding="utf-8")
    _mark_done(root, stages)
    return root


def _mark_done(root: Path, stages) -> None:
    """Write the done.json a finished stage leaves, with the inputs hash of the study.toml as it is."""
    from bondcal.study import Study
    from bondcal.study.stage import FORMAT

    hashes = Study.from_toml(root / "study.toml")._hashes()
    for stage in stages:
        if (root / "stages" / stage).is_dir():
            (root / "stages" / stage / "done.json").write_text(json.dumps(
                {"stage": stage, "inputs_hash": hashes[stage], "format": FORMAT}))


def _anova(coded: pd.DataFrame, y: np.ndarray) -> pd.DataFrame:
    """Screening ANOVA by the closed form SS = (sum x y)^2 / N, dummies pooled as error."""
    from scipy import stats

    n = len(y)
    cols = [c for c in coded.columns if c != "run"]
    ss = {c: float((coded[c].to_numpy() @ y) ** 2 / n) for c in cols}
    facs = [c for c in cols if not c.startswith("D")]
    err = sum(v for c, v in ss.items() if c.startswith("D"))
    dfe = len(cols) - len(facs)
    mse = err / dfe
    rows = [{"source": "Model", "sum_sq": sum(ss[c] for c in facs), "df": len(facs)}]
    rows += [{"source": c, "sum_sq": ss[c], "df": 1} for c in facs]
    for r in rows:
        r["mean_sq"] = r["sum_sq"] / r["df"]
        r["F"] = r["mean_sq"] / mse
        r["p_value"] = float(stats.f.sf(r["F"], r["df"], dfe))
    rows += [{"source": "Residual", "sum_sq": err, "df": dfe, "mean_sq": mse},
             {"source": "Cor Total", "sum_sq": float(((y - y.mean()) ** 2).sum()), "df": n - 1}]
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    root = make_study(tmp_path_factory.mktemp("study") / "full")
    build_report(root)
    return root


@pytest.fixture(scope="module")
def ascent_study(tmp_path_factory) -> Path:
    """A study done up to the ascent, reported once; the tests below change copies of it (their
    reports keep the figures this one drew whose inputs they do not change: report/figcache.py)."""
    root = make_study(tmp_path_factory.mktemp("ascent") / "study", upto="ascent")
    build_report(root)
    return root


def _copy(study: Path, tmp_path: Path) -> Path:
    root = tmp_path / "study"
    shutil.copytree(study, root)
    return root


def _sections(html: str) -> dict[str, str]:
    """Section id -> its data-complete flag."""
    return dict(re.findall(r'<section id="([a-z]+)" data-complete="(true|false)"', html))


# ---------------------------------------------------------------------------------------------
# a complete study
# ---------------------------------------------------------------------------------------------
def test_every_section_present_and_complete(study):
    html = (study / "report" / "report.html").read_text(encoding="utf-8")
    secs = _sections(html)
    assert list(secs) == list(SECTION_IDS)
    assert all(v == "true" for v in secs.values()), secs
    problems = re.findall(r'<div class="problem">(.*?)</div></div>', html)
    assert not problems


def test_self_contained_and_figures_decode(study):
    html = (study / "report" / "report.html").read_text(encoding="utf-8")
    # nothing fetched from outside the file
    assert not re.search(r'(src|href)="(?!data:|#)', html)
    imgs = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    figs = sorted((study / "report" / "figures").glob("*.png"))
    assert len(imgs) == len(figs) >= 8
    import base64

    for b64 in imgs:
        im = Image.open(io.BytesIO(base64.b64decode(b64)))
        assert im.size[0] > 200 and im.size[1] > 80
    for png in figs:
        svg = png.with_suffix(".svg")
        assert svg.is_file() and svg.read_text(encoding="utf-8").lstrip().startswith(("<?xml", "<svg"))


def test_paper_tables_written_as_csv_with_the_stage_numbers(study):
    tables = study / "report" / "tables"
    for name in ("table1_materials", "table2_plackett_burman", "table3_anova_crushing_load_N",
                 "table4_steepest_ascent", "table5_factorial_levels", "table6_verification",
                 "calibrated_parameters", "run_summary"):
        assert (tables / f"{name}.csv").is_file(), name
    t2 = pd.read_csv(tables / "table2_plackett_burman.csv")
    res = pd.read_csv(study / "stages" / "screening" / "results.csv")
    np.testing.assert_allclose(t2["crushing_load_N"], res["crushing_load_N"], rtol=1e-9)
    # Table 1 holds the paper's material values (the registry defaults)
    t1 = pd.read_csv(tables / "table1_materials.csv")
    assert t1.iloc[:, 1].tolist() == [0.225, 2474.0, 1.528e8, 0.654, 0.189, 0.034]
    # the run log counts every stored run
    runs = pd.read_csv(tables / "run_summary.csv")
    keys = set()
    for stage in ("screening", "ascent", "factorial", "verification"):
        keys |= set(pd.read_csv(study / "stages" / stage / "results.csv")["run_key"])
    assert int(runs.loc[runs["engine"] == "all", "runs"].iloc[0]) == len(keys)  # a point shared by stages runs once


def test_decisions_stated_in_their_sections(study):
    html = (study / "report" / "report.html").read_text(encoding="utf-8")
    for sec, decision in (("screening", "significant_factors"), ("ascent", "factorial_range"),
                          ("surrogate", "hidden")):
        body = html.split(f'<section id="{sec}"', 1)[1].split("</section>", 1)[0]
        assert f"Decision · {decision}" in body


def test_best_candidate_highlighted(study):
    html = (study / "report" / "report.html").read_text(encoding="utf-8")
    t6 = html.split('id="table-table6_verification"', 1)[1].split("</figure>", 1)[0]
    assert t6.count('<tr class="best">') == 1


# ---------------------------------------------------------------------------------------------
# robustness
# ---------------------------------------------------------------------------------------------
def test_missing_stages_are_listed_and_the_rest_renders(tmp_path):
    import matplotlib.pyplot as plt

    root = make_study(tmp_path / "half", upto="screening")
    mine = plt.figure()  # a caller's figure survives, and the report leaves none of its own open
    before = plt.get_fignums()  # (figures other tests left open count as the caller's too)
    html = build_report(root).read_text(encoding="utf-8")
    assert mine.number in before and plt.get_fignums() == before
    plt.close(mine)
    secs = _sections(html)
    assert list(secs) == list(SECTION_IDS)
    assert secs["screening"] == "true" and secs["targets"] == "true"
    for s in ("ascent", "factorial", "surrogate", "inverse", "calibrated"):
        assert secs[s] == "false", s
    assert "stages/ascent/steps.csv" in html and "--until ascent" in html
    assert (root / "report" / "tables" / "table2_plackett_burman.csv").is_file()


def test_empty_study_folder_still_renders(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "study.toml").write_text('[study]\nname = "empty"\n')
    html = build_report(tmp_path / "s").read_text(encoding="utf-8")
    assert list(_sections(html)) == list(SECTION_IDS)
    assert "no store" in html


def test_corrupt_figure_and_table_files_are_regenerated(ascent_study, tmp_path):
    root = _copy(ascent_study, tmp_path)
    build_report(root)
    fig = root / "report" / "figures" / "ascent_errors.png"
    tab = root / "report" / "tables" / "table2_plackett_burman.csv"
    fig.write_bytes(b"\x00garbage")
    tab.write_text("not,a\ntable")
    build_report(root)
    Image.open(fig).verify()
    assert len(pd.read_csv(tab)) == 12


def test_corrupt_stage_results_rebuilt_from_store(ascent_study, tmp_path):
    root = _copy(ascent_study, tmp_path)
    good = pd.read_csv(root / "stages" / "screening" / "results.csv")
    (root / "stages" / "screening" / "results.csv").write_bytes(b"\xff\xfe\x00\x01garbage")
    html = build_report(root).read_text(encoding="utf-8")
    assert "rebuilt from store.sqlite" in html
    t2 = pd.read_csv(root / "report" / "tables" / "table2_plackett_burman.csv")
    np.testing.assert_allclose(t2["crushing_displacement_m"], good["crushing_displacement_m"], rtol=1e-9)
    assert _sections(html)["screening"] == "true"


def test_lost_ascent_steps_and_factorial_levels_rebuilt(tmp_path):
    root = make_study(tmp_path / "l", upto="factorial")
    steps = pd.read_csv(root / "stages" / "ascent" / "steps.csv")
    levels = pd.read_csv(root / "stages" / "factorial" / "levels.csv")
    (root / "stages" / "ascent" / "steps.csv").unlink()
    (root / "stages" / "factorial" / "levels.csv").write_text("garbage\n")
    html = build_report(root).read_text(encoding="utf-8")
    secs = _sections(html)
    assert secs["ascent"] == "true" and secs["factorial"] == "true"
    assert html.count('<span class="tag">Rebuilt</span>') == 2
    t4 = pd.read_csv(root / "report" / "tables" / "table4_steepest_ascent.csv")
    for c in ("crushing_load_N", "rel_error_weighted"):
        np.testing.assert_allclose(t4[c], steps[c], rtol=1e-9)
    t5 = pd.read_csv(root / "report" / "tables" / "table5_factorial_levels.csv")
    lv = [c for c in levels.columns if c.startswith("level")]
    for f in levels["factor"]:  # the same levels (in increasing order: the design's order is lost)
        got = t5.loc[t5["factor"] == f, lv].to_numpy(float).ravel()
        np.testing.assert_allclose(got, np.sort(levels.loc[levels["factor"] == f, lv].to_numpy(float).ravel()), rtol=1e-9)


def test_a_study_folder_of_an_older_bondcal_is_read(tmp_path, capsys):
    root = make_study(tmp_path / "old", upto="screening")
    for f in ("screening/anova.json", "targets/curves.npz"):  # what the older stage folders lack
        (root / "stages" / f).unlink()
    assert main(["report", str(root)]) == 0  # build_report, then its notes (one build, not two)
    html = (root / "report" / "report.html").read_text(encoding="utf-8")
    secs = _sections(html)
    assert secs["screening"] == "true"  # Table 3 from the stage's anova_<response>.csv
    t3 = pd.read_csv(root / "report" / "tables" / "table3_anova_crushing_load_N.csv")
    pd.testing.assert_frame_equal(t3, pd.read_csv(root / "stages" / "screening" / "anova_crushing_load_N.csv"))
    assert secs["targets"] == "false" and "stages/targets/curves.npz" in html
    assert (root / "report" / "figures" / "measured_curves.png").is_file()  # the crushing points still drawn
    err = capsys.readouterr().err
    missing = [ln for ln in err.splitlines() if "not in the study yet" in ln][0]
    assert "curves.npz old" in err and "targets" not in missing and "screening" not in missing


def test_other_store_version_refused_without_touching_the_report(tmp_path, capsys):
    root = make_study(tmp_path / "v", upto="screening")
    old = build_report(root).read_bytes()
    con = sqlite3.connect(root / "store.sqlite")
    con.execute("update meta set value='99' where key='schema_version'")
    con.commit()
    con.close()
    with pytest.raises(BondcalError, match="schema version 99"):
        build_report(root)
    assert main(["report", str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bondcal report: error:") and "schema version 99" in err and "\n" not in err
    assert (root / "report" / "report.html").read_bytes() == old


def test_same_study_same_files(ascent_study, tmp_path):
    root = _copy(ascent_study, tmp_path)  # its figures as the fixture's build drew them
    build_report(root)
    files = sorted(p for p in (root / "report").rglob("*") if p.suffix in (".csv", ".png", ".svg"))
    first = {p: p.read_bytes() for p in files}
    (root / "report" / "figures" / "inputs.json").unlink()  # every figure drawn again, none kept (figcache)
    build_report(root)
    changed = [p.name for p in files if p.read_bytes() != first[p]]
    assert len(files) > 10 and changed == []


def test_report_is_never_half_written(tmp_path, monkeypatch):
    root = make_study(tmp_path / "a", upto="targets")
    old = build_report(root).read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk went away")

    import bondcal.report.build as b

    monkeypatch.setattr(b, "page", boom)
    with pytest.raises(RuntimeError):
        build_report(root)
    assert (root / "report" / "report.html").read_bytes() == old
    assert not list((root / "report").glob(".*.tmp"))


def test_failed_runs_are_listed_in_the_run_log(tmp_path):
    root = make_study(tmp_path / "fail", upto="factorial", failure_rate=0.2)
    html = build_report(root).read_text(encoding="utf-8")
    res = pd.read_csv(root / "stages" / "factorial" / "results.csv")
    n_bad = int((res["status"] != "ok").sum())
    assert n_bad > 0
    failed = pd.read_csv(root / "report" / "tables" / "failed_runs.csv")
    assert len(failed) >= n_bad and set(failed["status"]) == {"failed"}
    assert f"{len(res) - n_bad} ok, {n_bad} not ok" in html
    summary = pd.read_csv(root / "report" / "tables" / "run_summary.csv")
    assert int(summary.loc[summary["status"] == "failed", "runs"].sum()) == len(failed)


def test_a_failing_section_does_not_take_the_page_down(ascent_study, tmp_path, monkeypatch):
    root = _copy(ascent_study, tmp_path)
    import bondcal.report.build as b

    monkeypatch.setattr(b.F, "ascent_errors", lambda *a, **k: 1 / 0)
    html = build_report(root).read_text(encoding="utf-8")
    secs = _sections(html)
    assert secs["ascent"] == "false" and secs["screening"] == "true"
    assert "ZeroDivisionError" in html


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
def test_cli_report(tmp_path, capsys):
    root = make_study(tmp_path / "cli", upto="targets")
    assert main(["report", str(root / "study.toml")]) == 0
    out = capsys.readouterr()
    assert out.out.strip().endswith("report.html")
    assert "not in the study yet (listed in the report): screening, ascent" in out.err
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "bondcal report: error:" in err and "nowhere" in err and err.count("\n") == 1
    (tmp_path / "plain").mkdir()
    assert main(["report", str(tmp_path / "plain")]) == 2
    assert "not a study folder" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# one rendering for text, HTML and CSV
# ---------------------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=-1e12, max_value=1e12, allow_nan=False).filter(lambda v: v == 0 or abs(v) > 1e-9),
       st.sampled_from(["crushing_load_N", "crushing_displacement_m", "bond.radius", "other"]))
def test_cell_format_keeps_four_significant_digits(v, name):
    shown = float(format_cell(v, name))
    scale = COLUMNS[name].scale if name in COLUMNS else 1.0
    assert shown == pytest.approx(v * scale, rel=5e-4, abs=5e-5)


def test_text_html_and_csv_render_the_same_frame(tmp_path):
    df = pd.DataFrame({"run": [1, 2], "bond.radius": [0.18e-3, 0.2e-3], "crushing_load_N": [52.517, 63.5341]})
    t = Table("t", "A table", df, notes=["a note"])
    text, html = t.to_text(), t.to_html()
    for v, c in ((0.18e-3, "bond.radius"), (63.5341, "crushing_load_N")):
        assert format_cell(v, c) in text and f">{format_cell(v, c)}<" in html
    assert "X5 RB (mm)" in text and "X5 RB (mm)" in html
    back = pd.read_csv(t.to_csv(tmp_path / "t.csv"))
    pd.testing.assert_frame_equal(back, df)


def test_the_sensitivity_and_identifiability_tables_are_the_studys_own(study):
    from bondcal.study.sensitivity import study_sensitivity

    shown = pd.read_csv(study / "report/tables/sensitivity.csv")
    own = study_sensitivity(study)  # `bondcal sensitivity DIR`: every stored run
    assert shown["feature"].tolist() == own.table.features["feature"].tolist() and (shown["n"] == own.runs).all()
    eff = own.table.effects.pivot(index="feature", columns="factor", values="effect").loc[shown["feature"]]
    np.testing.assert_allclose(shown["effect X5"], eff["bond.radius"], rtol=1e-9)
    ident = pd.read_csv(study / "report/tables/identifiability.csv")
    iv = pd.read_csv(study / "stages/uncertainty/intervals.csv").set_index("factor")
    corr = pd.read_csv(study / "stages/uncertainty/correlation.csv").set_index("factor")
    for r in ident.itertuples(index=False):
        assert r.width_fraction == pytest.approx(iv.loc[r.factor, "width_fraction"])
        assert r.pinned == (iv.loc[r.factor, "status"] == "pinned down")
        others = corr.loc[r.factor].drop(r.factor)
        assert abs(r.correlation) == pytest.approx(others.abs().max())  # the strongest of its correlations
