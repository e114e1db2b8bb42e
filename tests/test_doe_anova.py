"""Screening ANOVA: the paper's Table 3 from its Table 2, and the algebra of a PB design."""

import json
import re

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import ConfigError
from bondcal.doe import designs as D
from bondcal.doe.anova import COLUMNS, ScreeningResult, code_factors, screening_anova

from paths import PAPER_TABLES

# The paper's tables, as CSV in tests/data/paper.
TABLES = PAPER_TABLES

TABLE2 = str(TABLES / "table2_plackett_burman.csv")
FACTORS = ["X1", "X2", "X3", "X4", "X5"]
# Paper Table 3 (Design-Expert 8.0.6): F values and the terms marked significant.
TABLE3_F = {
    "Y1": {"Model": 42.07, "X1": 9.02, "X2": 11.81, "X3": 0.01, "X4": 4.62, "X5": 184.92},
    "Y2": {"Model": 73.06, "X1": 7.22, "X2": 1.27, "X3": 0.07, "X4": 6.55, "X5": 350.17},
}
TABLE3_SIG = {"Y1": ["X1", "X2", "X5"], "Y2": ["X1", "X4", "X5"]}


def paper_with_dummies() -> tuple[pd.DataFrame, list[D.Factor]]:
    """Table 2 plus its dummy columns D1..D6, recovered from the standard PB12 rows."""
    t2 = pd.read_csv(TABLE2)
    _, facs = code_factors(t2, FACTORS)
    std = D.plackett_burman(facs)
    key = lambda frame: [tuple(np.rint(r).astype(int)) for r in frame[FACTORS].to_numpy()]  # noqa: E731
    coded_paper = key(pd.DataFrame({f.name: f.to_coded(t2[f.name]) for f in facs}))
    idx = [key(std.coded).index(r) for r in coded_paper]
    for dm in std.dummies:
        t2[dm] = std.coded[dm].to_numpy()[idx]
    return t2, facs


@pytest.mark.parametrize("resp", ["Y1", "Y2"])
def test_reproduces_paper_table3(resp):
    """ACCEPTANCE: Y1 every F within 0.05; Y2 model F and every F > 5 within 2%; same terms."""
    t2, facs = paper_with_dummies()
    r = screening_anova(t2, resp, factors=facs, dummies=[f"D{i}" for i in range(1, 7)])
    F = r.table["F"]
    for src, paper in TABLE3_F[resp].items():
        if resp == "Y1":
            assert abs(F[src] - paper) <= 0.05, (src, F[src], paper)
        elif src == "Model" or paper > 5:
            assert abs(F[src] - paper) <= 0.02 * paper, (src, F[src], paper)
    assert r.significant_factors == TABLE3_SIG[resp]
    assert bool(r.table.loc["Model", "significant"])
    assert r.table.loc["Residual", "df"] == 6 and r.table.loc["Cor Total", "df"] == 11
    # the residual is exactly the pooled dummies (the PB columns span the whole space)
    assert sum(r.dummy_sum_sq.values()) == pytest.approx(r.table.loc["Residual", "sum_sq"])
    assert list(r.table.columns) == COLUMNS
    assert all(c.isidentifier() for c in r.table.columns)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=12, max_size=12), st.integers(1, 8))
def test_pb_anova_algebra(y, k):
    """Orthogonal +-1 design: SS_j = (x_j.y)^2 / N, SS add up, effect = mean(+) - mean(-)."""
    y = np.array(y)
    if np.ptp(y) < 1e-6:
        return
    facs = [D.Factor(f"F{i}", 0, 1) for i in range(k)]
    des = D.plackett_burman(facs)
    r = screening_anova(des, y)
    X = des.coded[[f.name for f in facs]].to_numpy()
    tab = r.table
    tot = np.sum((y - y.mean()) ** 2)
    scale = max(tot, 1.0)
    for j, f in enumerate(facs):
        assert tab.loc[f.name, "sum_sq"] == pytest.approx((X[:, j] @ y) ** 2 / 12, abs=1e-9 * scale)
        eff = y[X[:, j] > 0].mean() - y[X[:, j] < 0].mean()
        assert r.effects[f.name] == pytest.approx(eff, abs=1e-9 * max(np.abs(y).max(), 1))
    assert tab.loc["Model", "sum_sq"] == pytest.approx(tab.loc[[f.name for f in facs], "sum_sq"].sum(), abs=1e-9 * scale)
    assert tab.loc["Model", "sum_sq"] + tab.loc["Residual", "sum_sq"] == pytest.approx(tot, abs=1e-9 * scale)
    assert sum(r.dummy_sum_sq.values()) == pytest.approx(tab.loc["Residual", "sum_sq"], abs=1e-9 * scale)


def test_renderings():
    t2, facs = paper_with_dummies()
    r = screening_anova(t2, "Y1", factors=facs)
    txt = r.to_text()
    for word in ("Model", "Residual", "Cor Total", "significant", "1. "):
        assert word in txt
    d = json.loads(json.dumps(r.summary()))
    assert d["significant_factors"] == ["X1", "X2", "X5"]
    assert d["table"]["Residual"]["F"] is None
    back = ScreeningResult.from_dict(json.loads(r.to_json()))  # the one serialisation is exact
    assert back.to_dict() == r.to_dict() and back.to_text() == txt
    pd.testing.assert_frame_equal(back.table, r.table)
    pd.testing.assert_series_equal(back.coefficients, r.coefficients)
    h = r.to_html()
    assert h.count("<tr>") == 1 + 8 and "<ol" in h


def test_bad_designs():
    t2 = pd.read_csv(TABLE2)
    t2["X3"] = 5e5
    with pytest.raises(ConfigError, match="'X3' is constant"):
        screening_anova(t2, "Y1", factors=code_factors(t2, ["X1", "X2"])[1] + ["X3"])
    small = pd.read_csv(TABLE2).iloc[:6]
    with pytest.raises(ConfigError, match="Too few runs"):
        screening_anova(small, "Y1", factors=code_factors(small, FACTORS)[1])
    with pytest.raises(ConfigError, match="missing"):
        screening_anova(small, "Y3", factors=code_factors(small, ["X1"])[1])


def test_natural_columns_are_coded_from_min_max():
    t2 = pd.read_csv(TABLE2)
    a = screening_anova(t2, "Y2", factors=FACTORS)
    b = screening_anova(t2, "Y2", factors=code_factors(t2, FACTORS)[1])
    assert np.allclose(a.coefficients, b.coefficients) and np.allclose(a.table["F"].dropna(), b.table["F"].dropna())
    assert any("not in coded units" in n for n in a.notes)
    assert a.factor_ranges["X5"] == pytest.approx((0.16, 0.24))


def test_design_coding_is_kept_and_nan_refused():
    facs = [D.Factor("a", 0, 1), D.Factor("b", 0, 1)]
    lhs = D.latin_hypercube(facs, 20, seed=4)
    y = 2.0 * lhs.coded["a"].to_numpy() + 0.1 * np.sin(np.arange(20))
    r = screening_anova(lhs, y)
    assert r.coefficients["a"] == pytest.approx(2.0, abs=0.1)
    assert not any("not in coded units" in n for n in r.notes)
    t2 = pd.read_csv(TABLE2)
    t2.loc[3, "X2"] = np.nan
    with pytest.raises(ConfigError, match="'X2' is missing or not finite in run 4"):
        screening_anova(t2, "Y1", factors=FACTORS)


def test_exact_fit_and_constant_response(tmp_path):
    from bondcal.doe.plots import pareto_chart

    des = D.plackett_burman([D.Factor("a", 0, 1), D.Factor("b", 0, 1)])
    r = screening_anova(des, 1.0 + 3.0 * des.coded["a"].to_numpy())
    assert np.isinf(r.table.loc["a", "F"]) and r.significant_factors == ["a"]
    assert r.table.loc["Residual", "sum_sq"] == 0.0 and "exactly" in r.notes[0]
    assert pareto_chart(r, tmp_path / "p.png").stat().st_size > 1000
    # svg_too: both files from one drawing, each the file a call of its own writes (the report's pair)
    import matplotlib

    with matplotlib.rc_context({"svg.hashsalt": "bondcal"}):  # reproducible SVG ids, as the report draws it
        assert pareto_chart(r, tmp_path / "both.png", svg_too=True) == tmp_path / "both.png"
        pareto_chart(r, tmp_path / "p.svg")
    undated = [re.sub(rb"<dc:date>[^<]*</dc:date>", b"", (tmp_path / f"{n}.svg").read_bytes()) for n in ("both", "p")]
    assert (tmp_path / "both.png").read_bytes() == (tmp_path / "p.png").read_bytes() and undated[0] == undated[1]
    with pytest.raises(ConfigError, match="same in every run"):
        screening_anova(des, np.full(12, 2.5))
    # 0.4 twelve times: its mean is not exactly 0.4, so the sums of squares are round-off, not 0
    with pytest.raises(ConfigError, match=r"same in every run.*\(0\.4\)"):
        screening_anova(des, np.full(12, 0.4))
