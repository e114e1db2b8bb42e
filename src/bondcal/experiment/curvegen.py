"""SYNTHETIC tester curves with known crushing points, written as real testers record them.

Not measurements: a generator for testing a crushing-point detector (and for trying one's own
noise levels). A curve has an approach with load-cell noise only, first contact, a loading rise
(a Hertz-like toe stiffening at first, softening near the peak, optionally after a soft seating
toe), small cracks (pre-drops of a few per cent) that the granule takes back, the crushing peak,
a sharp drop, and fragments carrying a low load; then artefacts of the recording: Gaussian noise
(optionally clipped at zero, as many testers write it, also before contact), quantisation to the
load cell's resolution, single-sample spikes and dropouts, and a flat tail (the tester holding
after the test). Every curve knows its true crushing point:

* ``contact_m``: travel at first contact, where the noise-free force reaches ``contact_N``
  (0.05 N, the detector's default contact threshold), or the first sample of a record that
  starts at a preload;
* ``crushing_displacement_m``: travel from there to the failure sample;
* ``crushing_load_N``: the recorded force at the failure sample, the largest recorded force
  before failure (the granule fails at its maximum load; spikes aside);
* ``toe_origin_m``: with a seating toe and a linear main rise, where that line meets zero force
  (the origin of ASTM D695 toe compensation), else NaN.

:func:`random_tester_curve` draws every feature from documented ranges; :func:`export_columns`
gives the columns in a tester's units and sign convention (kN, compression negative).
:func:`dress_engine_curve` records an engine's curve the same way (the tester's sampling, noise,
clipping, quantisation), keeping the engine's crushing point: synthetic data at known parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class TesterCurve:
    """One SYNTHETIC recorded curve and its known crushing point (SI units).

    Attributes
    ----------
    time_s, displacement_m, force_N : ndarray, shape (n,)
        Time (s), platen travel from the start of the record (m, increasing) and recorded force
        (N, compression positive).
    contact_m : float
        Travel at first contact (m).
    crushing_displacement_m : float
        Travel from first contact to the failure sample (m).
    crushing_load_N : float
        Recorded force at the failure sample (N).
    peak_index : int
        Index of the failure sample.
    toe_origin_m : float
        Zero-force intercept of the linear main rise (m), NaN unless the curve has a seating toe
        and a linear main rise.
    features : dict
        What was drawn (noise, step, exponent, cracks, spikes, ...), for messages.
    """

    time_s: np.ndarray
    displacement_m: np.ndarray
    force_N: np.ndarray
    contact_m: float
    crushing_displacement_m: float
    crushing_load_N: float
    peak_index: int
    toe_origin_m: float = math.nan
    features: dict = field(default_factory=dict)

    @property
    def toe_compensated_displacement_m(self) -> float:
        """Travel from the toe-compensated origin to the failure sample (m); NaN without one."""
        return float(self.displacement_m[self.peak_index] - self.toe_origin_m)


def tester_curve(
    rng: np.random.Generator,
    crushing_displacement_m: float = 0.45e-3,
    crushing_load_N: float = 58.0,
    *,
    step_m: float = 1e-6,
    speed_m_s: float = 5e-5,
    approach_m: float = 60e-6,
    preload_N: float = 0.0,
    after_m: float = 80e-6,
    noise_N: float = 0.3,
    clip_at_zero: bool = True,
    resolution_N: float = 0.0,
    exponent: float = 1.45,
    softening: float = 2.0,
    seating_toe_m: float = 0.0,
    seating_load_N: float = 0.0,
    cracks: int = 1,
    crack_depth: tuple[float, float] = (0.02, 0.06),
    crack_at: tuple[float, float] = (0.3, 0.93),
    spikes: int = 0,
    dropouts: int = 0,
    residual: tuple[float, float] = (0.05, 0.35),
    flat_tail: int = 0,
    contact_N: float = 0.05,
) -> TesterCurve:
    """One SYNTHETIC tester curve with a known crushing point.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of every random detail (seed it for reproducible curves).
    crushing_displacement_m : float
        Travel from the zero-force point of the loading curve to failure (m), rounded to a whole
        number of samples (the crushing displacement itself counts from first contact).
    crushing_load_N : float
        Noise-free force at failure (N).
    step_m : float
        Travel between samples (m): speed / sampling rate.
    speed_m_s : float
        Crosshead speed (m/s), for the time column.
    approach_m, after_m : float
        Travel recorded before the zero-force point and after failure (m).
    preload_N : float
        With ``approach_m = 0``, the record starts at this force (the tester's preload, where it
        zeroes the travel), and the crushing displacement counts from that first sample.
    noise_N : float
        Standard deviation of the load-cell noise (N), on every sample.
    clip_at_zero : bool
        Write negative readings as zero (many testers do, so the noise before contact is one-sided).
    resolution_N : float
        Quantisation step of the recorded force (N); 0 for none.
    exponent, softening : float
        Shape of the main rise ``P g(s)``, ``g(s) = s^a (b - (b - 1) sqrt(s))`` for ``s`` from 0
        to 1: ``a`` (1 linear, 1.5 Hertz) and ``b`` (1: no softening; at most ``2 a + 1``, so
        that ``g`` rises).
    seating_toe_m, seating_load_N : float
        A soft seating toe before the main rise: the force rises as ``F_t (d / d_t)^2`` over
        ``d_t`` of travel to ``F_t``; 0 for none.
    cracks : int
        Small load drops (pre-drops) on the rise, each of ``crack_depth`` (fractions of the load)
        at ``crack_at`` (fractions of the rise), taken back over 3-25 samples.
    spikes, dropouts : int
        Single-sample spikes (+20-100 % of the local load, at least 2 N) and dropouts (a sample
        written as 0), more than three samples from the failure sample.
    residual : (float, float)
        Range of the fragments' load after failure, as fractions of the peak.
    flat_tail : int
        Samples appended at the end with the last travel and force repeated.
    contact_N : float
        Force that defines first contact (N): where the noise-free force reaches it (the
        detector's ``contact_threshold_N``).

    Returns
    -------
    TesterCurve

    Notes
    -----
    One function on purpose: each artefact (toe, pre-drop, noise, spikes, dropouts, tail, units,
    sign) is a few lines applied in the order a tester produces them, on the same arrays.
    """
    a, b = float(exponent), float(softening)
    if b > 2 * a + 1:
        raise ValueError("softening must be at most 2 * exponent + 1 (the rise must not fall)")
    n_rise = max(int(round(crushing_displacement_m / step_m)), 10)
    start_at_preload = approach_m <= 0 and preload_N > 0
    n_pre = int(round(approach_m / step_m)) if not start_at_preload else 20
    n_post = max(int(round(after_m / step_m)), 5)
    # the zero-force point falls between samples: a random sub-step offset
    zero = (n_pre - float(rng.uniform(0.0, 1.0))) * step_m if n_pre > 0 else 0.0
    p = n_pre + n_rise
    n = p + n_post + 1
    x = np.arange(n) * step_m
    D = float(x[p] - zero)
    P = float(crushing_load_N)
    dt_ = float(seating_toe_m)
    ft = float(seating_load_N) if dt_ > 0 else 0.0

    def force(d):
        """Noise-free force after ``d`` of travel from the zero-force point."""
        d = np.asarray(d, dtype=float)
        out = np.zeros(d.shape)
        toe = (d > 0) & (d < dt_)
        out[toe] = ft * (d[toe] / dt_) ** 2
        main = d >= max(dt_, 1e-300)
        sm = np.clip((d[main] - dt_) / (D - dt_), 0.0, 1.0)
        out[main] = ft + (P - ft) * sm**a * (b - (b - 1.0) * np.sqrt(sm))
        return out

    # first contact: where the noise-free force reaches contact_N (bisection)
    lo, hi = 0.0, D
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if force(mid) < contact_N else (lo, mid)
    contact = zero + hi
    clean = np.where(np.arange(n) <= p, force(x - zero), 0.0)
    toe_origin = math.nan
    if dt_ > 0 and a == 1.0 and b == 1.0:
        toe_origin = zero + dt_ - ft * (D - dt_) / (P - ft)

    # cracks on the rise: a sudden drop taken back linearly
    for _ in range(int(cracks)):
        k0, k1 = int(crack_at[0] * n_rise), int(crack_at[1] * n_rise)
        k = n_pre + int(rng.integers(k0, max(k1, k0 + 1)))
        width = int(rng.integers(3, 26))
        end = min(k + width, p - 2)
        if end <= k:
            continue
        depth = rng.uniform(*crack_depth) * clean[k]
        clean[k:end] -= depth * np.linspace(1.0, 0.0, end - k, endpoint=False)

    # after failure: a sharp fall over 1-3 samples, then fragments with a wavy low load
    fall_n = int(rng.integers(1, 4))
    r = float(rng.uniform(*residual))
    tail = P * r * (1.0 + 0.3 * np.sin(np.linspace(0, rng.uniform(1, 4) * np.pi, n_post)))
    fall = P * np.linspace(1.0, r, fall_n + 2)[1:-1]
    tail[:fall_n] = np.maximum(fall, tail[:fall_n])
    clean[p + 1:] = tail

    f, load = _record(rng, clean, p, noise_N=noise_N, clip_at_zero=clip_at_zero, resolution_N=resolution_N,
                      spikes=spikes, dropouts=dropouts)
    if start_at_preload:  # the record starts at the preload, its travel zeroed there
        j0 = int(np.argmax(clean >= preload_N))
        toe_origin -= x[j0]
        x, f, p = x[j0:] - x[j0], f[j0:], p - j0
        contact = 0.0
    if flat_tail > 0:
        x = np.concatenate([x, np.full(flat_tail, x[-1])])
        f = np.concatenate([f, np.full(flat_tail, f[-1])])
    t = np.arange(x.size) * (step_m / speed_m_s)
    feats = dict(noise_N=noise_N, preload_N=preload_N if start_at_preload else 0.0,
                 clip_at_zero=clip_at_zero, step_m=step_m, exponent=a, softening=b,
                 seating_toe_m=dt_, seating_load_N=ft, cracks=int(cracks), spikes=int(spikes),
                 dropouts=int(dropouts), residual=r, flat_tail=int(flat_tail),
                 approach_m=approach_m, resolution_N=resolution_N)
    return TesterCurve(t, x, f, float(contact), float(x[p] - contact), load, p, toe_origin, feats)


def _record(rng: np.random.Generator, clean: np.ndarray, p: int, *, noise_N: float, clip_at_zero: bool,
            resolution_N: float, spikes: int, dropouts: int) -> tuple[np.ndarray, float]:
    """The recorded force (N) of the noise-free force ``clean`` failing at sample ``p``, and its
    load at ``p``: load-cell noise, no earlier sample above the failure sample, clipping at zero,
    quantisation, then spikes and dropouts more than three samples from ``p``."""
    n = clean.size
    f = clean + rng.normal(0.0, noise_N, n) if noise_N > 0 else clean.copy()
    # the granule fails at its maximum: no earlier recorded sample above the failure sample
    f[p] = max(f[p], clean[p])
    f[:p] = np.minimum(f[:p], f[p] - 2 * max(resolution_N, 1e-9 * abs(float(clean[p]))))
    if clip_at_zero:
        f = np.maximum(f, 0.0)
    if resolution_N > 0:
        f = np.round(f / resolution_N) * resolution_N
    load = float(f[p])
    far = np.flatnonzero(np.abs(np.arange(n) - p) > 3)
    for k in rng.choice(far, size=min(int(spikes), far.size), replace=False):
        f[k] += max(2.0, rng.uniform(0.2, 1.0) * abs(f[k]))
    for k in rng.choice(far, size=min(int(dropouts), far.size), replace=False):
        f[k] = 0.0
    return f, load


def dress_engine_curve(
    rng: np.random.Generator,
    travel_m,
    force_N,
    *,
    drop_fraction: float = 0.3,
    contact_N: float = 0.05,
    step_m: float = 2.5e-6,
    speed_m_s: float = 5e-5,
    approach_m: float = 30e-6,
    after_m: float = 50e-6,
    noise_N: float = 0.05,
    clip_at_zero: bool = True,
    resolution_N: float = 0.01,
    spikes: int = 0,
    dropouts: int = 0,
    flat_tail: int = 0,
) -> TesterCurve:
    """An engine's force-travel curve as a tester records it (SYNTHETIC), with its known crushing point.

    The engine's curve is sampled every ``step_m`` of travel on a grid with one sample on the
    engine's failure record (linear interpolation between records, no force before the record
    starts), from ``approach_m`` before the engine's first contact to ``after_m`` past the
    engine's drop; then the recording artefacts of :func:`tester_curve` (noise, clipping, quantisation,
    spikes, dropouts, a flat tail).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the noise and artefacts.
    travel_m, force_N : array_like, shape (n,)
        The engine's record: platen travel (m, increasing; any origin) and force (N).
    drop_fraction, contact_N : float
        The detector's settings (fraction, N) that found the engine's crushing point: the
        engine's contact threshold (0.05 N times ``granule.force_scale`` for the built-in one).
    step_m, speed_m_s : float
        Travel between samples (m) and crosshead speed (m/s) of the tester.
    approach_m, after_m : float
        Travel recorded before the engine's first contact, and after the record where the
        engine's detector saw the drop (m), as far as the engine's record reaches.
    noise_N, clip_at_zero, resolution_N, spikes, dropouts, flat_tail
        As in :func:`tester_curve`. A spike before failure may be taken for the peak: keep 0.

    Returns
    -------
    TesterCurve
        ``crushing_displacement_m`` is the engine's (from its first contact record to its failure
        record); ``contact_m`` the engine's first contact on the tester's travel, which falls
        between samples; ``crushing_load_N`` the recorded force at the failure sample.

    Raises
    ------
    ValueError
        When the detector finds no crushing point on the engine's curve.
    """
    from ..core.crushing import detect_crushing

    x = np.asarray(travel_m, dtype=float)
    y = np.asarray(force_N, dtype=float)
    cp = detect_crushing(x, y, drop_fraction=drop_fraction, contact_threshold_N=contact_N, source="the engine curve")
    if not cp.found:
        raise ValueError(f"the engine curve has no crushing point: {cp.reason}")
    peak_m, contact = float(x[cp.peak_index]), float(x[cp.contact_index])
    n_pre = int(math.ceil((peak_m - contact + approach_m) / step_m))
    # after_m past the engine's drop record: a drop that the noise-free record shows at one record
    # only may be lost on the tester's grid, and the sustained fall after it must be there
    end_m = min(float(x[-1]), float(x[cp.drop_index]) + after_m)
    n_post = max(int(math.floor((end_m - peak_m) / step_m)), 0)
    grid = peak_m + np.arange(-n_pre, n_post + 1) * step_m
    clean = np.interp(grid, x, y, left=0.0)
    clean[n_pre] = float(y[cp.peak_index])
    f, load = _record(rng, clean, n_pre, noise_N=noise_N, clip_at_zero=clip_at_zero, resolution_N=resolution_N,
                      spikes=spikes, dropouts=dropouts)
    t_x = grid - grid[0]
    if flat_tail > 0:
        t_x = np.concatenate([t_x, np.full(flat_tail, t_x[-1])])
        f = np.concatenate([f, np.full(flat_tail, f[-1])])
    feats = dict(noise_N=noise_N, clip_at_zero=clip_at_zero, step_m=step_m, spikes=int(spikes),
                 dropouts=int(dropouts), flat_tail=int(flat_tail), approach_m=approach_m,
                 resolution_N=resolution_N, engine_load_N=float(y[cp.peak_index]))
    return TesterCurve(np.arange(t_x.size) * (step_m / speed_m_s), t_x, f, contact - float(grid[0]),
                       float(cp.displacement_m), load, n_pre, math.nan, feats)


def random_tester_curve(rng: np.random.Generator, *, seating_toe: bool | None = None) -> TesterCurve:
    """A SYNTHETIC tester curve with every feature drawn at random.

    Ranges: crushing displacement 0.25-0.65 mm, load 15-150 N; speed 0.02-0.1 mm/s sampled at
    10-100 Hz with at most 3 um per sample; noise 0-0.6 % of the load (with the absolute cap of
    0.5 N), clipped at zero in 70 % of the curves; resolution 0, 1 mN or 10 mN; exponent 1-1.6,
    softening 1-2.2; 0-3 cracks of 1-8 %; 0-2 spikes, 0-2 dropouts; approach 5-150 um, or in
    10 % none: the record starts at a preload of 0.1-1 N; a flat tail in 20 %. ``seating_toe``
    (None: in 20 % of the curves) adds a seating toe of 10-40 um to 1-4 % of the load with a
    linear main rise (the case for toe compensation).
    """
    toe = bool(rng.random() < 0.2) if seating_toe is None else bool(seating_toe)
    P = float(rng.uniform(15.0, 150.0))
    while True:
        speed = float(rng.uniform(0.02e-3, 0.1e-3))
        rate = float(rng.choice([10.0, 20.0, 25.0, 50.0, 100.0]))
        if speed / rate <= 3e-6:
            break
    a, b = (1.0, 1.0) if toe else (float(rng.uniform(1.0, 1.6)), float(rng.uniform(1.0, 2.2)))
    return tester_curve(
        rng,
        float(rng.uniform(0.25e-3, 0.65e-3)),
        P,
        step_m=speed / rate,
        speed_m_s=speed,
        approach_m=0.0 if rng.random() < 0.1 else float(rng.uniform(5e-6, 150e-6)),
        preload_N=float(rng.choice([0.1, 0.2, 0.5, 1.0])),
        after_m=float(rng.uniform(10e-6, 150e-6)),
        noise_N=min(0.5, float(rng.uniform(0.0, 0.006)) * P),
        clip_at_zero=bool(rng.random() < 0.7),
        resolution_N=float(rng.choice([0.0, 1e-3, 1e-2])),
        exponent=a,
        softening=b,
        seating_toe_m=float(rng.uniform(10e-6, 40e-6)) if toe else 0.0,
        seating_load_N=float(rng.uniform(0.01, 0.04)) * P if toe else 0.0,
        cracks=int(rng.integers(0, 4)),
        crack_depth=(0.01, 0.08),
        spikes=int(rng.integers(0, 3)),
        dropouts=int(rng.integers(0, 3)),
        flat_tail=int(rng.integers(5, 200)) if rng.random() < 0.2 else 0,
    )


def export_columns(curve: TesterCurve, *, force_unit: str = "N", displacement_unit: str = "mm",
                   compression_negative: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The curve's displacement and force columns as a tester writes them.

    Parameters
    ----------
    curve : TesterCurve
    force_unit : {"N", "kN", "mN"}
    displacement_unit : {"mm", "um", "m"}
    compression_negative : bool
        Write travel and force negative in compression (MTS does).

    Returns
    -------
    (ndarray, ndarray)
        Displacement and force in those units.
    """
    fs = {"N": 1.0, "kN": 1e-3, "mN": 1e3}[force_unit]
    ds = {"mm": 1e3, "um": 1e6, "m": 1.0}[displacement_unit]
    sign = -1.0 if compression_negative else 1.0
    return sign * curve.displacement_m * ds, sign * curve.force_N * fs
