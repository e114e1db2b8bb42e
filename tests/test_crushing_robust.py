"""The crushing detector on realistic tester curves: noise, clipping, toes, cracks, glitches.

The curves come from :mod:`bondcal.experiment.curvegen`, which knows each curve's crushing point;
the property test writes 1,000 of them the way testers do (N or kN, mm or um, compression
negative or positive, one specimen column per file) and reads them back before detecting.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.crushing import detect_crushing, noise_floor, orient
from bondcal.core.errors import InputFileError
from bondcal.experiment import compute_targets, read_curves
from bondcal.experiment import curvegen as cg
from bondcal.experiment.readers import Curve

DISP_TOL_M = 0.01e-3
LOAD_TOL = 0.005
N_CURVES = 1000
#: (force unit, displacement unit, compression negative) of each file of the property test
EXPORTS = [("N", "mm", False), ("kN", "mm", False), ("N", "um", True), ("kN", "mm", True),
           ("N", "mm", True), ("kN", "um", False), ("N", "um", False), ("kN", "um", True)]


def _write_specimens(path, curves, force_unit, disp_unit, negative):
    """One CSV with a specimen column, as spreadsheets of several repeats are written."""
    lines = [f"Specimen,Extension ({disp_unit}),Load ({force_unit})"]
    for name, c in curves:
        d, f = cg.export_columns(c, force_unit=force_unit, displacement_unit=disp_unit,
                              compression_negative=negative)
        lines += [f"{name},{a:.9g},{b:.9g}" for a, b in zip(d, f)]
    path.write_text("\n".join(lines) + "\n")


def _error(cp, c, toe):
    truth = c.toe_compensated_displacement_m if toe else c.crushing_displacement_m
    return cp.displacement_m - truth, cp.load_N / c.crushing_load_N - 1.0


def test_property_1000_random_curves_read_from_tester_files(tmp_path):
    """>= 99 % of 1,000 random curves within 0.01 mm and 0.5 % of their known crushing point."""
    made = {f"c{seed}": cg.random_tester_curve(np.random.default_rng(seed)) for seed in range(N_CURVES)}
    names = list(made)
    files = []
    for k, (fu, du, neg) in enumerate(EXPORTS):
        group = [(n, made[n]) for n in names[k::len(EXPORTS)]]
        files.append(tmp_path / f"repeats_{k}.csv")
        _write_specimens(files[-1], group, fu, du, neg)
    curves = read_curves(files)
    assert sorted(c.name for c in curves) == sorted(names)
    misses = []
    for c in curves:
        truth = made[c.name]
        toe = truth.features["seating_toe_m"] > 0  # a seating toe: the case for toe compensation
        cp = detect_crushing(c.displacement_m, c.force_N, toe_compensation=toe, source=c.name)
        if not cp.found:
            misses.append((c.name, cp.reason))
            continue
        ed, ef = _error(cp, truth, toe)
        if abs(ed) > DISP_TOL_M or abs(ef) > LOAD_TOL:
            misses.append((c.name, f"{ed * 1e6:+.1f} um, {ef * 100:+.2f} %"))
    assert len(misses) <= 0.01 * N_CURVES, misses


def test_the_noise_floor_is_the_noise_standard_deviation():
    for seed, sigma in [(1, 0.05), (2, 0.3), (3, 1.0)]:
        c = cg.tester_curve(np.random.default_rng(seed), noise_N=sigma, clip_at_zero=False, cracks=0)
        assert noise_floor(c.force_N) == pytest.approx(sigma, rel=0.15)
    assert noise_floor(np.zeros(100)) == 0.0
    assert noise_floor(np.linspace(0, 5, 100)) == pytest.approx(0.0, abs=1e-12)


def test_noise_before_contact_and_a_pre_drop_are_not_the_crushing_point():
    """The issue's curves: clipped noise of 0.3 N before contact, a 4 % crack, then crushing."""
    c = cg.tester_curve(np.random.default_rng(5), noise_N=0.3, cracks=1, crack_depth=(0.04, 0.04),
                     crack_at=(0.8, 0.8))
    assert (c.force_N[:40] == 0).any() and (c.force_N[:40] > 0.05).any()  # noise, clipped at 0
    cp = detect_crushing(c.displacement_m, c.force_N)
    assert cp.found and cp.peak_index == c.peak_index
    assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=DISP_TOL_M)
    assert cp.noise_floor_N == pytest.approx(0.3, rel=0.3)


def test_a_crack_deeper_than_the_drop_fraction_is_the_first_failure():
    c = cg.tester_curve(np.random.default_rng(6), noise_N=0.1, cracks=1, crack_depth=(0.1, 0.1),
                        crack_at=(0.8, 0.8))
    assert detect_crushing(c.displacement_m, c.force_N).peak_index == c.peak_index
    early = detect_crushing(c.displacement_m, c.force_N, drop_fraction=0.05)
    assert early.found and early.peak_index < c.peak_index and early.load_N < 0.9 * c.crushing_load_N


def test_a_raised_threshold_moves_first_contact_to_where_the_toe_reaches_it():
    rng_seed = 8
    c005 = cg.tester_curve(np.random.default_rng(rng_seed), contact_N=0.05)
    c5 = cg.tester_curve(np.random.default_rng(rng_seed), contact_N=5.0)
    assert np.array_equal(c005.force_N, c5.force_N)  # the same curve, another contact force
    for c, thr in [(c005, 0.05), (c5, 5.0)]:
        cp = detect_crushing(c.displacement_m, c.force_N, contact_threshold_N=thr)
        assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=DISP_TOL_M)
    assert c5.crushing_displacement_m < c005.crushing_displacement_m - 0.03e-3


def test_spikes_and_dropouts_do_not_move_the_crushing_point():
    c = cg.tester_curve(np.random.default_rng(9), noise_N=0.2)
    base = detect_crushing(c.displacement_m, c.force_N)
    p = c.peak_index
    for k, value in [(p - 20, 2.5 * c.force_N[p]), (p - 40, 0.0), (p // 3, 0.0),
                     (10, 30.0), (p - 60, -5.0)]:
        f = c.force_N.copy()
        f[k] = value
        cp = detect_crushing(c.displacement_m, f)
        assert cp.found and cp.peak_index == base.peak_index, (k, value)
        assert cp.load_N == base.load_N
        assert cp.displacement_m == pytest.approx(base.displacement_m, abs=3e-6)
    # two in a row: a spike right next to a dropout
    f = c.force_N.copy()
    f[p - 30], f[p - 29] = 2.0 * f[p - 30], 0.0
    assert detect_crushing(c.displacement_m, f).peak_index == base.peak_index


@pytest.mark.parametrize("depth", [70.0, 1e3, 1e300, 1.7e308])  # N, beyond the 58 N peak
@pytest.mark.parametrize("negate", [False, True])
@pytest.mark.parametrize("width", [1, 2])
def test_a_glitch_beyond_the_peak_does_not_turn_the_curve_over(tmp_path, depth, negate, width):
    """A dropout of one or two samples deeper than the peak is on the negative side (-70 N on a
    58 N curve): the sign rule (``-min > max``) negated the whole curve, which was then refused
    as never reaching the contact threshold; written compression negative, a spike did the same.
    Near the float range it also printed numpy's overflow warning."""
    import warnings

    c = cg.tester_curve(np.random.default_rng(9), noise_N=0.2)
    base = detect_crushing(c.displacement_m, c.force_N)
    f = c.force_N.copy()
    k = c.peak_index // 2
    assert depth > c.force_N[c.peak_index]
    f[k: k + width] = -depth
    x, f = (-c.displacement_m, -f) if negate else (c.displacement_m, f)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cp = detect_crushing(x, f)
    assert cp.found and cp.peak_index == base.peak_index and cp.load_N == base.load_N
    assert cp.displacement_m == pytest.approx(base.displacement_m, abs=3e-6)
    p = tmp_path / "g.csv"  # the reader's rule is the detector's
    p.write_text("Extension (mm),Load (N)\n" + "".join(f"{a * 1e3!r},{b!r}\n" for a, b in zip(x.tolist(), f.tolist())))
    (r,) = read_curves(p)
    assert r.metadata["sign_flipped"] == (["force", "displacement"] if negate else [])


def test_a_flat_tail_and_a_record_starting_at_a_preload_are_handled():
    c = cg.tester_curve(np.random.default_rng(10), flat_tail=300)
    assert np.all(np.diff(c.displacement_m[-300:]) == 0)
    cp = detect_crushing(c.displacement_m, c.force_N)
    assert cp.displacement_m == pytest.approx(c.crushing_displacement_m, abs=DISP_TOL_M)
    pre = cg.tester_curve(np.random.default_rng(11), approach_m=0.0, preload_N=0.5)
    cp = detect_crushing(pre.displacement_m, pre.force_N)
    assert pre.displacement_m[0] == 0.0 and cp.contact_index <= 3
    assert cp.displacement_m == pytest.approx(pre.crushing_displacement_m, abs=DISP_TOL_M)


def test_toe_compensation_extrapolates_the_straight_part_to_zero_force():
    c = cg.tester_curve(np.random.default_rng(12), exponent=1.0, softening=1.0, seating_toe_m=40e-6,
                     seating_load_N=2.0, noise_N=0.2, cracks=2)
    plain = detect_crushing(c.displacement_m, c.force_N)
    toe = detect_crushing(c.displacement_m, c.force_N, toe_compensation=True)
    assert toe.toe_compensated and not plain.toe_compensated
    assert toe.origin_m == pytest.approx(c.toe_origin_m, abs=3e-6)
    assert toe.displacement_m == pytest.approx(c.toe_compensated_displacement_m, abs=3e-6)
    assert plain.displacement_m == pytest.approx(c.crushing_displacement_m, abs=DISP_TOL_M)
    assert toe.load_N == plain.load_N and toe.contact_m == plain.contact_m


def test_several_specimens_in_one_curve_are_refused_with_a_reason(tmp_path):
    a = cg.tester_curve(np.random.default_rng(13))
    b = cg.tester_curve(np.random.default_rng(14))
    x = np.concatenate([a.displacement_m, b.displacement_m])
    f = np.concatenate([a.force_N, b.force_N])
    cp = detect_crushing(x, f)
    assert not cp.found and "several specimens" in cp.reason
    path = tmp_path / "two.csv"
    path.write_text("Extension (mm),Load (N)\n" + "".join(f"{u * 1e3:.6f},{v:.4f}\n" for u, v in zip(x, f)))
    with pytest.raises(InputFileError, match=r"two\.csv: curve 'two': no crushing point: the travel "
                                             r"jumps back .* several specimens"):
        compute_targets(read_curves(path))


def test_noise_only_and_drops_within_the_noise_are_not_found():
    rng = np.random.default_rng(15)
    x = np.arange(500) * 1e-6
    cp = detect_crushing(x, np.maximum(rng.normal(0, 0.3, 500), 0))
    assert not cp.found and "noise" in cp.reason
    small = np.concatenate([np.linspace(0, 1.0, 250), np.full(250, 0.6)]) + rng.normal(0, 0.3, 500)
    cp = detect_crushing(x, small)
    assert not cp.found and "noise" in cp.reason


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), shift=st.floats(-0.01, 0.01), negate_f=st.booleans(),
       negate_x=st.booleans())
def test_orientation_and_travel_origin_do_not_matter(seed, shift, negate_f, negate_x):
    c = cg.random_tester_curve(np.random.default_rng(seed), seating_toe=False)
    ref = detect_crushing(c.displacement_m, c.force_N)
    x = (c.displacement_m + shift) * (-1 if negate_x else 1)
    f = c.force_N * (-1 if negate_f else 1)
    cp = detect_crushing(x, f)
    assert (cp.found, cp.peak_index, cp.contact_index) == (ref.found, ref.peak_index, ref.contact_index)
    if ref.found:
        assert cp.load_N == ref.load_N
        assert cp.displacement_m == pytest.approx(ref.displacement_m, abs=1e-9)
    xo, fo = orient(x, f)
    assert xo[-1] >= xo[0] and fo.max() >= -fo.min()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), back=st.floats(1.5, 20.0), negate_f=st.booleans(),
       negate_x=st.booleans())
def test_a_return_stroke_beyond_the_start_does_not_turn_the_travel(seed, back, negate_f, negate_x):
    """The crosshead returns after the test, further than it went (``back`` times the travel):
    the furthest point then lies on the other side of the start, and the travel was turned
    round (-0.425 mm reported as the crushing displacement)."""
    c = cg.random_tester_curve(np.random.default_rng(seed), seating_toe=False)
    ref = detect_crushing(c.displacement_m, c.force_N)
    span = float(c.displacement_m[-1] - c.displacement_m[0])
    x = np.r_[c.displacement_m, np.linspace(c.displacement_m[-1], c.displacement_m[0] - back * span, 300)]
    f = np.r_[c.force_N, np.zeros(300)]
    x, f = x * (-1 if negate_x else 1), f * (-1 if negate_f else 1)
    cp = detect_crushing(x, f)
    assert (cp.found, cp.peak_index) == (ref.found, ref.peak_index)
    if ref.found:  # the stroke's samples move the noise floor a little, and so the toe fit's contact
        assert cp.load_N == ref.load_N
        assert cp.displacement_m == pytest.approx(ref.displacement_m, abs=3e-6) and cp.displacement_m > 0
    xo, _ = orient(x, f)
    assert xo[c.displacement_m.size - 1] > xo[0]  # increasing while the granule is loaded


def _plain_rule(x, f, drop, thr):
    """The plain definition, written out: first sample at the threshold, first sample below the
    drop level of the running peak."""
    c = int(np.argmax(f >= thr))
    run = np.maximum.accumulate(f[c:])
    d = int(np.argmax(f[c:] < (1 - drop) * run))
    p = c + int(np.argmax(f[c:c + d]))
    return c, p, x[p] - x[c], f[p]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), drop=st.floats(0.1, 0.6),
       wiggle=st.floats(0.0, 0.02), record=st.integers(1, 5))
def test_noise_free_curves_keep_the_plain_definition(seed, drop, wiggle, record):
    """Exact zeros before contact and a rise averaged over steps (as DEM records it): the plain
    rule's point, to the bit."""
    rng = np.random.default_rng(seed)
    c = cg.tester_curve(rng, noise_N=0.0, clip_at_zero=True, cracks=int(rng.integers(0, 3)),
                     step_m=float(rng.uniform(0.2e-6, 3e-6)), residual=(0.05, 0.6 * (1 - drop)))
    f = c.force_N * (1.0 + wiggle * np.sin(np.arange(c.force_N.size) * 0.7))  # DEM-like ripple
    f = np.convolve(f, np.ones(record) / record)[: f.size]  # averaged over record steps
    cp = detect_crushing(c.displacement_m, f, drop_fraction=drop)
    c0, p0, d0, f0 = _plain_rule(c.displacement_m, f, drop, 0.05)
    assert cp.found and (cp.contact_index, cp.peak_index) == (c0, p0)
    assert (cp.displacement_m, cp.load_N) == (d0, f0)
    assert cp.contact_m == cp.origin_m == c.displacement_m[c0]


def test_options_are_checked():
    x, f = np.arange(10.0), np.arange(10.0)
    for kw, msg in [({"noise_factor": 0}, "noise_factor"), ({"sustain_samples": 0}, "sustain_samples"),
                    ({"sustain_samples": 2.5}, "sustain_samples"), ({"noise_floor_N": -1.0}, "noise_floor_N"),
                    ({"noise_floor_N": math.nan}, "noise_floor_N")]:
        with pytest.raises(InputFileError, match=msg):
            detect_crushing(x, f, source="c.csv", **kw)


def test_a_given_noise_floor_overrides_the_estimate():
    c = cg.tester_curve(np.random.default_rng(16), noise_N=0.3)
    est = detect_crushing(c.displacement_m, c.force_N)
    same = detect_crushing(c.displacement_m, c.force_N, noise_floor_N=est.noise_floor_N)
    assert same == est
    huge = detect_crushing(c.displacement_m, c.force_N, noise_floor_N=10.0)
    assert not huge.found and "noise" in huge.reason


def test_targets_report_the_detector_settings_and_points():
    cs = [cg.tester_curve(np.random.default_rng(s), noise_N=0.3) for s in range(20, 24)]
    curves = [Curve(f"g{k}", "mem", c.displacement_m, c.force_N, {}) for k, c in enumerate(cs)]
    r = compute_targets(curves, toe_compensation=True, noise_factor=6.0, sustain_samples=4)
    assert r.settings["toe_compensation"] and r.settings["noise_factor"] == 6.0
    assert (r.per_curve["origin_m"] != r.per_curve["contact_m"]).all()
    assert (r.per_curve["noise_floor_N"] > 0.2).all()
    plain = compute_targets(curves)
    assert (plain.per_curve["crushing_displacement_m"].to_numpy()
            == pytest.approx([c.crushing_displacement_m for c in cs], abs=DISP_TOL_M))
    assert "toe compensation on" in r.to_text() and "toe compensation off" in plain.to_text()
