"""The paper replay through the CLI: the paper's own EDEM results (Tables 2 and 4) imported through
the external engine into a ``paper-replay`` study give the paper's significant factors (Table 3),
its ascent points (Table 4) and its factorial levels (Table 5)."""

from __future__ import annotations

import csv
import json

import pandas as pd
import pytest

from bondcal.cli import main

from paths import PAPER_TABLES

X = {"X1": "bond.normal_stiffness_per_area", "X2": "bond.shear_stiffness_per_area",
     "X3": "bond.critical_normal_stress", "X4": "bond.critical_shear_stress", "X5": "bond.radius"}


def _design(d, stage):
    main(["export-design", str(d), "--stage", stage])
    rows = list(csv.reader((d / "external" / stage / "design.csv").open()))
    header, units = rows[0], rows[1]
    out = pd.DataFrame(rows[2:], columns=header)
    for k in X.values():
        if k in out:
            out[k] = out[k].astype(float) * (1e-3 if units[header.index(k)] == "mm" else 1.0)
    return out


def _import(d, tmp_path, ids_y, name):
    table = tmp_path / name
    table.write_text("run_id,crushing_displacement,crushing_load\nunit,mm,N\n"
                     + "".join(f"{rid},{y1},{y2}\n" for rid, (y1, y2) in ids_y.items()))
    assert main(["import-results", str(d), str(table)]) == 0


def _match(design: pd.DataFrame, table: pd.DataFrame, factors: list[str]) -> dict:
    """Run id -> the paper row (Y1 mm, Y2 N) at the same factor values (SI; X5 in mm there)."""
    out = {}
    for _, row in design.iterrows():
        hit = table
        for f in factors:
            paper = hit[f] * (1e-3 if f == "X5" else 1.0)
            hit = hit[(paper - row[X[f]]).abs() <= 1e-6 * abs(row[X[f]])]
        assert len(hit) == 1, f"no paper row at design point {row['run_id']}"
        out[row["run_id"]] = (float(hit["Y1"].iloc[0]), float(hit["Y2"].iloc[0]))
    return out


def test_paper_replay_gives_tables_3_4_and_5(tmp_path):
    d = tmp_path / "replay"
    assert main(["init", str(d), "--profile", "paper-replay"]) == 0
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace('name = "builtin"', 'name = "external"'))
    assert main(["run", str(toml), "--no-progress"]) == 3  # the screening is pending
    t2 = pd.read_csv(PAPER_TABLES / "table2_plackett_burman.csv")
    _import(d, tmp_path, _match(_design(d, "screening"), t2, list(X)), "table2.csv")

    assert main(["run", str(toml), "--no-progress"]) == 3  # screened; the ascent is pending
    anova = json.loads((d / "stages" / "screening" / "decision.json").read_text())
    sig = anova["value"] if "value" in anova else next(x["value"] for x in anova["decisions"]
                                                       if x["decision"] == "significant_factors")
    assert sig == [X["X1"], X["X2"], X["X4"], X["X5"]]  # Table 3: Y1 X1, X2, X5; Y2 X1, X4, X5
    t4 = pd.read_csv(PAPER_TABLES / "table4_steepest_ascent.csv")
    steps = _design(d, "ascent")
    assert len(steps) == len(t4)
    for f in ("X1", "X2", "X4", "X5"):  # Table 4's points
        paper = t4[f].to_numpy(float) * (1e-3 if f == "X5" else 1.0)
        assert steps[X[f]].to_numpy(float) == pytest.approx(paper, rel=1e-9)
    assert (steps[X["X3"]] == 5e5).all()  # held at its centre
    _import(d, tmp_path, _match(steps, t4, ["X1", "X2", "X4", "X5"]), "table4.csv")

    assert main(["run", str(toml), "--no-progress"]) == 3  # the factorial is pending
    dec = json.loads((d / "stages" / "ascent" / "decision.json").read_text())
    fr = dec if dec.get("decision") == "factorial_range" else next(x for x in dec["decisions"]
                                                                   if x["decision"] == "factorial_range")
    t5 = pd.read_csv(PAPER_TABLES / "table5_factorial_levels.csv").set_index("factor")
    for f in ("X1", "X2", "X4", "X5"):  # Table 5's levels
        paper = t5.loc[f].to_numpy(float) * (1e-3 if f == "X5" else 1.0)
        assert fr["levels"][X[f]] == pytest.approx(list(paper), rel=1e-9)
    # 4 x 4 x 4 x 4 levels; the 4 ascent steps on its diagonal are stored already
    assert len(_design(d, "factorial")) == 256 - len(t4[t4["step"] <= 4])
