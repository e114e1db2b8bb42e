"""Calibration targets from repeat compression tests: crushing points and their statistics.

Each curve's crushing point comes from the one shared detector,
:func:`bondcal.core.crushing.detect_crushing` (the DEM engine uses the same one). Across the repeats
the targets are the means, with the sample standard deviation and a Student-t 95 % confidence
interval of the mean, as the paper averaged its 20 repeats. With ``features=True`` the same
statistics are taken of every curve feature (:mod:`bondcal.core.features`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from ..core.crushing import (
    MAX_FORCE_OPTION_N,
    MAX_NOISE_FACTOR,
    NOISE_FACTOR,
    SUSTAIN_SAMPLES,
    detect_crushing,
    flat_start,
    orient,
)
from ..core.errors import ConfigError, InputFileError, check_number
from ..core.features import FEATURE_NAMES, FEATURES, POST_PEAK_WINDOW_M, curve_features
from ..core.results import implausible_crushing
from .readers import Curve
from .readers.curve import MIN_CURVE_SAMPLES

OUTLIER_METHODS = ("iqr", "grubbs", None)

_PER_CURVE_COLUMNS = ["name", "source", "crushing_displacement_m", "crushing_load_N", "outlier",
                      "contact_index", "peak_index", "drop_index", "n_samples", "noise_floor_N",
                      "contact_m", "origin_m", "offset_N"]
#: The per-curve feature columns ``features=True`` adds (the crushing point has its columns already).
_FEATURE_COLUMNS = [n for n in FEATURE_NAMES if n not in _PER_CURVE_COLUMNS]
_FLOAT_COLUMNS = ("crushing_displacement_m", "crushing_load_N", "noise_floor_N", "contact_m", "origin_m", "offset_N",
                  *_FEATURE_COLUMNS)
#: A curve's crushing displacement above this (m) is more likely a unit the file gets wrong (values in
#: mm under an ``m`` header: 443 mm) than a granule's; ``compute_targets`` warns (docs/targets.md).
PLAUSIBLE_DISPLACEMENT_M = 50e-3
#: A curve's crushing displacement below this (m) is more likely a unit the file gets wrong (values in
#: m under an ``mm`` header: 0.45 um) than a granule's; ``compute_targets`` warns.
PLAUSIBLE_MIN_DISPLACEMENT_M = 1e-6
#: A curve's crushing load above this (N) is more likely a unit the file gets wrong (newtons under a
#: ``kN`` header: 58 kN) than a granule's (fertilizer granules 10-150 N, iron-ore pellets a few kN).
PLAUSIBLE_LOAD_N = 1e4
#: A force before first contact beyond this fraction of the loading (peak minus it) is an untared
#: load cell (or a deliberate preload): ``compute_targets`` warns, and ``tare`` subtracts it.
OFFSET_FRACTION = 0.05
#: Widest curve name of :meth:`TargetResult.to_text` (characters); a longer one keeps its end.
_NAME_WIDTH = 60
#: Samples before first contact needed to measure the pre-contact baseline.
OFFSET_SAMPLES = 5
#: At least this many samples equal to the peak before the drop, the travel advancing, and
#: :data:`SATURATION_RATIO` times as many as any other force value takes in the loading, are a load
#: cell at its capacity (a plateau that quantisation, a staircase of like levels, does not make).
SATURATION_SAMPLES, SATURATION_RATIO = 5, 3
#: Columns of :attr:`TargetResult.features`.
FEATURE_STAT_COLUMNS = ["feature", "unit", "mean", "sd", "n", "ci95_low", "ci95_high"]


def _t_quantile(q: float, df: int) -> float:
    """Quantile ``q`` of Student's t with ``df`` degrees of freedom (scipy.special: a light
    import, unlike scipy.stats)."""
    from scipy.special import stdtrit

    return float(stdtrit(df, q))


def iqr_outliers(values, *, k: float = 1.5) -> np.ndarray:
    """Tukey's fences: True where a value lies beyond ``k`` interquartile ranges of the quartiles.

    Parameters
    ----------
    values : array_like, shape (n,)
    k : float
        Fence width in interquartile ranges (1.5 is Tukey's "outlier").

    Returns
    -------
    ndarray of bool, shape (n,)
        All False for fewer than 4 values (the quartiles are not meaningful).
    """
    v = np.asarray(values, dtype=float)
    if v.size < 4:
        return np.zeros(v.shape, bool)
    q1, q3 = np.percentile(v, [25.0, 75.0])
    iqr = q3 - q1
    return (v < q1 - k * iqr) | (v > q3 + k * iqr)


def grubbs_outliers(values, *, alpha: float = 0.05) -> np.ndarray:
    """Two-sided Grubbs test, repeated while it rejects: True for each rejected value.

    Written here because neither scipy nor statsmodels provides it. At each pass
    ``G = max|x - mean| / s`` is compared with
    ``G_crit = (n - 1) / sqrt(n) * sqrt(t^2 / (n - 2 + t^2))``, ``t`` the upper
    ``alpha / (2 n)`` quantile of Student's t with ``n - 2`` degrees of freedom (Grubbs 1969).

    Parameters
    ----------
    values : array_like, shape (n,)
    alpha : float
        Significance level of each pass.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    v = np.asarray(values, dtype=float)
    out = np.zeros(v.shape, bool)
    while True:
        keep = np.flatnonzero(~out)
        n = keep.size
        if n < 3:
            return out
        x = v[keep]
        s = x.std(ddof=1)
        if s == 0.0:
            return out
        dev = np.abs(x - x.mean())
        j = int(np.argmax(dev))
        t = _t_quantile(1.0 - alpha / (2 * n), n - 2)
        g_crit = (n - 1) / math.sqrt(n) * math.sqrt(t * t / (n - 2 + t * t))
        if dev[j] / s <= g_crit:
            return out
        out[keep[j]] = True


def _spread(v: np.ndarray) -> tuple[float, float, tuple[float, float]]:
    """Mean, sample standard deviation and Student-t 95 % interval of the mean (NaN for none)."""
    n = v.size
    if n == 0:
        return math.nan, math.nan, (math.nan, math.nan)
    mean = float(v.mean())
    if n < 2:
        return mean, math.nan, (math.nan, math.nan)
    sd = float(v.std(ddof=1))
    half = _t_quantile(0.975, n - 1) * sd / math.sqrt(n)
    return mean, sd, (mean - half, mean + half)


def feature_statistics(per_curve: pd.DataFrame, use: np.ndarray) -> pd.DataFrame:
    """Mean, SD, n and Student-t 95 % CI of each feature over the used curves (NaNs left out).

    Parameters
    ----------
    per_curve : pandas.DataFrame
        One column per name of :data:`bondcal.core.features.FEATURES` (SI), one row per curve.
    use : ndarray of bool
        The curves the statistics take.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`FEATURE_STAT_COLUMNS`, one row per feature; ``n`` counts the curves where
        the feature is defined.
    """
    rows = []
    for feat in FEATURES:
        v = per_curve[feat.name].to_numpy(dtype=float)[use]
        v = v[np.isfinite(v)]
        mean, sd, (lo, hi) = _spread(v)
        rows.append((feat.name, feat.unit, mean, sd, int(v.size), lo, hi))
    return pd.DataFrame(rows, columns=FEATURE_STAT_COLUMNS)


@dataclass
class TargetResult:
    """Crushing targets from repeat tests.

    Attributes
    ----------
    per_curve : pandas.DataFrame
        One row per curve: ``name``, ``source``, ``crushing_displacement_m`` (m),
        ``crushing_load_N`` (N), ``outlier`` (bool), ``contact_index``, ``peak_index``,
        ``drop_index``, ``n_samples``, ``noise_floor_N`` (N, the detector's), ``contact_m`` (travel
        of first contact in the file's coordinate, m) and ``origin_m`` (travel the displacement
        counts from: ``contact_m``, or the toe-compensated origin, m) and ``offset_N`` (median force
        before first contact as recorded, N; NaN with fewer than :data:`OFFSET_SAMPLES` samples
        before contact; subtracted from the curve when ``settings["tare"]``).
    displacement_m, load_N : float
        Mean crushing displacement (m) and load (N): the calibration targets.
    std_displacement_m, std_load_N : float
        Sample standard deviations (ddof = 1); NaN for one curve.
    ci95_displacement_m, ci95_load_N : tuple of float
        Student-t 95 % confidence interval of each mean, ``(low, high)``.
    n : int
        Curves the statistics use (outliers left out when ``exclude_outliers``).
    settings : dict
        ``drop_fraction``, ``contact_threshold_N``, ``outlier``, ``exclude_outliers``,
        ``toe_compensation``, ``noise_floor_N`` (None: estimated per curve), ``noise_factor``,
        ``sustain_samples``, ``tare`` (and ``post_peak_window_m``, m, with features).
    features : pandas.DataFrame or None
        With ``features=True``: :func:`feature_statistics` of every curve feature over the same
        curves as the targets, and ``per_curve`` has a column per feature; None otherwise.
    warnings : list of str
        One line each, naming the file and curve: a crushing point implausible for a granule
        (:data:`PLAUSIBLE_DISPLACEMENT_M`, :data:`PLAUSIBLE_LOAD_N`), a force offset before contact
        (:data:`OFFSET_FRACTION`).
    """

    per_curve: pd.DataFrame
    displacement_m: float
    load_N: float
    std_displacement_m: float
    std_load_N: float
    ci95_displacement_m: tuple[float, float]
    ci95_load_N: tuple[float, float]
    n: int
    settings: dict = field(default_factory=dict)
    features: pd.DataFrame | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def outliers(self) -> list[str]:
        """Names of the curves flagged as outliers."""
        return self.per_curve.loc[self.per_curve["outlier"], "name"].tolist()

    def to_dict(self) -> dict:
        """JSON-serialisable form (NaN written as None); :meth:`from_dict` reads it back."""

        def num(v):
            v = float(v)
            return None if math.isnan(v) else v

        rows = []
        for r in self.per_curve.to_dict("records"):
            rows.append({k: (bool(v) if k == "outlier" else int(v) if k.endswith(("_index", "samples"))
                             else num(v) if k in _FLOAT_COLUMNS else str(v))
                         for k, v in r.items()})
        out = {
            "n": int(self.n),
            "displacement_m": num(self.displacement_m),
            "load_N": num(self.load_N),
            "std_displacement_m": num(self.std_displacement_m),
            "std_load_N": num(self.std_load_N),
            "ci95_displacement_m": [num(v) for v in self.ci95_displacement_m],
            "ci95_load_N": [num(v) for v in self.ci95_load_N],
            "outliers": self.outliers,
            "settings": dict(self.settings),
            "per_curve": rows,
            "warnings": list(self.warnings),
        }
        if self.features is not None:
            out["features"] = {r["feature"]: {"unit": r["unit"], "mean": num(r["mean"]), "sd": num(r["sd"]),
                                              "n": int(r["n"]), "ci95": [num(r["ci95_low"]), num(r["ci95_high"])]}
                               for r in self.features.to_dict("records")}
        return out

    @classmethod
    def from_dict(cls, d: dict) -> TargetResult:
        """Rebuild a result written by :meth:`to_dict`."""

        def num(v):
            return math.nan if v is None else float(v)

        feats = d.get("features")
        per = pd.DataFrame(d["per_curve"], columns=_PER_CURVE_COLUMNS + (_FEATURE_COLUMNS if feats else []))
        for c in _FLOAT_COLUMNS:  # a column of None only (NaN written as null) is read back as NaN
            if c in per:
                per[c] = per[c].astype(float)
        stats = None
        if feats:
            stats = pd.DataFrame([(k, v["unit"], num(v["mean"]), num(v["sd"]), int(v["n"]), num(v["ci95"][0]),
                                   num(v["ci95"][1])) for k, v in feats.items()], columns=FEATURE_STAT_COLUMNS)
            for c in _FEATURE_COLUMNS:
                per[c] = per[c].astype(float)
        return cls(per, num(d["displacement_m"]), num(d["load_N"]), num(d["std_displacement_m"]),
                   num(d["std_load_N"]), tuple(num(v) for v in d["ci95_displacement_m"]),
                   tuple(num(v) for v in d["ci95_load_N"]), int(d["n"]), dict(d["settings"]), stats,
                   [str(w) for w in d.get("warnings") or []])

    def to_text(self) -> str:
        """Plain-text table: each curve's crushing point, then mean, SD and 95 % CI."""
        w = min(_NAME_WIDTH, max([28, *(len(str(n)) for n in self.per_curve["name"])]))
        lines = [f"{'curve':<{w}} {'displacement (mm)':>18} {'load (N)':>10}  outlier"]
        for r in self.per_curve.itertuples(index=False):
            lines.append(f"{_fit(str(r.name), w):<{w}} {r.crushing_displacement_m * 1e3:>18.3f} "
                         f"{r.crushing_load_N:>10.3f}  {'yes' if r.outlier else ''}")
        d_lo, d_hi = self.ci95_displacement_m
        f_lo, f_hi = self.ci95_load_N
        ci_d = spread_text(d_lo * 1e3, ".3f") + " .. " + spread_text(d_hi * 1e3, ".3f")
        ci_f = spread_text(f_lo, ".2f") + " .. " + spread_text(f_hi, ".2f")
        lines += [
            "-" * (w + 38),
            f"{f'mean (n = {self.n})':<{w}} {self.displacement_m * 1e3:>18.3f} {self.load_N:>10.3f}",
            f"{'standard deviation':<{w}} {spread_text(self.std_displacement_m * 1e3, '.3f'):>18} "
            f"{spread_text(self.std_load_N, '.3f'):>10}",
            f"{'95% CI of the mean':<{w}} {ci_d:>18} {ci_f:>16}",
        ]
        note = spread_note(self.n, (d_lo, f_lo))
        if note:
            lines.append(note)
        s = self.settings
        lines.append(settings_line(s))
        if self.features is not None:
            lines += ["", features_text(self)]
        return "\n".join(lines)


def spread_text(value: float, fmt: str) -> str:
    """``value`` formatted, or ``n/a`` where it is undefined (NaN: the SD and CI of one curve)."""
    return "n/a" if not math.isfinite(value) else format(value, fmt)


def spread_note(n: int, ci_lows: tuple[float, ...] = ()) -> str | None:
    """The line under a table of ``n`` usable curves when no spread can be given (n < 2), or when
    a 95 % CI of the mean reaches 0 or below (``ci_lows``: the CIs' low ends, m and N): with 2 or 3
    repeats Student's t makes it wider than the mean, so it bounds no physical value."""
    if n < 2:
        return (f"{n} usable curve: no standard deviation or confidence interval; test more repeats "
                "(without them a calibration takes its tolerance as the target's spread)")
    if any(math.isfinite(v) and v <= 0 for v in ci_lows):
        return (f"{n} usable curves: the 95 % CI of the mean reaches 0 or below, so it bounds nothing "
                "physical; test more repeats")
    return None


def features_text(result: TargetResult) -> str:
    """Plain-text table of the curve features: each curve's, then mean, SD, n and 95 % CI."""
    head = [f"{f.symbol} ({f.unit})" for f in FEATURES]
    lines = [f"{'curve':<20}" + "".join(f"{h:>13}" for h in head)]
    for r in result.per_curve.to_dict("records"):
        lines.append(f"{str(r['name'])[:20]:<20}" + "".join(f"{r[f.name]:>13.5g}" for f in FEATURES))
    lines.append("-" * (20 + 13 * len(FEATURES)))
    st = result.features.set_index("feature")
    for label, col in (("mean", "mean"), ("standard deviation", "sd"), ("n", "n"),
                       ("95% CI low", "ci95_low"), ("95% CI high", "ci95_high")):
        lines.append(f"{label:<20}" + "".join(
            f"{int(st.at[f.name, col]):>13d}" if col == "n" else f"{spread_text(st.at[f.name, col], '.5g'):>13}"
            for f in FEATURES))
    window = result.settings.get("post_peak_window_m", POST_PEAK_WINDOW_M)
    lines.append("; ".join(f"{f.symbol}: {f.name}" for f in FEATURES)
                 + f" (within {window * 1e6:g} um after the crushing point); docs/features.md")
    return "\n".join(lines)


def settings_line(s: dict) -> str:
    """One line naming the detector and outlier settings of a result."""
    noise = s.get("noise_floor_N")
    noise = "estimated per curve" if noise is None else f"{noise:g} N"
    return (f"drop fraction {s.get('drop_fraction')}, contact threshold "
            f"{s.get('contact_threshold_N')} N, noise floor {noise} "
            f"(x{s.get('noise_factor', NOISE_FACTOR):g}, {s.get('sustain_samples', SUSTAIN_SAMPLES)} "
            f"samples), toe compensation {'on' if s.get('toe_compensation') else 'off'}, "
            + ("forces tared to their pre-contact baseline, " if s.get("tare") else "")
            + f"outliers: {s.get('outlier') or 'not checked'}"
            + (" (left out of the statistics)" if s.get("exclude_outliers") else ""))


def compute_targets(curves: Sequence[Curve], *, drop_fraction: float = 0.3,
                    contact_threshold_N: float = 0.05, outlier: str | None = "iqr",
                    exclude_outliers: bool = False, toe_compensation: bool = False,
                    noise_floor_N: float | None = None, noise_factor: float = NOISE_FACTOR,
                    sustain_samples: int = SUSTAIN_SAMPLES, features: bool = False,
                    post_peak_window_m: float = POST_PEAK_WINDOW_M, tare: bool = False) -> TargetResult:
    """Crushing point of every curve and the targets across the repeats.

    Parameters
    ----------
    curves : sequence of Curve
        Repeat tests (see :func:`bondcal.experiment.read_curves`).
    drop_fraction : float
        Relative fall after the peak that marks crushing, in (0, 1).
    contact_threshold_N : float
        Force that marks first contact (N); displacements count from there.
    outlier : {"iqr", "grubbs", None}
        How outliers are flagged, on either response: Tukey's 1.5 IQR fences (from 4 curves
        on), the repeated two-sided Grubbs test at 5 % (from 3 curves on), or not at all
        (``None`` or ``"none"``).
    exclude_outliers : bool
        Leave flagged curves out of the mean, SD and CI (they stay in ``per_curve``).
    toe_compensation : bool
        Count displacements from the toe-compensated origin (the steepest straight part of the
        loading curve extended back to zero force, ASTM D695) instead of from first contact.
    noise_floor_N : float or None
        Load-cell noise (standard deviation, N) for the detector's rules; None estimates it
        from each curve.
    noise_factor : float
        Multiple of the noise floor that the loading level and a drop must exceed.
    sustain_samples : int
        Samples in a row that the loading and a drop must hold.
    features : bool
        Also every curve feature (:mod:`bondcal.core.features`) per curve and its statistics.
    post_peak_window_m : float
        Travel after the crushing point for the ``post_peak_drop`` feature (m).
    tare : bool
        Subtract each curve's pre-contact baseline (the median force before first contact,
        ``offset_N``) from its force before the crushing point is taken, as a tester's tare does;
        off by default (a deliberate preload is possible). An offset beyond
        :data:`OFFSET_FRACTION` of the loading is a warning either way.

    Returns
    -------
    TargetResult
        With ``warnings``: a crushing point implausible for a granule, a pre-contact offset.

    Raises
    ------
    InputFileError
        A curve without a crushing point (naming the curve and what the detector found).
    ConfigError
        A setting out of range.
    """
    drop_fraction = check_number(drop_fraction, "drop_fraction", "compute_targets", lo=0, hi=1)
    contact_threshold_N = check_number(contact_threshold_N, "contact_threshold_N",
                                       "compute_targets", lo=0, hi=MAX_FORCE_OPTION_N, hi_closed=True, unit="N")
    noise_factor = check_number(noise_factor, "noise_factor", "compute_targets", lo=0, hi=MAX_NOISE_FACTOR,
                                hi_closed=True)
    sustain_samples = check_number(sustain_samples, "sustain_samples", "compute_targets", lo=1,
                                   lo_closed=True, integer=True)
    if noise_floor_N is not None:
        noise_floor_N = check_number(noise_floor_N, "noise_floor_N", "compute_targets", lo=0,
                                     lo_closed=True, hi=MAX_FORCE_OPTION_N, hi_closed=True, unit="N")
    if features:
        post_peak_window_m = check_number(post_peak_window_m, "post_peak_window_m", "compute_targets", lo=0,
                                          unit="m")
    for name, flag in (("toe_compensation", toe_compensation), ("tare", tare)):
        if not isinstance(flag, bool):
            raise ConfigError(f"The '{name}' parameter of compute_targets must be true or "
                              f"false. Got {flag!r} instead.")
    if outlier == "none":  # a TOML config cannot write None
        outlier = None
    if outlier not in OUTLIER_METHODS:
        raise ConfigError(f"The 'outlier' parameter of compute_targets must be one of 'iqr', "
                          f"'grubbs' or None. Got {outlier!r} instead.")
    if not curves:
        raise InputFileError("no curves to compute targets from.")
    detector = dict(drop_fraction=drop_fraction, contact_threshold_N=contact_threshold_N,
                    noise_floor_N=noise_floor_N, noise_factor=noise_factor, sustain_samples=sustain_samples,
                    toe_compensation=toe_compensation)
    rows, feats = [], []
    warnings = duplicate_curves(curves)
    for c in curves:
        label = f"{c.source}: curve '{c.name}'"
        cp, offset, c = _crushing_point(c, label, detector, tare, warnings)
        if features:
            feats.append(curve_features(c.displacement_m, c.force_N, crushing=cp, source=label,
                                        post_peak_window_m=post_peak_window_m))
        rows.append((c.name, c.source, cp.displacement_m, cp.load_N, False, cp.contact_index,
                     cp.peak_index, cp.drop_index, len(c.displacement_m), cp.noise_floor_N,
                     cp.contact_m, cp.origin_m, offset))
    per = pd.DataFrame(rows, columns=_PER_CURVE_COLUMNS)
    for name in _FEATURE_COLUMNS if features else ():
        per[name] = [ft[name] for ft in feats]
    d = per["crushing_displacement_m"].to_numpy()
    f = per["crushing_load_N"].to_numpy()
    if outlier is not None:
        test = iqr_outliers if outlier == "iqr" else grubbs_outliers
        per["outlier"] = test(d) | test(f)
    use = ~per["outlier"].to_numpy() if exclude_outliers else np.ones(len(per), bool)
    if not use.any():
        raise InputFileError("every curve is flagged as an outlier; nothing is left for the targets.")
    dm, dsd, dci = _spread(d[use])
    fm, fsd, fci = _spread(f[use])
    settings = {"drop_fraction": drop_fraction, "contact_threshold_N": contact_threshold_N,
                "outlier": outlier, "exclude_outliers": bool(exclude_outliers),
                "toe_compensation": toe_compensation, "noise_floor_N": noise_floor_N,
                "noise_factor": noise_factor, "sustain_samples": sustain_samples, "tare": tare}
    stats = None
    if features:
        settings["post_peak_window_m"] = post_peak_window_m
        stats = feature_statistics(per, use)
    return TargetResult(per, dm, fm, dsd, fsd, dci, fci, int(use.sum()), settings, stats, warnings)


def duplicate_curves(curves: Sequence[Curve]) -> list[str]:
    """A warning for each curve with the same samples as an earlier one (displacement and force,
    bit for bit in SI). Two tests never give the same noisy samples: it is a copy of one export
    (``run_1 (1).csv``), which would count twice and narrow the spread. A warning, not a refusal:
    the files are the user's to judge."""
    import hashlib

    seen: dict[str, str] = {}
    out = []
    for c in curves:
        h = hashlib.sha256()
        for a in (c.displacement_m, c.force_N):
            a = np.ascontiguousarray(a, dtype=np.float64)
            h.update(str(a.size).encode())
            h.update(a.tobytes())
        label = f"{c.source}: curve '{c.name}'"
        first = seen.setdefault(h.hexdigest(), label)
        if first != label:
            out.append(f"{label} has the same samples as {first}, point for point: a copy counts twice and "
                       f"narrows the spread; leave one out unless they are two tests.")
    return out


def warning_lines(warnings: Sequence[str], where: str, *, limit: int = 3) -> list[str]:
    """The first ``limit`` of ``warnings``, and a line counting the others (``where``: where all of
    them are, ``"--json lists them all"``): twenty curves in mm under an ``m`` header are one
    problem, not twenty lines."""
    if len(warnings) <= limit + 1:
        return list(warnings)
    return [*warnings[:limit], f"... and {len(warnings) - limit} more warnings like these ({where})."]


def tared_curves(curves: Sequence[Curve], result: TargetResult) -> list[Curve]:
    """``curves`` as ``result`` measured them: each less its ``offset_N`` when the result was tared
    (the same curves otherwise)."""
    if not result.settings.get("tare"):
        return list(curves)
    offsets = dict(zip(result.per_curve["name"], result.per_curve["offset_N"]))
    out = []
    for c in curves:
        off = float(offsets.get(c.name, math.nan))
        out.append(replace(c, force_N=np.ascontiguousarray(c.force_N - off)) if math.isfinite(off) else c)
    return out


def _fit(name: str, width: int) -> str:
    """``name`` in at most ``width`` characters: a longer one keeps its end (``...g:Test 1``), where
    names made unique differ (``file:Test 1``, ``file:Test 2``: cut at the end they read the same)."""
    return name if len(name) <= width else "..." + name[len(name) - width + 3:]


def _detect(c: Curve, label: str, detector: dict):
    """The crushing point of one curve, or one line naming it and why it has none."""
    cp = detect_crushing(c.displacement_m, c.force_N, source=label, **detector)
    if not cp.found:
        hint = ("" if "several specimens" in cp.reason
                else f"; the curve has only {len(c)} samples: a results table (one row per specimen) is not the raw data"
                if len(c) < MIN_CURVE_SAMPLES else "; check the curve or change --drop-fraction / --contact-threshold")
        raise InputFileError(f"{label}: no crushing point: {cp.reason}{hint}.")
    why = implausible_crushing(cp.displacement_m, cp.load_N)
    if why and cp.peak_index > cp.contact_index:  # a file in mm whose header says m, 1e300...
        raise InputFileError(f"{label}: the {why}")
    if cp.peak_index <= cp.contact_index:  # travel 0: a record starting at its peak
        raise InputFileError(f"{label}: no crushing point: the force is highest at first contact "
                             f"(sample {cp.peak_index}, {cp.load_N:.4g} N), so nothing of the "
                             f"loading was recorded; the record starts at the peak, or is sampled "
                             f"too coarsely.")
    flat = saturated(c.displacement_m, c.force_N, cp.contact_index, cp.peak_index, cp.drop_index)
    if flat is not None:
        raise InputFileError(f"{label}: no crushing point: the force is flat at its peak, {cp.load_N:.4g} N, for "
                             f"{flat[0]} samples ({flat[1] * 1e3:.3g} mm of travel) before it drops: the load cell "
                             f"saturated (its capacity reached), so the crushing load is above what it recorded; "
                             f"test with a larger load cell or range.")
    return cp


def saturated(displacement_m, force_N, contact_index: int, peak_index: int,
              drop_index: int) -> tuple[int, float] | None:
    """``(samples, travel in m)`` of the plateau at the peak when the load cell saturated, else None.

    A saturated cell reads its capacity exactly while the platen goes on (noise dips below it only
    where the force is near it): at least :data:`SATURATION_SAMPLES` samples equal to the peak
    between it and the drop, over which the travel advances, and :data:`SATURATION_RATIO` times as
    many as any other value takes in the loading (a force recorded in coarse steps rises in a
    staircase of levels that each take about as many samples)."""
    x, f = orient(displacement_m, force_N)
    top = f[peak_index]
    at = peak_index + np.flatnonzero(f[peak_index: max(drop_index, peak_index + 1)] == top)
    if at.size < SATURATION_SAMPLES or not x[at[-1]] > x[at[0]]:
        return None
    loading = f[max(contact_index, 0): peak_index]
    most = int(np.unique(loading, return_counts=True)[1].max()) if loading.size else 1
    if at.size < SATURATION_RATIO * most:
        return None
    return int(at.size), float(x[at[-1]] - x[at[0]])


def pre_contact_offset(force_N, *, noise_floor_N: float, contact_threshold_N: float,
                       noise_factor: float = NOISE_FACTOR, sustain_samples: int = SUSTAIN_SAMPLES) -> float:
    """The force the record starts at before it rises (N): the load cell's reading with nothing on
    it, or a preload; NaN when the record has no flat start of :data:`OFFSET_SAMPLES` samples (a
    record that starts rising, or starts loaded).

    The start level is the median of the first :data:`OFFSET_SAMPLES` samples; the rise is the
    first of ``sustain_samples`` samples in a row more than ``max(contact_threshold_N,
    noise_factor * noise_floor_N)`` (the level) above it. The samples up to it are split where a
    flat start meets the loading, by a least-squares fit of a constant followed by a straight
    rise over the change point (:func:`bondcal.core.crushing.flat_start`), and the offset is the
    median of the flat part: when it holds fewer than :data:`OFFSET_SAMPLES` samples, or rises
    beyond the noise's reach, the record began in the loading (one that starts
    at 20 N and rises had its first samples taken as a 20 N offset, which ``tare`` subtracted from
    the crushing load). (The detector finds its own baseline, ``bondcal.core.crushing._baseline``,
    which needs about 30 samples before the loading; this one needs 5, and is what ``tare``
    subtracts.)
    """
    f = np.asarray(force_N, dtype=float)
    if f.size < OFFSET_SAMPLES + sustain_samples:
        return math.nan
    start = float(np.median(f[:OFFSET_SAMPLES]))
    level = max(contact_threshold_N, noise_factor * noise_floor_N)
    above = f > start + level
    held = np.convolve(above, np.ones(sustain_samples, dtype=int), "valid") == sustain_samples
    hits = np.flatnonzero(held)
    if not hits.size:  # never rises: all of it is the start
        return float(np.median(f))
    flat = flat_start(f[: int(hits[0]) + sustain_samples], level, noise_floor_N, OFFSET_SAMPLES)
    return float(np.median(f[:flat])) if flat else math.nan


def _crushing_point(c: Curve, label: str, detector: dict, tare: bool, warnings: list[str]):
    """``(crushing point, pre-contact offset, curve)`` of one curve, the curve tared when ``tare``
    (then the point is the tared curve's); ``warnings`` gets a line for an offset beyond
    :data:`OFFSET_FRACTION` of the loading, and one for a point implausible for a granule."""
    cp = _detect(c, label, detector)
    offset = pre_contact_offset(c.force_N, noise_floor_N=cp.noise_floor_N,
                                contact_threshold_N=detector["contact_threshold_N"],
                                noise_factor=detector["noise_factor"], sustain_samples=detector["sustain_samples"])
    loading = cp.load_N - offset
    significant = (math.isfinite(offset) and abs(offset) > OFFSET_FRACTION * abs(loading)
                   and abs(offset) > max(detector["contact_threshold_N"], detector["noise_factor"] * cp.noise_floor_N))
    if tare and math.isfinite(offset):
        c = replace(c, force_N=np.ascontiguousarray(c.force_N - offset))
        cp = _detect(c, label, detector)
    if significant:
        share = f"{abs(offset) / abs(loading):.0%} of the {loading:.4g} N loading" if loading else "all of it"
        done = ("subtracted (tare)" if tare else "it is in the crushing load; if the load cell was not "
                "tared, --tare ([target] tare = true in a study) subtracts it")
        warnings.append(f"{label}: the force reads {offset:.4g} N before it rises ({share}): an untared "
                        f"load cell, or a preload? {done}.")
    elif not math.isfinite(offset):
        warnings += _started_in_contact(c, label, cp, detector)
    warnings += _implausible(c, label, cp)
    warnings += _rises_again(c, label, cp, detector)
    return cp, offset, c


def _rises_again(c: Curve, label: str, cp, detector: dict) -> list[str]:
    """A line when the force after the crushing drop rises above the crushing load again (by more
    than the noise's reach): the point is the first fall of ``drop_fraction``, and a granule's
    fragments carry less. A crack deeper than the fall, a tare step the detector cannot take as one
    (too close to the loading: "crushed" at its level), or a second test in the curve do rise again; none of
    the examples, fixtures, series curves or 1,000 random tester curves does."""
    after = np.asarray(c.force_N, dtype=float)[cp.drop_index:]
    if not after.size:
        return []
    k = int(np.argmax(after))
    top = float(after[k])
    if not top > cp.load_N + detector["noise_factor"] * cp.noise_floor_N:
        return _second_test(label, cp, after, max(detector["contact_threshold_N"],
                                                  detector["noise_factor"] * cp.noise_floor_N),
                            int(detector["sustain_samples"]))
    return [f"{label}: after the crushing point ({cp.load_N:.4g} N at {cp.displacement_m * 1e3:.4g} mm) the force "
            f"rises again to {top:.4g} N (sample {cp.drop_index + k}): the point is the first fall of "
            f"{detector['drop_fraction']:.0%}; a crack deeper than that (raise --drop-fraction), a tare or zero early "
            f"in the record, or a second test in the curve?"]


#: After the crushing drop and a fall to no load, a rise to this fraction of the crushing load is
#: another loading (a second specimen recorded in the same curve).
SECOND_TEST_FRACTION = 0.5


def _second_test(label: str, cp, after: np.ndarray, floor: float, m: int) -> list[str]:
    """A line when the force after the drop (``after``, from the drop sample on) falls to no load,
    within ``floor`` (the loading level) of zero for ``m`` samples in a row, and then rises again to
    :data:`SECOND_TEST_FRACTION` of the crushing load: two specimens in one record (without a
    blank row or a travel reset between them), of which only the first was measured."""
    m = max(1, min(m, after.size))  # a sustain longer than the record: "to its end", as the detector's
    low = (after <= floor).astype(int)
    down = np.flatnonzero(np.convolve(low, np.ones(m, dtype=int), "valid") == m)  # held: not a dropout
    if not down.size:
        return []
    i = int(down[0])
    j = i + int(np.argmax(after[i:]))
    if not after[j] >= SECOND_TEST_FRACTION * cp.load_N:
        return []
    return [f"{label}: after the crushing point ({cp.load_N:.4g} N at {cp.displacement_m * 1e3:.4g} mm) the force "
            f"falls to {after[i]:.3g} N (sample {cp.drop_index + i}) and rises again to {after[j]:.4g} N (sample "
            f"{cp.drop_index + j}): a second specimen in the record? only the first is measured; give each its own "
            f"file, a specimen column or a blank row between them (or the fragments were loaded again)."]


def _started_in_contact(c: Curve, label: str, cp, detector: dict) -> list[str]:
    """A line when the record rises from its first samples at a force beyond :data:`OFFSET_FRACTION`
    of the crushing load: no flat start to measure an offset on (so ``tare`` cannot), and the
    travel counts from the record's first sample, not from first contact."""
    f0 = float(np.median(np.asarray(c.force_N, dtype=float)[:3]))
    floor = max(detector["contact_threshold_N"], detector["noise_factor"] * cp.noise_floor_N)
    if not (math.isfinite(f0) and cp.load_N > 0 and f0 > OFFSET_FRACTION * cp.load_N and f0 > floor):
        return []
    return [f"{label}: the record starts at {f0:.4g} N ({f0 / cp.load_N:.0%} of the crushing load) and rises "
            "from its first samples: the test began in contact (a preload, or an untared load cell), so the "
            "crushing displacement counts from the record's start, not from first contact, and there is no "
            "flat start to tare from."]


def _implausible(c: Curve, label: str, cp) -> list[str]:
    """A line for a crushing displacement over :data:`PLAUSIBLE_DISPLACEMENT_M` or under
    :data:`PLAUSIBLE_MIN_DISPLACEMENT_M`, or a load over :data:`PLAUSIBLE_LOAD_N`, naming the column
    and unit the file gave."""
    cols, units = c.metadata.get("columns") or {}, c.metadata.get("units") or {}
    out = []
    small = cp.displacement_m < PLAUSIBLE_MIN_DISPLACEMENT_M
    for role, off, size, text, flag in (
            ("displacement", small or cp.displacement_m > PLAUSIBLE_DISPLACEMENT_M,
             f"small for a granule (under {PLAUSIBLE_MIN_DISPLACEMENT_M * 1e6:g} um)" if small else
             f"large for a granule (over {PLAUSIBLE_DISPLACEMENT_M * 1e3:g} mm)",
             f"{cp.displacement_m * 1e3:.4g} mm", "--displacement-unit"),
            ("force", cp.load_N > PLAUSIBLE_LOAD_N, f"large for a granule (over {PLAUSIBLE_LOAD_N:g} N)",
             f"{cp.load_N:.4g} N", "--force-unit")):
        if off:
            what = "crushing displacement" if role == "displacement" else "crushing load"
            col = f" (column '{cols[role]}', read in {units.get(role)})" if cols.get(role) else ""
            speed = c.metadata.get("crosshead_speed_m_per_s") if role == "displacement" else None
            height = c.metadata.get("specimen_height_m") if role == "displacement" else None
            fix = (f"give the file's unit with {flag} ([target.reader] {flag[2:].replace('-', '_')} in a study)"
                   if speed is None else f"the travel is the crosshead speed {speed * 1e3:g} mm/s x the time "
                   f"(column '{cols.get('time')}', read in {units.get('time')}): check both units")
            if height is not None:
                fix = f"the travel is the strain x the specimen height {height * 1e3:g} mm: check --specimen-height"
            out.append(f"{label}: the {what} {text}{col} is implausibly {size}; is the unit right? {fix}.")
    return out
