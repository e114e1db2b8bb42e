"""The analytic test engine: Engine contract, paper trends, detector consistency."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.crushing import detect_crushing
from bondcal.core.errors import ConfigError
from bondcal.core.parameters import PAPER_FACTORS, resolve
from bondcal.core.results import MAX_CRUSHING_LOAD_N
from bondcal.engines import Engine, get_engine
from bondcal.engines.analytic import CENTRE, AnalyticEngine

from paths import PAPER_TABLES

TABLE2 = str(PAPER_TABLES / "table2_plackett_burman.csv")


def _table2_points():
    t = pd.read_csv(TABLE2)
    pts = [{PAPER_FACTORS[k]: (r[k] * 1e-3 if k == "X5" else r[k]) for k in PAPER_FACTORS}
           for _, r in t.iterrows()]
    return t, pts


def test_is_an_engine_and_registered():
    e = get_engine("analytic")
    assert isinstance(e, Engine)
    assert e.settings_key(resolve())["engine"] == "analytic"


def test_table2_within_15_percent_and_radius_dominates():
    t, pts = _table2_points()
    res = AnalyticEngine().evaluate(resolve(), pts)
    y1 = np.array([r.crushing_displacement_m for r in res]) * 1e3
    y2 = np.array([r.crushing_load_N for r in res])
    assert np.all(np.abs(y1 / t.Y1 - 1) < 0.15)
    assert np.all(np.abs(y2 / t.Y2 - 1) < 0.15)
    # paper Table 3: X5 is by far the largest effect on both responses
    big = t.X5 > t.X5.mean()
    for y in (y1, y2):
        eff_x5 = y[big].mean() - y[~big].mean()
        for k in ("X1", "X2", "X3", "X4"):
            hi = t[k] > t[k].mean()
            assert abs(eff_x5) > 3 * abs(y[hi].mean() - y[~hi].mean())


@settings(max_examples=30, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(CENTRE)), st.floats(0.6, 1.6), max_size=5),
       st.floats(0.05, 0.6))
def test_detector_finds_the_reported_point(scales, drop):
    point = {k: CENTRE[k] * s for k, s in scales.items()}
    r = AnalyticEngine().evaluate(resolve(), [point])[0]
    assert r.status == "ok"
    c = detect_crushing(r.travel_m, r.force_top_N, drop_fraction=drop, contact_threshold_N=0.05)
    assert c.found
    assert c.displacement_m == pytest.approx(r.crushing_displacement_m, rel=1e-12)
    assert c.load_N == pytest.approx(r.crushing_load_N, rel=1e-12)


def test_deterministic_and_statuses():
    e = AnalyticEngine(failure_rate=0.5)
    pts = [{"bond.radius": 0.15e-3 + i * 1e-6} for i in range(40)]
    a = e.evaluate(resolve(), pts)
    b = e.evaluate(resolve(), pts)
    assert [r.status for r in a] == [r.status for r in b]
    assert {r.status for r in a} == {"ok", "failed"}
    far = AnalyticEngine().evaluate(resolve({"loading.max_travel": 1e-4}), [{}])[0]
    assert far.status == "no-crush" and np.isnan(far.crushing_load_N)


@pytest.mark.parametrize("key,value", [
    ("granule.diameter", 1e200),  # size ** 2 raised OverflowError, naming nothing
    ("granule.diameter", 1e308),  # size was inf: a NaN curve and a RuntimeWarning
    ("particle.shear_modulus", 1e300),  # an 'ok' run of 3.9e16 N
    ("bond.normal_stiffness_per_area", 1e308),
    ("bond.radius", 1e-300),  # the load underflowed
])
def test_an_absurd_point_is_refused_naming_its_parameter_not_a_number(key, value, recwarn):
    with pytest.raises(ConfigError) as err:
        AnalyticEngine().evaluate(resolve(), [{key: value}])
    msg = str(err.value)
    assert f"{key} = {value:g}" in msg and "\n" not in msg
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


@settings(max_examples=40, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(CENTRE)), st.floats(1e-3, 1e3), max_size=5))
def test_every_ok_run_has_a_plausible_load(scales):
    point = {k: CENTRE[k] * s for k, s in scales.items()}
    try:
        r = AnalyticEngine().evaluate(resolve(), [point])[0]
    except ConfigError as exc:
        assert "above 1e+07 N" in str(exc) or "floating-point range" in str(exc)
        return
    if r.status == "ok":
        assert 0 < r.crushing_load_N <= MAX_CRUSHING_LOAD_N and 0 < r.crushing_displacement_m
