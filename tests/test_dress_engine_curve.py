"""An engine curve dressed as a tester records it (experiment/curvegen.dress_engine_curve)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.crushing import detect_crushing
from bondcal.experiment.curvegen import dress_engine_curve


def _engine_curve(u_c: float, load: float, n: float, record_m: float, contact_N: float):
    """A power-law rise ``load (u / u_c)^n`` to failure at ``u_c``, a fall to 20 % and 80 um of
    fragments, recorded every ``record_m`` from 40 um before the zero-force point (m, N)."""
    x = np.arange(-40e-6, u_c + 80e-6, record_m)
    f = np.where(x <= u_c, load * (np.clip(x, 0.0, None) / u_c) ** n, 0.2 * load)
    return x, f


@settings(max_examples=40, deadline=None)
@given(u_c=st.floats(0.2e-3, 0.6e-3), load=st.floats(10.0, 150.0), n=st.floats(1.0, 1.6),
       record_m=st.floats(0.8e-6, 3e-6), step_m=st.floats(1e-6, 5e-6), contact_N=st.sampled_from([0.05, 1.05]),
       seed=st.integers(0, 2**32 - 1))
def test_the_dressed_curve_keeps_the_engines_crushing_point(u_c, load, n, record_m, step_m, contact_N, seed):
    x, f = _engine_curve(u_c, load, n, record_m, contact_N)
    engine = detect_crushing(x, f, contact_threshold_N=contact_N)
    # load-cell noise well below the contact threshold (with noise near it, contact is the detector's guess)
    noise = contact_N / 10
    c = dress_engine_curve(np.random.default_rng(seed), x, f, contact_N=contact_N, step_m=step_m, noise_N=noise,
                           resolution_N=noise / 5)
    # one sample on the engine's failure record, travel from its own contact to it the engine's
    assert c.crushing_displacement_m == engine.displacement_m
    assert c.displacement_m[c.peak_index] - c.contact_m == pytest.approx(engine.displacement_m, abs=1e-12)
    assert abs(c.crushing_load_N - engine.load_N) <= 6 * noise  # noise and resolution only
    # the tester's detector finds it within a sample of contact and at the recorded load
    seen = detect_crushing(c.displacement_m, c.force_N, contact_threshold_N=contact_N)
    assert seen.found and seen.peak_index == c.peak_index
    assert seen.load_N == c.crushing_load_N
    # within a sample and an engine record (the engine's contact is its first record at the threshold),
    # plus the travel the noise spans where the force crosses it
    slope_N_per_m = n * load / u_c * (contact_N / load) ** (1.0 - 1.0 / n)
    assert abs(seen.displacement_m - engine.displacement_m) <= step_m + record_m + 4 * noise / slope_N_per_m + 1e-12
    assert np.all(np.diff(c.displacement_m) > 0) and np.all(np.diff(c.time_s) > 0)


def test_the_same_seed_gives_the_same_curve_and_another_seed_other_noise():
    x, f = _engine_curve(0.4e-3, 60.0, 1.4, 1.5e-6, 1.05)
    a, b = (dress_engine_curve(np.random.default_rng(7), x, f, contact_N=1.05) for _ in range(2))
    assert np.array_equal(a.force_N, b.force_N) and np.array_equal(a.displacement_m, b.displacement_m)
    other = dress_engine_curve(np.random.default_rng(8), x, f, contact_N=1.05)
    assert not np.array_equal(a.force_N, other.force_N)


def test_the_record_starts_at_zero_force_and_is_written_at_the_resolution():
    x, f = _engine_curve(0.4e-3, 60.0, 1.4, 1.5e-6, 1.05)
    c = dress_engine_curve(np.random.default_rng(1), x, f, contact_N=1.05, approach_m=30e-6, resolution_N=0.01)
    # the record starts within a sample beyond approach_m before the engine's contact record
    assert 30e-6 - 1e-12 <= c.contact_m < 30e-6 + 2.5e-6 + 1.5e-6
    # before the rise starts (the power law's zero), only the load cell's noise
    zero_m = c.contact_m - 0.4e-3 * (1.05 / 60.0) ** (1 / 1.4)
    before = c.displacement_m < zero_m - 1.5e-6
    assert before.sum() >= 2 and np.all(c.force_N[before] <= 5 * 0.05)
    assert np.all(c.force_N >= 0.0)
    assert np.allclose(c.force_N / 0.01, np.round(c.force_N / 0.01), atol=1e-6)


def test_a_curve_without_a_crushing_point_is_refused():
    x = np.linspace(0.0, 0.5e-3, 300)
    with pytest.raises(ValueError, match="no crushing point"):
        dress_engine_curve(np.random.default_rng(0), x, 100.0 * x / x[-1])
