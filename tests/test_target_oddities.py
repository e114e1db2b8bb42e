"""Real-curve oddities the targets stage meets: a saturated load cell, a record that starts in the
middle of the loading, a force recorded in coarse steps.

Every expected value is derived from the SYNTHETIC curve the test writes (its known crushing
point), not from the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import InputFileError
from bondcal.experiment import Curve, compute_targets, curvegen


def _curve(c, f=None, name="S1"):
    return Curve(name, f"{name}.csv", c.displacement_m, c.force_N if f is None else f)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), share=st.floats(0.5, 0.97), noise=st.sampled_from([0.0, 0.02, 0.1, 0.3]))
def test_a_saturated_load_cell_is_refused_in_one_line(seed, share, noise):
    """A load cell at its capacity reads it exactly while the platen goes on, then the granule
    breaks: the point was the start of the plateau, the capacity as the crushing load (50 N for a
    58 N granule, 60 um short), silently."""
    c = curvegen.tester_curve(np.random.default_rng(seed), noise_N=noise)
    capacity = round(share * c.crushing_load_N, 2)
    clipped = np.minimum(c.force_N, capacity)
    plateau = int(np.count_nonzero(clipped == capacity))
    if plateau < 8:  # too short to tell from a peak
        return
    with pytest.raises(InputFileError) as e:
        compute_targets([_curve(c, clipped)])
    msg = str(e.value)
    assert "\n" not in msg and "S1.csv" in msg and "saturated" in msg and f"{capacity:.4g} N" in msg


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), noise=st.sampled_from([0.0, 0.02, 0.1, 0.3]),
       resolution=st.sampled_from([0.0, 0.01, 0.1, 0.5]))
def test_a_cell_above_the_crushing_load_changes_nothing(seed, noise, resolution):
    """The same curves under a capacity they never reach, and curves recorded in steps (equal runs
    of samples everywhere, the top one no longer than the others): their known point."""
    c = curvegen.tester_curve(np.random.default_rng(seed), noise_N=noise, resolution_N=resolution)
    res = compute_targets([_curve(c, np.minimum(c.force_N, 1.5 * c.crushing_load_N))])
    assert res.load_N == pytest.approx(c.crushing_load_N, abs=max(resolution, 1e-9))
    assert res.displacement_m == pytest.approx(c.crushing_displacement_m, abs=1e-5 + 20e-6 * resolution)


def test_a_saturated_curve_file_is_exit_2(tmp_path, capsys):
    from bondcal.cli import main

    c = curvegen.tester_curve(np.random.default_rng(3), noise_N=0.1)
    f = np.minimum(c.force_N, 50.0)
    p = tmp_path / "sat.csv"
    p.write_text("Extension (mm),Load (N)\n" + "".join(f"{a * 1e3:.6f},{b:.4f}\n" for a, b in zip(c.displacement_m, f)))
    assert main(["target", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "sat.csv" in err and "saturated" in err and "50 N" in err


def _mid_loading(seed):
    """A record that starts in the middle of the loading (10-60 % of the crushing load), under
    0-0.1 N of noise, and its known crushing load."""
    rng = np.random.default_rng(seed)
    c = curvegen.tester_curve(rng, noise_N=(0.0, 0.05, 0.1)[seed % 3])
    k = int(np.argmax(c.force_N > rng.uniform(0.1, 0.6) * c.crushing_load_N))
    return Curve("S1", "S1.csv", c.displacement_m[k:], c.force_N[k:]), c.crushing_load_N


def test_a_record_that_starts_in_the_loading_is_not_tared_by_its_first_samples():
    """Its first samples were taken as an offset (20 N on a 58 N curve starting at 20 N and
    rising), warned of as an untared load cell, and --tare subtracted it from the crushing load
    (or the tared curve lost its point): 64 of these 150 records. Now the record has no flat start
    (:func:`bondcal.core.crushing.change_point`): nothing is subtracted, and the warning says the
    test began in contact (measured: 1 of the 150 still wrong)."""
    wrong = []
    for seed in range(150):
        curve, load = _mid_loading(seed)
        try:
            res = compute_targets([curve], tare=True)
        except InputFileError:  # the tared curve lost its crushing point
            wrong.append(seed)
            continue
        if res.load_N != load or not any("began in contact" in w for w in res.warnings):
            wrong.append(seed)
    assert len(wrong) <= 3, wrong  # a crack in the first samples makes a short flat start


def test_change_point_finds_a_flat_start_and_none_on_a_straight_rise():
    from bondcal.core.crushing import change_point

    rng = np.random.default_rng(5)
    for tau in (5, 12, 40):
        f = np.concatenate([np.full(tau, 2.0), 2.0 + 0.3 * np.arange(1, 16)]) + rng.normal(0, 0.02, tau + 15)
        assert abs(change_point(f) - tau) <= 1
    assert change_point(7.0 + 0.3 * np.arange(30)) == 0
