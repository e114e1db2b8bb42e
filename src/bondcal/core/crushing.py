"""The crushing-point detector shared by measured curves and DEM runs.

Definition (the paper's "ultimate crushing displacement and load"): the crushing point is the
highest force before the first significant failure, a fall below ``(1 - drop_fraction)`` times
the running peak since first contact; its displacement is the travel from first contact, where
the loading curve reaches ``contact_threshold_N``. Tester curves add load-cell noise (often
clipped at zero, so also before contact), spikes, dropouts and small cracks, so the rules are
scaled by the curve's own noise floor (docs/targets.md explains them with figures):

1. **Noise floor** ``sigma``: ``1.4826 MAD / sqrt(6)`` of the second differences of the force
   (a smooth curve hardly has any; white noise gives them ``sqrt(6) sigma``); triples of equal
   samples (exact zeros before contact, a flat tail) are left out.
2. **Glitches**: a sample further than ``GLITCH_FACTOR * max(sigma, local step)`` from the
   median of the five around it (a Hampel filter; local step: the median absolute first
   difference over 21 samples) is a spike or a dropout, and the search uses that median instead;
   a peak reached smoothly and followed by a sustained fall is kept. The reported load is always
   a recorded sample.
3. **Loading** starts at the first of ``sustain_samples`` samples in a row at or above
   ``max(contact_threshold_N, noise_factor * sigma)`` above the baseline, or at a sample another
   ``noise_factor * sigma`` above that (the baseline is the median force of the first third
   before it when that differs clearly from zero, an untared load cell; else 0; an offset above
   the loading level is found from the record's flat starting level, and after a tare step
   between two flat levels from the level after it, :func:`_baseline`).
4. **First contact**: when the force, once at the threshold, stays there until the loading (a
   clean curve, DEM), contact is that first sample at or above the threshold, as in the plain
   definition, unless it is recorded in steps coarser than the threshold (:func:`force_step`),
   which jump past it. Otherwise (and then) noise crosses the threshold: a power law ``A (x - x0)^n`` (``n`` 1 to
   2.5, the Hertz-like toe of a granule) is fitted to the rise from ``TOE_FIT_RANGE[0] * sigma``
   up to ``TOE_FIT_RANGE[1]`` of the peak, and first contact is where it reaches the threshold
   (if the fit fails, where a moving average of the force leaves the pre-contact band).
5. **Crushing**: the first fall below ``(1 - drop_fraction)`` times the running peak that is
   deeper than ``noise_factor * sigma`` (``drop_fraction * peak >= noise_factor * sigma``) and
   either holds for ``sustain_samples`` samples (or to the end of the curve) or lies more than
   ``noise_factor * sigma`` below the drop level without the force regaining the peak within the
   next ``sustain_samples`` samples. Pre-drops smaller than ``drop_fraction`` never count.
6. **Toe compensation** (optional, ASTM D695 and testers' software): the displacement origin is
   where the steepest straight part of the loading curve, extended back, meets zero force.

On a noise-free curve (exact zeros before contact, DEM runs) rules 1-5 reduce to the plain
definition: contact is the first sample at or above the threshold and crushing the first sample
below the drop level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputFileError

#: Default multiple of the noise floor that the loading level and a drop must exceed.
NOISE_FACTOR = 5.0
#: Default number of samples in a row that the loading and a drop must hold.
SUSTAIN_SAMPLES = 3
#: A sample further than this many local steps from its 5-sample median is a glitch.
GLITCH_FACTOR = 3.0
#: ... and a gross glitch (not a sharp dip of the curve itself) beyond this many.
GROSS_GLITCH_FACTOR = 10.0
#: The toe fit uses the rise from this many noise floors up to this fraction of the peak.
TOE_FIT_RANGE = (2.0, 0.2)
#: A backward jump of the travel by more than this fraction of its range is a reset.
RESET_FRACTION = 0.05
#: Toe compensation: each slope spans this fraction of the loading samples; spans within
#: ``_TOE_STEEP`` of the steepest form the straight part.
_TOE_SPAN, _TOE_STEEP = 0.2, 0.9
#: Largest noise floor and contact threshold (N) and noise factor a caller may give (a study's
#: ``[target]`` bounds; 1e308 overflowed the glitch filter's tolerances to infinity).
MAX_FORCE_OPTION_N, MAX_NOISE_FACTOR = 1e7, 1e3
#: Exponents tried by the toe fit.
_EXPONENTS = np.arange(1.0, 2.51, 0.1)


@dataclass(frozen=True)
class CrushingPoint:
    """Result of :func:`detect_crushing`.

    Attributes
    ----------
    found : bool
        True when a peak followed by the required drop exists.
    displacement_m : float
        Travel from the origin (first contact, or the toe-compensated origin) to the peak (m);
        NaN when not found.
    load_N : float
        Recorded force at the peak (N); NaN when not found.
    peak_index : int
        Index of the peak sample (-1 when not found).
    contact_index : int
        First sample at or after first contact (-1 when the force never reaches the threshold).
    drop_index : int
        First sample of the drop (-1 when not found).
    reason : str
        Why nothing was found ("" when found).
    noise_floor_N : float
        Noise floor the rules used (N): estimated, or the one given.
    contact_m : float
        Travel at first contact (m), in the curve's coordinate after :func:`orient`: the contact
        sample's, or where the fitted toe reaches the threshold on a noisy curve; NaN without
        contact.
    origin_m : float
        Travel the displacement counts from (m): ``contact_m``, or the toe-compensated origin.
    toe_compensated : bool
        True when ``origin_m`` is the toe-compensated origin.
    """

    found: bool
    displacement_m: float
    load_N: float
    peak_index: int
    contact_index: int
    drop_index: int
    reason: str = ""
    noise_floor_N: float = 0.0
    contact_m: float = math.nan
    origin_m: float = math.nan
    toe_compensated: bool = False


def noise_floor(force_N) -> float:
    """Robust standard deviation of the force noise (N), from the curve itself.

    ``1.4826 * MAD(d2) / sqrt(6)`` with ``d2`` the second differences, which a smooth loading
    curve hardly changes while white noise of standard deviation ``s`` gives them ``sqrt(6) s``.
    Triples of equal samples are left out (exact zeros, flat tails, saturation); spikes, the
    crushing drop and cracks are too few to move the median.

    Parameters
    ----------
    force_N : array_like, shape (n,)

    Returns
    -------
    float
        0.0 for fewer than three informative triples.
    """
    f = np.asarray(force_N, dtype=float)
    if f.size < 5:
        return 0.0
    a, b, c = f[:-2], f[1:-1], f[2:]
    with np.errstate(over="ignore"):  # a spike near the float range: an infinite d2, which the median ignores
        d2 = (c - b) - (b - a)
    d2 = d2[~((a == b) & (b == c))]
    if d2.size < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


#: The force's sign is judged on its third largest and third smallest samples (on a curve of at least
#: 10): a dropout or spike of one or two samples beyond the peak (a load-cell glitch of -70 N on a
#: 58 N curve) negated the whole curve, which was then refused as never reaching first contact.
_SIGN_SAMPLES = 3


def orientation(displacement, force) -> tuple[bool, bool]:
    """Whether to negate the travel and the force for compression positive and travel increasing.

    The force is negated when ``-min > max``, ``min`` and ``max`` taken without the two samples
    at each extreme (:data:`_SIGN_SAMPLES`) on a curve of at least 10. The travel is negated when, at the peak of the
    compressive force, it lies below its start: the direction it moved while the granule was
    loaded. (Its furthest point decides only when it has not moved by the peak: a return stroke
    after the test may go further back than the test went forward, beyond the start.)

    Parameters
    ----------
    displacement : array_like, shape (n,)
        Travel (any length unit, any origin).
    force : array_like, shape (n,)
        Force, finite.

    Returns
    -------
    (bool, bool)
        Negate the travel, negate the force.
    """
    x = np.asarray(displacement, dtype=float)
    f = np.asarray(force, dtype=float)
    k = _SIGN_SAMPLES - 1 if f.size >= 10 else 0
    flip_f = bool(f.size) and bool(-np.partition(f, k)[k] > np.partition(f, f.size - 1 - k)[f.size - 1 - k])
    flip_x = False
    if x.size > 1:
        moved = x[int(np.argmax(-f if flip_f else f))] - x[0]
        if moved == 0:
            moved = x[int(np.argmax(np.abs(x - x[0])))] - x[0]
        flip_x = bool(moved < 0)
    return flip_x, flip_f


def orient(displacement, force) -> tuple[np.ndarray, np.ndarray]:
    """The curve with compression positive and travel increasing (the readers' rule,
    :func:`orientation`)."""
    x = np.asarray(displacement, dtype=float)
    f = np.asarray(force, dtype=float)
    flip_x, flip_f = orientation(x, f)
    return (-x if flip_x else x), (-f if flip_f else f)


def detect_crushing(
    displacement_m,
    force_N,
    *,
    drop_fraction: float = 0.3,
    contact_threshold_N: float = 0.05,
    source: str = "curve",
    noise_floor_N: float | None = None,
    noise_factor: float = NOISE_FACTOR,
    sustain_samples: int = SUSTAIN_SAMPLES,
    toe_compensation: bool = False,
) -> CrushingPoint:
    """Find the crushing point of a force-displacement curve.

    Parameters
    ----------
    displacement_m : array_like, shape (n,)
        Platen travel (m), increasing with compression (a curve whose travel runs negative is
        mirrored). Its origin does not matter.
    force_N : array_like, shape (n,)
        Compressive force (N), positive in compression (a curve written with compression
        negative, ``-min > max``, is negated).
    drop_fraction : float
        Relative drop after the peak that marks crushing, in (0, 1).
    contact_threshold_N : float
        Force that defines first contact (N).
    source : str
        Name of the curve for messages.
    noise_floor_N : float or None
        Standard deviation of the force noise (N); None estimates it (:func:`noise_floor`).
    noise_factor : float
        Multiple of the noise floor that the loading level and a drop must exceed.
    sustain_samples : int
        Samples in a row that the loading and a drop must hold.
    toe_compensation : bool
        Count the displacement from the toe-compensated origin (the steepest straight part of
        the loading curve extended back to zero force) instead of from first contact.

    Returns
    -------
    CrushingPoint
        ``found`` is False, with ``reason``, when there is no contact, no rise above the noise,
        no significant drop, or the travel jumps back (several specimens in one curve).

    Raises
    ------
    InputFileError
        When the arrays differ in length, are empty or contain NaN, or an option is out of range.

    Notes
    -----
    About 90 lines of code in one function on purpose: its steps (checks, floor, contact, rise,
    peak, toe) read as the rule's text above in order and share the same index arithmetic; the
    reusable parts (:func:`noise_floor`, :func:`_deglitch`, :func:`_held`) are functions of their own.
    """
    x = np.asarray(displacement_m, dtype=float)
    f = np.asarray(force_N, dtype=float)
    if x.ndim != 1 or x.shape != f.shape or x.size == 0:
        raise InputFileError(
            f"{source}: displacement and force must be 1-D arrays of equal length; "
            f"got shapes {x.shape} and {f.shape}."
        )
    for name, a in (("displacement", x), ("force", f)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputFileError(f"{source}: {name} is not finite at sample {bad[0]} ({a[bad[0]]!r}).")
    if not 0.0 < drop_fraction < 1.0:
        raise InputFileError(f"{source}: drop_fraction must be in (0, 1), got {drop_fraction!r}.")
    if not (isinstance(noise_factor, (int, float)) and 0 < noise_factor < math.inf):
        raise InputFileError(f"{source}: noise_factor must be a positive number, got {noise_factor!r}.")
    if (isinstance(sustain_samples, bool) or not isinstance(sustain_samples, (int, np.integer))
            or sustain_samples < 1):
        raise InputFileError(f"{source}: sustain_samples must be an integer >= 1, got {sustain_samples!r}.")
    if noise_floor_N is not None and not (isinstance(noise_floor_N, (int, float))
                                          and 0 <= noise_floor_N < math.inf):
        raise InputFileError(f"{source}: noise_floor_N must be a number >= 0, got {noise_floor_N!r}.")
    m = min(int(sustain_samples), max(f.size, 1))  # more than the curve holds is "to its end": the same rules
    thr = float(contact_threshold_N)

    x, f = orient(x, f)
    sigma = noise_floor(f) if noise_floor_N is None else float(noise_floor_N)

    def none(reason, c=-1, contact=math.nan):
        return CrushingPoint(False, math.nan, math.nan, -1, c, -1, reason, sigma, contact, contact)

    if x.size > 1:
        steps = np.diff(x)
        k = int(np.argmin(steps))
        if -steps[k] > RESET_FRACTION * float(x.max() - x.min()):
            return none(f"the travel jumps back from {x[k] * 1e3:.4g} mm to {x[k + 1] * 1e3:.4g} mm "
                        f"at sample {k + 1}: several specimens in one curve? give each its own "
                        f"file or a specimen column")

    g, h = _deglitch(f, sigma, thr, m)

    # --- loading: the first sustained rise well above the noise ---------------------------
    rise = max(thr, noise_factor * sigma)

    def loading(level):  # held for m samples, or beyond the noise's reach at once
        return np.flatnonzero(_held(g >= level, m) | (g >= level + noise_factor * sigma))

    base, loaded = _baseline(g, loading, rise, thr, sigma)
    if not loaded.size:
        if not (g >= base + thr).any():
            return none(f"force never reaches the contact threshold {thr:g} N")
        return none(f"the force never rises clearly out of the noise (noise floor {sigma:.3g} N: "
                    f"no {m} samples in a row at {base + rise:.4g} N)")
    s = int(loaded[0])

    # --- first contact ---------------------------------------------------------------------
    over = g[: s + 1] >= base + thr
    first = int(np.argmax(over))
    if over[first:].all() and not force_step(f) > thr:  # (a force in steps coarser than the threshold
        # jumps past it: the toe fit below finds where the loading reaches it)
        c, contact = first, float(x[first])  # the plain rule: the first sample at the threshold
    else:
        c, contact = _noisy_contact(x, g, h, s, base, thr, sigma, drop_fraction, noise_factor, m)

    # --- crushing: the first significant, sustained drop -----------------------------------
    hit = _first_drop(g, h, c, drop_fraction, sigma, noise_factor, m)
    if hit is None:
        tail = g[c:]
        k = int(np.argmax(tail))
        peak = float(f[c + k])
        if drop_fraction * (float(tail[k]) - base) < noise_factor * sigma:
            q = force_step(f)
            steps = (f"; the force is recorded in steps of {q:.4g} N ({q / max(peak, q):.0%} of the peak), which "
                     f"the noise floor measures: record the force finer (or give --noise-floor)" if q > thr else "")
            return none(f"no drop of {drop_fraction:.0%} after the peak stands out of the noise "
                        f"(peak {peak:.4g} N, noise floor {sigma:.3g} N){steps}", c, contact)
        where = ("at the end of the curve" if k >= tail.size - m
                 else f"at sample {c + k} of {f.size}, and the force stays above "
                      f"{(1 - drop_fraction) * float(tail[k]):.4g} N after it")
        return none(f"no drop of {drop_fraction:.0%} after the peak (peak {peak:.4g} N {where})",
                    c, contact)
    p, d = hit
    origin, toe = contact, False
    if toe_compensation:
        o = _toe_origin(x, g, c, p, base)
        if o is not None and x[0] - (x[p] - contact) <= o < x[p]:
            origin, toe = o, True
    return CrushingPoint(True, float(x[p] - origin), float(f[p]), p, c, d, "", sigma, contact,
                         origin, toe)


# --- the steps ----------------------------------------------------------------------------

def _baseline(g: np.ndarray, loading, rise: float, thr: float, sigma: float) -> tuple[float, np.ndarray]:
    """``(baseline force, loaded samples)``: the levels count from 0, or from the median of the
    first third of the samples before the loading when it lies clearly away from zero (an untared
    load cell). ``loading(level)`` gives the samples loaded at ``level``.

    The loading is first looked for from zero. When it starts too early for that rule (within 30
    samples: a record starting at or above the loading level, an offset larger than it), it is
    looked for again from the record's starting level (the median of its first 5 samples), and
    that baseline is taken only when the start before it is flat: a straight line through the
    first two thirds of it rises by less than ``_FLAT_DRIFT`` of the loading level (a record that
    starts at a preload rises at once, by 0.6-0.9 of it). A record that starts at 0 (every DEM
    curve) gets the first search's answer unchanged.
    """
    loaded = loading(rise)
    base = _pre_median(g, loaded, thr, sigma, rise=rise)
    if base is None and loaded.size and loaded[0] < 30 and g.size >= 5:
        start = float(np.median(g[:5]))
        again = loading(start + rise)
        k = 2 * (int(again[0]) // 3) if again.size else 0
        base = _pre_median(g, again, thr, sigma, _SHORT_PRE if start >= rise else _MIN_PRE,
                           flat=k if start >= rise else 0, rise=rise)
        if base is not None and np.polyfit(np.arange(k), g[:k], 1)[0] * k >= _FLAT_DRIFT * rise:
            base = None
        if base is None and start >= rise and again.size:  # a short start the line's drift failed on
            n = flat_start(g[: int(again[0]) + 3], rise, sigma)
            base = float(np.median(g[:n])) if n else None
    step = _last_step(g, rise)
    if step is not None:  # tared or zeroed during the approach: the loading rises from the last level
        i, level = step
        again = loading(level + rise)
        again = again[again >= i]
        if again.size:
            return level, again
    if base is None:
        return 0.0, loaded
    return base, loading(base + rise)


#: Samples each side of a level step must hold flat (:func:`_last_step`; a multiple of 5).
_STEP_SIDE = 20
#: ... and the highest level of a step taken as a tare, as a fraction of the loading range above the
#: lowest level before the peak.
_STEP_MAX = 0.25


def _last_step(g: np.ndarray, rise: float) -> tuple[int, float] | None:
    """``(index, level after)`` of the last step between two flat levels before the peak, or None.

    A step: the medians of the 5 samples before and after a sample differ by more than ``rise``
    while each side holds flat over :data:`_STEP_SIDE` samples (its 5-sample medians within
    half of ``rise``: along a ramp they differ as much as across the jump, so no ramp is a step,
    nor a kink of a noisy toe), and both
    levels lie in the lowest :data:`_STEP_MAX` of the range from the lowest level before the peak
    to the peak (not the crushing drop, nor a crack higher on the curve). The level after it is the median of the samples from
    the step to the loading (at least :data:`_STEP_SIDE`)."""
    w = _STEP_SIDE
    p = int(np.argmax(g))
    if p < 2 * w + 5:
        return None
    m5 = np.median(np.lib.stride_tricks.sliding_window_view(g[:p], 5), axis=1)  # m5[j]: g[j:j+5]
    i = np.arange(w, m5.size - w + 5)
    left = np.stack([m5[i - w + 5 * q] for q in range(w // 5)])    # the side's 5-sample medians
    right = np.stack([m5[i + 5 * q] for q in range(w // 5)])
    l2, r1 = left[-1], right[0]
    floor = float(m5.min())  # the lowest level before the peak
    hit = ((np.abs(r1 - l2) > rise) & (np.ptp(left, axis=0) < rise / 2) & (np.ptp(right, axis=0) < rise / 2)
           & (np.maximum(l2, r1) - floor <= _STEP_MAX * (g[p] - floor)))
    if not hit.any():
        return None
    k = int(i[np.flatnonzero(hit)[-1]])
    level = float(r1[np.flatnonzero(hit)[-1]])
    after = np.flatnonzero(g[k:p] > level + rise)
    end = k + (int(after[0]) if after.size else p - k)
    return k, float(np.median(g[k: max(end, k + w)]))


#: A start whose straight-line rise before the loading is below this fraction of the loading level
#: is flat: an offset, not a preload that rises at once.
_FLAT_DRIFT = 0.4


#: Samples the baseline's median takes at least: 10, or 5 on a record that starts at or above the
#: loading level (an offset larger than it, checked flat by :func:`_baseline`), whose approach may be
#: short (10 um at 1 um a sample: its travel counted from the record's start, 11-12 um long); there
#: the first 5 samples of the start checked flat, when it holds them.
_MIN_PRE, _SHORT_PRE = 10, 5


def _pre_median(g: np.ndarray, loaded: np.ndarray, thr: float, sigma: float, least: int = _MIN_PRE,
                flat: int = 0, rise: float = math.inf) -> float | None:
    """The median of the first third of the samples before ``loaded[0]`` (no toe yet) when there
    are at least ``least`` of them and it lies clearly away from zero (an untared load cell), else
    None. ``flat``: samples at the start already checked flat; when they hold ``least`` and the
    third does not, the first ``least`` give the median (an approach of 8-14 samples).

    When the middle third's median lies more than ``rise`` (the loading level) from it, the
    approach changed level before the loading, which its toe cannot do (the toe is below the
    loading level, and only rises): the load cell was tared or zeroed during the record (-2 N
    for 20 samples, then 0), and the middle third's level, the one nearer the loading, is taken
    (the first third's counted the travel from the step: 80-90 um long)."""
    if not loaded.size:
        return None
    third = int(loaded[0]) // 3
    pre = g[:third]
    if pre.size < least <= flat:  # the first samples of a start checked flat over ``flat`` of them
        pre = g[:least]
    if pre.size < least:
        return None
    med = float(np.median(pre))
    mid = g[third: 2 * third]
    if mid.size >= least and abs(float(np.median(mid)) - med) > rise:  # a step before the loading
        pre, med = mid, float(np.median(mid))
    return med if abs(med) > max(thr, 4.0 * sigma / math.sqrt(pre.size)) else None


#: A force recorded in steps holds a level for several samples: at least this share of the
#: changes between loaded samples are none (a straight ramp on a uniform grid has steps, but none).
_STEP_HOLD = 0.1


def force_step(force_N) -> float:
    """The step a force recorded in steps rises in (N): the smallest change between samples, when
    every sample is a whole number of it (to 1e-6 of it) and the loaded samples hold their level
    up to the peak in at least :data:`_STEP_HOLD` of their changes (a staircase); else 0.0 (a force recorded with a
    finer resolution than its changes, every DEM curve)."""
    f = np.asarray(force_N, dtype=float)
    d = np.abs(np.diff(f))
    loaded = (f[:-1] != 0) & (f[1:] != 0)
    loaded[int(np.argmax(f)):] = False  # the rise: not a flat tail after the test
    moved = d[d > 0]
    if not moved.size or not np.count_nonzero(d[loaded] == 0) >= _STEP_HOLD * max(np.count_nonzero(loaded), 1):
        return 0.0
    q = float(moved.min())
    r = f / q
    return q if bool(np.all(np.abs(r - np.round(r)) <= 1e-6 * np.maximum(1.0, np.abs(r)) + 1e-6)) else 0.0


def change_point(force_N) -> int:
    """Where a flat start meets a rise: the ``tau`` of the least-squares fit
    ``F_i = b`` for ``i < tau``, ``b + a (i - tau)`` for ``i >= tau`` (a constant, then a straight
    branch of at least 3 samples), over every ``tau`` at once from cumulative sums.

    Parameters
    ----------
    force_N : array_like, shape (n,)
        The samples from the record's start to a little into the rise (N).

    Returns
    -------
    int
        The number of samples of the flat part (0: the fit is a straight line from the start);
        0 for fewer than 4 samples.
    """
    f = np.asarray(force_N, dtype=float)
    n = f.size
    if n < 4:
        return 0
    f = f - float(np.median(f))  # the same fit (it has a constant), without the offset's rounding
    top = float(np.max(np.abs(f)))
    if not math.isfinite(top) or top == 0.0:
        return 0
    if top > 1e100:  # f * f would overflow (a program's 4.9e301 N); the argmin does not depend on the scale
        f = f / top
    i = np.arange(n, dtype=float)
    tail_f = np.cumsum(f[::-1])[::-1]          # sum of f_j, j >= tau
    tail_if = np.cumsum((i * f)[::-1])[::-1]   # sum of j f_j, j >= tau
    tau = np.arange(n - 2)
    m = n - tau.astype(float)                  # samples of the branch; u_j = j - tau there
    su, suu = m * (m - 1) / 2, (m - 1) * m * (2 * m - 1) / 6
    sf, suf = float(f.sum()), tail_if[tau] - tau * tail_f[tau]
    a = (n * suf - su * sf) / (n * suu - su * su)
    b = (sf - a * su) / n
    sse = float((f * f).sum()) - b * sf - a * suf
    return int(np.argmin(sse))


#: A flat start whose straight line rises by more than this many of its own standard deviations on
#: noise, and this fraction of the loading level, is the loading itself (:func:`flat_start`).
_START_DRIFT, _START_DRIFT_LEVEL = 3.0, 0.1


def flat_start(force_N, level: float, sigma: float, least: int = 5) -> int:
    """Samples of the flat start of ``force_N`` (its first samples, up to a little into the rise),
    or 0 when there is none: the :func:`change_point` of a constant then a straight rise, when it
    leaves at least ``least`` samples flat and a straight line through them rises by no more than
    :data:`_START_DRIFT` of its standard deviation on white noise of ``sigma``,
    ``sigma sqrt(12 (k - 1) / (k (k + 1)))`` for k samples, or :data:`_START_DRIFT_LEVEL` of
    ``level`` (the loading level): a record that starts in the loading rises from its first samples.
    """
    f = np.asarray(force_N, dtype=float)
    k = change_point(f)
    if k < max(least, 2):
        return 0
    drift = np.polyfit(np.arange(k), f[:k], 1)[0] * (k - 1)
    spread = sigma * math.sqrt(12.0 * (k - 1) / (k * (k + 1)))
    return 0 if drift > max(_START_DRIFT * spread, _START_DRIFT_LEVEL * level) else k


def _windowed_median(v: np.ndarray, half: int) -> np.ndarray:
    """Median of ``v`` over the ``2 half + 1`` samples around each one (at the ends, over the
    first or last ``2 half + 1``)."""
    w = 2 * half + 1
    if v.size < w:
        return np.full(v.size, float(np.median(v)) if v.size else 0.0)
    med = np.median(np.lib.stride_tricks.sliding_window_view(v, w), axis=1)
    return np.concatenate([np.full(half, med[0]), med, np.full(half, med[-1])])


def _deglitch(f: np.ndarray, sigma: float, floor_N: float, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Spikes and dropouts replaced by the median of the five samples around them.

    A sample is a glitch when it lies further from that median than ``GLITCH_FACTOR`` times
    ``max(sigma, local step)`` and than ``floor_N``; the local step is the median absolute first
    difference over the 21 samples around it. A sample above its median that was reached by a
    rise of less than ``GROSS_GLITCH_FACTOR`` local steps, and that the force then stays well
    below for ``m`` samples, is a peak before a drop and is kept; so is the last sample (a record
    may stop right after the crushing drop).

    Returns
    -------
    g : ndarray
        Every glitch replaced (for the running peak, the fits and first contact).
    h : ndarray
        Only gross glitches (beyond ``GROSS_GLITCH_FACTOR`` local steps) replaced: the force a
        fall is judged on, since a sharp dip of a few local steps (DEM curves have them) may be
        the crushing.
    """
    if f.size < 5:
        return f.copy(), f.copy()
    med = _windowed_median(f, 2)
    d = np.abs(np.diff(f))
    step = _windowed_median(np.concatenate([d, d[-1:]]), 10)
    step = np.maximum(step, np.concatenate([step[:1], step[:-1]]))  # differences on both sides
    unit = np.maximum(sigma, step)
    tol = np.maximum(GLITCH_FACTOR * unit, floor_N)
    dev = f - med
    bad = np.abs(dev) > tol
    bad[-1] = False  # the last sample may be a real drop where the record stops
    for i in np.flatnonzero(bad & (dev > 0)):
        after = f[i + 1: i + 1 + m]
        if (after.size and after.max() < med[i] - tol[i]
                and f[i] - f[i - 1] < GROSS_GLITCH_FACTOR * unit[i]):
            bad[i] = False  # reached smoothly, then the force falls and stays down: a peak
    gross = bad & (np.abs(dev) > GROSS_GLITCH_FACTOR * unit)
    return np.where(bad, med, f), np.where(gross, med, f)


def _held(mask: np.ndarray, m: int, *, to_end: bool = True) -> np.ndarray:
    """True at ``k`` where ``mask[k : k + m]`` is all True (past the end counts as True when
    ``to_end``: a curve that ends there cannot contradict it)."""
    if m <= 1:
        return mask.copy()
    pad = np.concatenate([mask, np.full(m - 1, to_end)])
    return np.lib.stride_tricks.sliding_window_view(pad, m).all(axis=1)


def _moving_mean(f: np.ndarray, half: int) -> np.ndarray:
    """Centred moving average over ``2 half + 1`` samples (fewer at the ends)."""
    cs = np.concatenate([[0.0], np.cumsum(f)])
    i = np.arange(f.size)
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, f.size)
    return (cs[hi] - cs[lo]) / (hi - lo)


def _noisy_contact(x, g, h, s, base, thr, sigma, drop, factor, m) -> tuple[int, float]:
    """First contact of a curve whose noise crosses the threshold: ``(index, travel)``.

    The toe above the noise, from ``TOE_FIT_RANGE[0] * sigma`` to ``TOE_FIT_RANGE[1]`` of the
    peak, is fitted with a power law and first contact is where the law reaches ``thr``; when the
    fit fails, the last sample before the loading ``s`` at which a moving average of the force is
    still within the pre-contact band, plus one.
    """
    hit = _first_drop(g, h, s, drop, sigma, factor, m)
    top = hit[0] if hit else s + int(np.argmax(g[s:]))
    half = int(min(10, max(1, (top - s) // 100)))
    sm = _moving_mean(g, half)

    f_lo = base + max(thr, TOE_FIT_RANGE[0] * sigma)
    f_hi = base + max(4.0 * (f_lo - base), TOE_FIT_RANGE[1] * (float(g[top]) - base))
    hi = s + int(np.argmax(sm[s: top + 1] >= f_hi))
    under = np.flatnonzero(sm[:hi] < f_lo)
    lo = int(under[-1]) + 1 if under.size else 0
    if hi - lo >= 5:
        fit = _toe_fit(x, g, lo, hi, base)
        if fit is not None and x[lo] - 3.0 * (x[hi] - x[lo]) <= fit[0] <= x[lo]:
            x0, amp, n = fit
            contact = min(max(x0 + (thr / amp) ** (1.0 / n), float(x[0])), float(x[lo]))
            # the first sample at or after it, before the fit range (a binary search of the whole
            # travel fails on a return stroke after the test, which is not monotone)
            return int(np.argmax(x[: lo + 1] >= contact)), contact

    pre = sm[half: max(half, s // 2)]
    if pre.size >= max(10, 2 * half + 1):
        mu = float(np.median(pre))
        band = mu + 1.4826 * float(np.median(np.abs(pre - mu)))
    else:
        band = base + sigma / math.sqrt(2 * half + 1)
    at_base = np.flatnonzero(sm[:s] <= max(base + thr, band))
    c = int(at_base[-1]) + 1 if at_base.size else 0
    return c, float(x[c])


def _toe_fit(x: np.ndarray, g: np.ndarray, lo: int, hi: int,
             base: float) -> tuple[float, float, float] | None:
    """The power law ``g - base = A (x - x0)^n`` fitted to samples ``lo..hi``: ``(x0, A, n)``.

    More than 400 samples are averaged in blocks to about 200. For each exponent ``n`` from 1
    to 2.5 a straight line through ``(g - base)^(1/n)`` against ``x`` (a power law is straight
    there) starts ``A`` and ``x0``, and four Gauss-Newton steps
    refine them by least squares in force (the straightened noise is biased at low force); the
    exponent whose curve is closest to the samples wins.
    """
    xs, fs = x[lo: hi + 1], g[lo: hi + 1] - base
    if xs.size > 400:  # means of blocks: the same curve, less work
        q = xs.size // 200
        xs, fs = _block_mean(xs, q), _block_mean(fs, q)
    keep = fs > 0
    xs, fs = xs[keep], fs[keep]
    if xs.size < 5:
        return None
    xc = float(xs.mean())
    xm = xs - xc
    span, sxx = float(xs[-1] - xs[0]), float((xm * xm).sum())
    if not (span > 0 and sxx > 0):
        return None
    n = _EXPONENTS[:, None]
    y = fs[None, :] ** (1.0 / n)
    b = (y * xm).sum(axis=1) / sxx
    ok = b > 0
    b = np.where(ok, b, 1.0)
    x0 = np.minimum(xc - y.mean(axis=1) / b, xs[0])
    amp = b ** _EXPONENTS
    for _ in range(4):
        dd = xs[None, :] - x0[:, None]
        pos = dd > 0
        dp = np.where(pos, dd, 1.0)
        u = np.where(pos, dp ** n, 0.0)
        jx = -amp[:, None] * np.where(pos, n * dp ** (n - 1.0), 0.0)
        r = fs[None, :] - amp[:, None] * u
        haa, hax, hxx = (u * u).sum(1), (u * jx).sum(1), (jx * jx).sum(1)
        ga, gx = (u * r).sum(1), (jx * r).sum(1)
        det = haa * hxx - hax * hax
        good = det > 0
        det = np.where(good, det, 1.0)
        amp = np.maximum(amp + np.where(good, (hxx * ga - hax * gx) / det, 0.0), 1e-300)
        step = np.where(good, (haa * gx - hax * ga) / det, 0.0)
        x0 = np.minimum(x0 + np.clip(step, -0.5 * span, 0.5 * span), xs[0])
    dd = xs[None, :] - x0[:, None]
    u = np.where(dd > 0, np.where(dd > 0, dd, 1.0) ** n, 0.0)
    sse = ((fs[None, :] - amp[:, None] * u) ** 2).sum(axis=1)
    sse[~ok | ~np.isfinite(sse)] = np.inf
    k = int(np.argmin(sse))
    if not np.isfinite(sse[k]):
        return None
    return float(x0[k]), float(amp[k]), float(_EXPONENTS[k])


def _first_drop(g: np.ndarray, h: np.ndarray, c: int, drop: float, sigma: float, factor: float,
                m: int) -> tuple[int, int] | None:
    """``(peak index, drop index)`` of the first significant drop after ``c``, or None.

    The running peak is taken on ``g`` (no glitches), the fall on ``h`` (no gross glitches).
    """
    gc, hc = g[c:], h[c:]
    run = np.maximum.accumulate(gc)
    level = (1.0 - drop) * run
    below = hc < level
    if sigma > 0:
        below &= drop * run >= factor * sigma
    # deeper below the level than the noise reaches, and the peak not regained at once
    deep = hc < level - factor * sigma
    if deep.any():
        ahead = np.concatenate([gc[1:], np.full(m, -np.inf)])
        regain = np.lib.stride_tricks.sliding_window_view(ahead, m).max(axis=1)[: gc.size]
        deep &= regain < run - factor * sigma
    hits = np.flatnonzero(below & (_held(below, m) | deep))
    if not hits.size:
        return None
    d = int(hits[0])
    return c + int(np.argmax(gc[:d])), c + d


def _block_mean(v: np.ndarray, q: int) -> np.ndarray:
    """Means of consecutive blocks of ``q`` samples (a last partial block dropped)."""
    k = v.size // q
    return v[: k * q].reshape(k, q).mean(axis=1)


def _toe_origin(x: np.ndarray, g: np.ndarray, c: int, p: int, base: float) -> float | None:
    """Toe-compensated origin: where the steepest straight part of the loading ``c..p``,
    extended back, meets the baseline force ``base``.

    Slopes are taken over spans of a fifth of the loading samples from every start; their
    running median over a fifth of the starts is robust to a crack and its recovery. The spans
    whose running median is within 10 % of the steepest are the straight part: its slope is
    their median slope, its intercept the median of ``g - slope x`` over the samples they cover.
    """
    xs, fs = x[c: p + 1], g[c: p + 1]
    if xs.size > 600:
        q = xs.size // 300
        xs, fs = _block_mean(xs, q), _block_mean(fs, q)
    n = xs.size
    w = max(3, int(round(_TOE_SPAN * n)))
    if n < w + 3:
        return None
    dx = xs[w:] - xs[:-w]
    ok = dx > 0
    if not ok.any():
        return None
    slopes = np.where(ok, (fs[w:] - fs[:-w]) / np.where(ok, dx, 1.0), -np.inf)
    running = _windowed_median(slopes, max(1, w // 2))
    top = float(running.max())
    if not (top > 0 and math.isfinite(top)):
        return None
    steep = np.flatnonzero(running >= _TOE_STEEP * top)
    slope = float(np.median(slopes[steep]))
    edges = np.zeros(n + w + 2)
    np.add.at(edges, steep, 1.0)
    np.add.at(edges, steep + w + 1, -1.0)
    cover = np.cumsum(edges)[:n] > 0
    icpt = float(np.median(fs[cover] - slope * xs[cover]))
    return (base - icpt) / slope
