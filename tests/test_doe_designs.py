"""Designs: Plackett-Burman generator, factorial, LHS, Sobol, CCD, Box-Behnken."""

import re

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import ConfigError
from bondcal.doe import designs as D

from paths import PAPER_TABLES

# The paper's tables, as CSV in tests/data/paper.
TABLES = PAPER_TABLES

TABLE2 = str(TABLES / "table2_plackett_burman.csv")
PAPER = [  # the paper's screening ranges (Table 2's min/max)
    D.Factor("X1", 6.4e9, 9.6e9, "N/m^3"),
    D.Factor("X2", 1.28e10, 1.92e10, "N/m^3"),
    D.Factor("X3", 4e5, 6e5, "Pa"),
    D.Factor("X4", 8e5, 1.2e6, "Pa"),
    D.Factor("X5", 0.16, 0.24, "mm"),
]


@pytest.mark.parametrize("n", [12, 20, 24])
def test_pb_matrix_orthogonal_cyclic(n):
    M = D.plackett_burman_matrix(n)
    assert M.shape == (n, n - 1)
    assert np.array_equal(M.T @ M, n * np.eye(n - 1))  # orthogonal, +-1
    assert np.all(M.sum(axis=0) == 0)  # balanced
    assert np.array_equal(M[0], D.PB_GENERATORS[n])
    for i in range(1, n - 1):
        assert np.array_equal(M[i], np.roll(M[i - 1], 1))
    assert np.all(M[-1] == -1)


def test_pb12_paper_generator_and_dummies():
    d = D.plackett_burman(PAPER)
    assert "".join("+" if v > 0 else "-" for v in D.PB12_GENERATOR) == "++-+++---+-"
    assert d.dummies == [f"D{i}" for i in range(1, 7)]
    assert list(d.coded.columns) == ["run", *[f.name for f in PAPER], *d.dummies]
    for f in PAPER:
        assert set(d.natural[f.name]) == {f.low, f.high}
        assert np.array_equal(d.natural[f.name] == f.high, d.coded[f.name] == 1)


def test_paper_table2_is_pb12_in_a_randomised_order():
    """Table 2's runs are the standard PB12's first five columns, rows permuted (Design-Expert
    randomises the run order); standard run 12 (all minus) is the paper's run 10."""
    t2 = pd.read_csv(TABLE2)
    coded = np.column_stack([np.rint(f.to_coded(t2[f.name])) for f in PAPER]).astype(int)
    std = D.plackett_burman_matrix(12)[:, :5]
    order = [next(i for i in range(12) if np.array_equal(std[i], row)) for row in coded]
    assert sorted(order) == list(range(12))
    assert order != list(range(12))
    assert order[9] == 11


def test_randomised_order_is_seeded_permutation():
    a = D.plackett_burman(PAPER, seed=7)
    b = D.plackett_burman(PAPER, seed=7)
    c = D.plackett_burman(PAPER, seed=8)
    assert a.natural.equals(b.natural)
    assert not a.natural.equals(c.natural)
    assert list(a.natural["run_order"]) == list(range(1, 13))
    assert sorted(a.natural["run"]) == list(range(1, 13))
    std = D.plackett_burman(PAPER).natural.set_index("run")
    assert a.natural.set_index("run").drop(columns="run_order").sort_index().equals(std)


def test_full_factorial_paper_256():
    d = D.full_factorial([PAPER[0], PAPER[1], PAPER[3], PAPER[4]], levels=4)
    assert d.n_runs == 256
    assert not d.natural.drop(columns="run").duplicated().any()
    for f in d.factors:
        lev = np.sort(d.natural[f.name].unique())
        assert np.allclose(lev, np.linspace(f.low, f.high, 4))
        assert np.allclose(np.sort(d.coded[f.name].unique()), [-1, -1 / 3, 1 / 3, 1])


def test_full_factorial_explicit_levels_table5():
    t5 = pd.read_csv(str(TABLES / "table5_factorial_levels.csv")).set_index("factor")
    levels = {k: t5.loc[k].to_numpy() for k in t5.index}
    facs = [D.Factor(k, v.min(), v.max()) for k, v in levels.items()]
    d = D.full_factorial(facs, levels=levels)
    assert d.n_runs == 256
    for k, v in levels.items():
        assert np.allclose(np.sort(d.natural[k].unique()), np.sort(v))
    two = D.full_factorial(facs, levels=2)
    assert two.n_runs == 16 and set(two.coded["X1"]) == {-1.0, 1.0}


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 40), st.integers(1, 5), st.integers(0, 2**31 - 1))
def test_lhs_one_point_per_stratum(n, k, seed):
    facs = PAPER[:k]
    d = D.latin_hypercube(facs, n, seed=seed)
    for f in facs:
        u = (d.natural[f.name].to_numpy() - f.low) / (f.high - f.low)
        assert np.all((u >= 0) & (u <= 1))
        assert sorted(np.floor(u * n).astype(int).clip(0, n - 1)) == list(range(n))
    assert d.natural.equals(D.latin_hypercube(facs, n, seed=seed).natural)


def test_sobol_in_box_and_seeded():
    d = D.sobol(PAPER, 16, seed=3)
    assert d.n_runs == 16 and d.coded[[f.name for f in PAPER]].abs().max().max() <= 1
    assert d.natural.equals(D.sobol(PAPER, 16, seed=3).natural)
    assert any("power of 2" in n for n in D.sobol(PAPER, 10, seed=3).notes)


def test_ccd_and_bbd_structure():
    pytest.importorskip("pydoe")
    facs = PAPER[:3]
    c = D.central_composite(facs, alpha="rotatable", center=(2, 2))
    X = c.coded[[f.name for f in facs]].to_numpy()
    assert X.shape[0] == 8 + 6 + 4
    axial = np.count_nonzero(X, axis=1) == 1
    assert axial.sum() == 6 and np.allclose(np.abs(X[axial]).max(axis=1), 8 ** 0.25)
    face = D.central_composite(facs, alpha=1.0, center=1)
    assert np.abs(face.coded[[f.name for f in facs]].to_numpy()).max() == pytest.approx(1.0)
    b = D.box_behnken(facs, center=3)
    B = b.coded[[f.name for f in facs]].to_numpy()
    assert np.all(np.count_nonzero(B, axis=1) <= 2) and np.abs(B).max() == 1
    assert (np.count_nonzero(B, axis=1) == 0).sum() == 3
    with pytest.raises(ConfigError):
        D.box_behnken(facs[:2])


@given(st.floats(-1e12, 1e12), st.floats(1e-4, 1e3), st.floats(-2, 2))
def test_factor_coding_roundtrip(low, rel, c):
    f = D.Factor("a", low, low + rel * max(abs(low), 1.0))
    assert f.to_coded(f.low) == pytest.approx(-1) and f.to_coded(f.high) == pytest.approx(1)
    assert f.to_coded(f.to_natural(c)) == pytest.approx(c, abs=1e-6)


@pytest.mark.parametrize("low,high", [(1.0, 1.0), (2.0, 1.0), (float("nan"), 1.0), (0, float("inf"))])
def test_factor_rejects_bad_range(low, high):
    with pytest.raises(ConfigError, match="Factor 'a'|factor 'a'"):
        D.Factor("a", low, high)


@pytest.mark.parametrize("low,high,match", [
    (1e308, 1.7e308, "within"), (-1.7e308, 1.7e308, "within"),
    (1.0, 1.0 + 1e-10, "too narrow"), (0.0, 1e-310, "too narrow"),
])
def test_factor_rejects_ranges_a_float_cannot_code(low, high, match):
    with pytest.raises(ConfigError, match=match):
        D.Factor("a", low, high)


@settings(max_examples=50, deadline=None)
@given(st.floats(-1e150, 1e150), st.floats(1e-8, 1.0))
def test_any_accepted_range_gives_finite_levels_inside_it(low, frac):
    high = low + frac * max(abs(low), 1e-300) * 2 + 1e-300
    try:
        f = D.Factor("a", low, high)
    except ConfigError:
        return  # refused up front is fine; inf levels are not
    for design in (D.latin_hypercube([f], 5, seed=0), D.full_factorial([f], levels=4)):
        x = design.natural["a"].to_numpy()
        assert np.all(np.isfinite(x)) and np.all((x >= f.low) & (x <= f.high))
        assert np.all(np.isfinite(design.coded["a"].to_numpy()))


def test_ccd_refuses_an_infinite_axial_distance():
    facs = [D.Factor("a", 1, 2), D.Factor("b", 1, 2)]
    with pytest.raises(ConfigError, match="alpha"):
        D.central_composite(facs, alpha=float("inf"))


def test_pb_too_many_factors():
    with pytest.raises(ConfigError, match="at most 10"):
        D.plackett_burman([D.Factor(f"F{i}", 0, 1) for i in range(11)])


@pytest.mark.parametrize("name, words", [(" B", "spaces at its ends"), ("A\nB", "'\\n' in it"),
                                         ("A,B", "',' in it")])
def test_a_factor_name_is_one_word_without_commas(name, words):
    with pytest.raises(ConfigError, match=re.escape(words)):
        D.Factor(name, 1.0, 2.0)


@pytest.mark.parametrize("kind", ["lhs", "sobol", "factorial"])
def test_a_design_whose_table_outgrows_the_memory_limit_is_refused_before_it_is_built(monkeypatch, kind):
    """bondcal design lhs --runs 100000 with 300 factors ran for minutes towards 3 GiB (each run
    was within BONDCAL_MAX_RUNS); the table is sized against BONDCAL_MAX_MEMORY first."""
    from bondcal.doe.registry import build_design

    monkeypatch.setenv("BONDCAL_MAX_MEMORY", str(2**20))  # 1 MiB: 16384 float64 values
    many = [D.Factor(f"f{j}", 0.0, 1.0) for j in range(12)]
    with pytest.raises(ConfigError) as exc:  # 4096 runs x 12 factors: 49152 values of each of natural and coded
        build_design(kind, many, "test", runs=4096, levels=2)
    assert "4096 runs x 12 factors" in str(exc.value) and "BONDCAL_MAX_MEMORY" in str(exc.value)
    few = build_design(kind, many[:4], "test", runs=16, levels=2)  # 16 runs x 4 factors: fits
    assert few.n_runs == 16
