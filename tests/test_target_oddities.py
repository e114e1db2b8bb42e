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


@pytest.mark.parametrize("seed", range(4))
def test_two_specimens_in_one_record_without_a_break_are_warned_of(tmp_path, capsys, seed):
    """Two tests written one after the other, the travel going on (a time-based travel, or a
    tester that does not zero it), no blank row: the first one's point was the record's, and the
    second specimen vanished without a word."""
    from bondcal.cli import main

    rng = np.random.default_rng(seed)
    a, b = (curvegen.tester_curve(rng, noise_N=0.1) for _ in range(2))
    x = np.concatenate([a.displacement_m, a.displacement_m[-1] + 1e-6 + b.displacement_m - b.displacement_m[0]])
    f = np.concatenate([a.force_N, b.force_N])
    p = tmp_path / "two.csv"
    p.write_text("Extension (mm),Load (N)\n" + "".join(f"{u * 1e3:.6f},{v:.5f}\n" for u, v in zip(x, f)))
    assert main(["target", str(p), "--json"]) == 0
    import json

    d = json.loads(capsys.readouterr().out)
    assert d["load_N"] == pytest.approx(a.crushing_load_N, abs=1e-4)  # the first specimen's point
    (line,) = [w for w in d["warnings"] if "second specimen" in w]
    assert "two.csv" in line and f"{b.force_N.max():.4g} N" in line


def test_no_second_specimen_warning_on_generated_curves_that_unload_or_hold_fragments():
    """A record that unloads after the crush (the force to zero and staying there) and the random
    tester curves (residual loads of fragments, cracks, dropouts after the drop) give none."""
    curves = []
    for s in range(80):
        c = curvegen.random_tester_curve(np.random.default_rng(s))
        curves.append(_curve(c, name=f"c{s}"))
    c = curvegen.tester_curve(np.random.default_rng(1), noise_N=0.1)
    back = c.displacement_m[-1] - np.arange(1, 201) * 1e-6
    unload = np.maximum(c.force_N[-1] - 0.5 * np.arange(1, 201), 0.0)
    curves.append(Curve("u", "u.csv", np.concatenate([c.displacement_m, back]), np.concatenate([c.force_N, unload])))
    r = compute_targets(curves)
    assert not [w for w in r.warnings if "second specimen" in w]
    assert r.per_curve["crushing_load_N"].iloc[-1] == c.crushing_load_N


@pytest.mark.parametrize("step, noise", [(0.5, 0.0), (1.0, 0.0), (1.0, 0.05)])
def test_a_force_recorded_in_coarse_steps_counts_from_the_toe_not_its_first_step(step, noise):
    """A force recorded in 0.5 or 1 N steps jumps from 0 past the 0.05 N threshold to one step
    (at a true force of half a step): the plain rule took that sample as first contact, every
    curve 5-10 um short (median of these 30: -5.1 um at 0.5 N, -9.4 um at 1 N). Now the toe fit
    finds where the loading reaches the threshold; the load is the recorded step."""
    errors = []
    for seed in range(30):
        c = curvegen.tester_curve(np.random.default_rng(seed), noise_N=noise, resolution_N=step)
        res = compute_targets([_curve(c)])
        assert res.load_N == c.crushing_load_N
        errors.append(res.displacement_m - c.crushing_displacement_m)
    assert abs(np.median(errors)) < 1.5e-6 and np.max(np.abs(errors)) < 7e-6


def test_force_step_is_a_staircase_only():
    from bondcal.core.crushing import force_step

    x = np.linspace(0.0, 1.0, 201)
    assert force_step(58.0 * x) == 0.0  # a ramp on a uniform grid: steps, but no level held
    assert force_step(np.round(58.0 * x ** 1.5 / 0.5) * 0.5) == 0.5
    assert force_step(np.round(58.0 * x ** 1.5, 2) + 1e-7 * x) == 0.0  # not on one grid


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), frac=st.floats(0.2, 0.8), level=st.sampled_from([-3.0, 0.5, 3.0, 10.0]))
def test_a_tare_step_anywhere_in_the_approach_leaves_the_crushing_point(seed, frac, level):
    """The load cell zeroed (or tared) during the approach: its first samples read ``level`` more
    than the rest. A step down from a higher level was "crushed" at the step (3 N at 0 mm, only
    warned of), and a step in the second half of the approach counted the travel from the record's
    start (100 um long). The loading now rises from the level after the last step between two flat
    levels: the curve's own point."""
    from bondcal.core.crushing import detect_crushing

    c = curvegen.tester_curve(np.random.default_rng(seed), noise_N=0.05, approach_m=100e-6, clip_at_zero=False)
    f = c.force_N.copy()
    f[: int(frac * np.count_nonzero(c.displacement_m < c.contact_m))] += level
    cp = detect_crushing(c.displacement_m, f)
    assert cp.load_N == c.crushing_load_N
    assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=3e-6)


def test_a_crack_deeper_than_the_drop_fraction_is_still_warned_of():
    c = curvegen.tester_curve(np.random.default_rng(4), noise_N=0.05)
    f = c.force_N.copy()
    k = int(np.argmax(f > 0.5 * c.crushing_load_N))
    f[k: k + 15] *= 0.5  # a crack deeper than 30 %, and the granule carries on to its peak
    r = compute_targets([_curve(c, f)])
    assert r.load_N < 0.6 * c.crushing_load_N
    assert [w for w in r.warnings if "rises again" in w]


def test_a_force_in_steps_too_coarse_for_a_drop_says_so():
    """5 N steps on a 58 N curve: the noise floor measures the steps (4.5 N) and no drop stands
    out of it; the line said only that, as if the load cell were noisy."""
    c = curvegen.tester_curve(np.random.default_rng(0), noise_N=0.05, resolution_N=5.0)
    with pytest.raises(InputFileError) as e:
        compute_targets([_curve(c)])
    assert "\n" not in str(e.value) and "steps of 5 N" in str(e.value)


def test_the_change_point_of_forces_near_the_float_limit_is_found_without_overflow():
    """A program's force of 4.9e301 N made the change-point fit's sums overflow (numpy's
    RuntimeWarning, a NaN error sum); the fit is scale-free, so its change point is the one of the
    same record in newtons of ordinary size."""
    import warnings

    import numpy as np

    from bondcal.core.crushing import change_point

    rise = np.r_[np.full(12, 0.2), 0.2 + 3.0 * np.arange(1, 20)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # exact at tau = 11: the branch b + a (i - 11) passes through sample 11 (0.2 N) and on
        assert change_point(rise * 1e301) == change_point(rise) == 11
