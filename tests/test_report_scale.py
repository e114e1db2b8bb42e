"""The report, ``bondcal export`` and ``bondcal status`` at the size of a large study: what they read
and hold grows with what the page shows, not with every stored run (docs/report.md, Cost)."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd

from bondcal.report import build_report


def _copy(finished_study, tmp_path):
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    return d


def test_the_sensitivity_table_reads_the_curves_of_its_sample_only(finished_study, tmp_path, monkeypatch):
    """Every stored run's curve file was read for the table (100,000 runs: most of an 85 s report);
    now at most MAX_RUNS, the first ok runs by run key, and the page says how to get every run's."""
    import bondcal.report.sections.sensitivity as S
    from bondcal.study.sensitivity import study_sensitivity
    from bondcal.study.store import Store

    d = _copy(finished_study, tmp_path)
    monkeypatch.setattr(S, "MAX_RUNS", 20)
    real, opened = Store.result, []

    def counting(self, key, curves=True):
        if curves:
            opened.append(key)
        return real(self, key, curves)

    monkeypatch.setattr(Store, "result", counting)
    html = build_report(d).read_text(encoding="utf-8")
    with Store.open(d, readonly=True) as store:
        runs = store.all_runs()
    ok = sorted(runs.loc[runs["status"] == "ok", "run_key"])
    assert len(ok) > 20
    shown = pd.read_csv(d / "report" / "tables" / "sensitivity.csv")
    assert (shown["n"] == 20).all() and "--max-runs 20" in html
    assert sorted(opened) == ok[:20]  # the sample's curves, each once, and no other run's
    own = study_sensitivity(d, max_runs=20)
    eff = own.table.effects.pivot(index="feature", columns="factor", values="effect").loc[shown["feature"]]
    np.testing.assert_allclose(shown["effect X5"], eff["bond.radius"], rtol=1e-9)  # the CSV keeps 10 digits
