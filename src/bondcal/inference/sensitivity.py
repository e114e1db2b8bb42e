"""Which curve features the factors move: a sensitivity table, feature x factor, from runs.

For each feature ``y`` (:mod:`bondcal.core.features`), over the runs where it is defined and
positive, least squares fits ::

    ln y = b_0 + sum_j b_j z_j + e

with ``z_j`` factor ``j`` coded to [0, 1] over the screening box (geometric coding for positive
factors, :class:`bondcal.inference.loggp.Box`). ``b_j`` is the **effect**: the change of ``ln y``
from the low to the high end of the box in factor ``j`` (0.1 is about +10 %); its p-value is
the two-sided t test of ``b_j = 0``. ``R^2`` and the **noise**, the residual standard deviation
(of ``ln y``: a relative noise, packings and interactions included), go with each feature.

A factor **moves** a feature when ``p < alpha`` and ``|b_j|`` exceeds both the noise and
:data:`MIN_EFFECT`; a feature no factor moves is not worth fitting.

**Beyond the crushing point.** ``ln y`` is first fitted by the crushing point alone: a quadratic
in ``ln u_c`` and ``ln F_c`` (the curve's crushing displacement and load: both, their squares
and their product; the two linear terms only when the runs leave fewer than :data:`BEYOND_DOF`
degrees of freedom); ``r2_from_crushing`` is that fit's ``R^2``. Its residual, the part of the
feature the crushing point does not explain, is then fitted on the factors as above: its
effects (``partial_effect``) are what the factors do to the feature beyond what they do to the
crushing point, and a factor that moves the residual (same rule, with that fit's noise) tells
the calibration something the crushing point does not. (Regressing on the factors and the
crushing point together would not do: where the crushing point is itself nearly a linear
function of the factors, the two sets of regressors are collinear.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..core.errors import ConfigError
from .loggp import Box

#: An effect smaller than this (in ln y over the whole box: about 1 %) moves nothing.
MIN_EFFECT = 0.01
#: The crushing point's features, the regressors of the "beyond" fit.
CRUSHING = ("crushing_displacement_m", "crushing_load_N")
#: The "beyond" fit takes the quadratic crushing terms when it leaves this many degrees of freedom.
BEYOND_DOF = 3

#: Columns of :attr:`SensitivityTable.effects` (one row per feature and factor).
EFFECT_COLUMNS = ["feature", "factor", "effect", "p_value", "moves", "partial_effect", "partial_p_value",
                  "moves_beyond"]
#: Columns of :attr:`SensitivityTable.features` (one row per feature).
FEATURE_COLUMNS = ["feature", "n", "r2", "noise", "r2_from_crushing", "moved_by", "beyond_crushing_by"]


@dataclass
class SensitivityTable:
    """Result of :func:`sensitivity_table`.

    Attributes
    ----------
    effects : pandas.DataFrame
        :data:`EFFECT_COLUMNS`: ``effect`` and ``partial_effect`` (at a fixed crushing point) in
        ln y over the box, their p-values, and whether they move the feature (NaN where the
        factor did not vary over the runs, or the fit has no degrees of freedom left).
    features : pandas.DataFrame
        :data:`FEATURE_COLUMNS`: runs used, ``R^2``, noise (residual s.d. of ln y),
        ``r2_from_crushing``, and the factors that move it (``;``-separated, "" for none).
    alpha : float
        Significance level of the tests.
    box : Box
        The coding box.
    """

    effects: pd.DataFrame
    features: pd.DataFrame
    alpha: float
    box: Box

    def unmoved(self) -> list[str]:
        """Features that no factor moves."""
        return self.features.loc[self.features["moved_by"] == "", "feature"].tolist()

    def to_csv_frame(self) -> pd.DataFrame:
        """One row per feature and factor: the effects with their feature's summary."""
        return self.effects.merge(self.features, on="feature", how="left")

    def to_text(self, labels: Mapping[str, str] | None = None) -> str:
        """The table as text: feature rows, a column ``effect (p)`` per factor and the verdicts,
        then the effects beyond the crushing point (of the residual of each other feature)."""
        labels = dict(labels or {})
        head = [labels.get(k, k) for k in self.box.keys]
        w = max(17, *(len(h) + 1 for h in head))

        def short(keys_text: str) -> str:
            return ",".join(labels.get(k, k) for k in keys_text.split(";")) if keys_text else "none"

        lines = [f"{'feature':<28}{'n':>4}{'R2':>6}{'noise':>7}{'R2|uF':>7}" + "".join(f"{h:>{w}}" for h in head)
                 + "  moved by / beyond the crushing point by"]
        cells = self._cells("effect", "p_value", "moves", w)
        for r in self.features.itertuples(index=False):
            beyond = "-" if r.feature in CRUSHING else short(r.beyond_crushing_by)
            r2c = "-" if r.feature in CRUSHING else f"{r.r2_from_crushing:.2f}"
            lines.append(f"{r.feature:<28}{r.n:>4}{r.r2:>6.2f}{r.noise:>7.3f}{r2c:>7}{cells[r.feature]}"
                         f"  {short(r.moved_by)} / {beyond}")
        lines += ["", f"{'beyond the crushing point':<52}" + "".join(f"{h:>{w}}" for h in head)]
        cells = self._cells("partial_effect", "partial_p_value", "moves_beyond", w)
        lines += [f"{name:<52}{cells[name]}" for name in self.features["feature"] if name not in CRUSHING]
        lines.append(f"effect: change of ln(feature) from the low to the high end of the box (p-value); * moves "
                     f"it: p < {self.alpha:g} and |effect| > max(noise, {MIN_EFFECT:g}); noise: residual s.d. "
                     f"of ln(feature); R2|uF: R2 of ln(feature) on the crushing point's terms alone; beyond "
                     f"the crushing point: the same for the part of ln(feature) they leave unexplained")
        return "\n".join(lines)

    def _cells(self, effect: str, p: str, moves: str, width: int) -> dict[str, str]:
        """Feature -> its row of ``effect (p)`` cells, ``*`` where it moves, ``-`` where undefined."""
        out: dict[str, str] = {}
        for r in self.effects.itertuples(index=False):
            e, pv, mv = getattr(r, effect), getattr(r, p), getattr(r, moves)
            cell = "-" if not np.isfinite(e) else f"{e:+.3f} ({pv:.1g}){'*' if mv else ' '}"
            out[r.feature] = out.get(r.feature, "") + f"{cell:>{width}}"
        return out


def _ols(X: np.ndarray, y: np.ndarray, spent: int = 0) -> tuple[np.ndarray, np.ndarray, float, float, int]:
    """Least squares with an intercept column first in ``X``: coefficients, p-values, residual
    s.d., R^2 and degrees of freedom (p-values NaN without any); ``spent``: degrees of freedom
    ``y`` has used already (the residual of an earlier fit)."""
    from scipy.special import stdtr

    n, k = X.shape
    b, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ b
    dof = n - k - spent
    tss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(r @ r) / tss if tss > 0 else math.nan
    if dof < 1:
        return b, np.full(k, math.nan), math.nan, r2, dof
    s = math.sqrt(float(r @ r) / dof)
    se = s * np.sqrt(np.diag(np.linalg.pinv(X.T @ X)))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.abs(b) / se
    p = np.where(se > 0, 2.0 * stdtr(dof, -t), np.where(np.abs(b) > 1e-12, 0.0, 1.0))
    return b, p, s, r2, dof


def sensitivity_table(points: Sequence[Mapping[str, float]], features: Sequence[Mapping[str, float]],
                      bounds: Mapping[str, tuple[float, float]], *, alpha: float = 0.05) -> SensitivityTable:
    """The feature x factor sensitivity table of a set of runs (module docstring).

    Parameters
    ----------
    points : sequence of dict, or DataFrame
        Each run's factor values (SI); every key of ``bounds`` must be there. A table (a column
        per factor, a row per run; what :func:`bondcal.study.sensitivity.study_sensitivity` reads
        100,000 runs into) with ``features`` a table too.
    features : sequence of dict, or DataFrame
        Each run's features (:func:`bondcal.core.features.curve_features`), in the same order; the
        first run's names are the columns.
    bounds : dict
        Factor key -> (low, high) of the screening box (SI).
    alpha : float
        Significance level, in (0, 1).

    Returns
    -------
    SensitivityTable

    Raises
    ------
    ConfigError
        Different numbers of points and features, a point without a factor of the box, an
        ``alpha`` out of range, or fewer runs than factors + 2.
    """
    if not 0 < alpha < 1:
        raise ConfigError(f"The 'alpha' of the sensitivity table must be in (0, 1). Got {alpha!r} instead.")
    if len(points) != len(features):
        raise ConfigError(f"sensitivity table: {len(points)} points but {len(features)} feature rows.")
    box = Box(bounds)
    if isinstance(points, pd.DataFrame):
        missing = [k for k in box.keys if k not in points]
        if missing:
            raise ConfigError(f"sensitivity table: the runs have no column for the factor {missing[0]}.")
    for i, pt in enumerate(points if not isinstance(points, pd.DataFrame) else ()):
        missing = [k for k in box.keys if k not in pt]
        if missing:
            raise ConfigError(f"sensitivity table: run {i} has no value for the factor {missing[0]}.")
    if len(points) < box.d + 2:
        raise ConfigError(f"sensitivity table: {len(points)} runs are too few for {box.d} factors; "
                          f"it needs at least {box.d + 2}.")
    if isinstance(points, pd.DataFrame):
        Z = box.encode(points[list(box.keys)].to_numpy(float))
        F = features.astype(float)
    else:
        Z = box.encode(np.array([[float(pt[k]) for k in box.keys] for pt in points]))
        F = pd.DataFrame(list(features), columns=list(features[0]) if features else []).astype(float)
    names = list(F.columns)
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.log(F.where(F > 0))
    eff_rows, feat_rows = [], []
    for name in names:
        e, f = _one_feature(name, logs, Z, box, alpha)
        eff_rows += e
        feat_rows.append(f)
    return SensitivityTable(pd.DataFrame(eff_rows, columns=EFFECT_COLUMNS),
                            pd.DataFrame(feat_rows, columns=FEATURE_COLUMNS), alpha, box)


def _one_feature(name: str, logs: pd.DataFrame, Z: np.ndarray, box: Box, alpha: float):
    """The effect rows and the summary row of one feature."""
    y = logs[name].to_numpy()
    crush = logs[list(CRUSHING)].to_numpy() if all(c in logs for c in CRUSHING) else None
    ok = np.isfinite(y) & (np.isfinite(crush).all(axis=1) if crush is not None else True)
    z = Z[ok]
    varied = np.ptp(z, axis=0) > 1e-12 if z.size else np.zeros(box.d, bool)
    ones = np.ones((int(ok.sum()), 1))
    if ok.sum() < varied.sum() + 2:  # no degrees of freedom: nothing to say
        rows = [(name, k, math.nan, math.nan, False, math.nan, math.nan, False) for k in box.keys]
        return rows, (name, int(ok.sum()), math.nan, math.nan, math.nan, "", "")
    b, p, noise, r2, _ = _ols(np.hstack([ones, z[:, varied]]), y[ok])
    effect, pval = np.full(box.d, math.nan), np.full(box.d, math.nan)
    effect[varied], pval[varied] = b[1:], p[1:]
    moves = (pval < alpha) & (np.abs(effect) > max(noise if np.isfinite(noise) else 0.0, MIN_EFFECT))
    peff, ppval, beyond, r2c = np.full(box.d, math.nan), np.full(box.d, math.nan), np.zeros(box.d, bool), math.nan
    if crush is not None and name not in CRUSHING:
        c = _crushing_terms(crush[ok], int(ok.sum()) - 1)
        bc, _, _, r2c, _ = _ols(np.hstack([ones, c]), y[ok])
        resid = y[ok] - np.hstack([ones, c]) @ bc
        bb, pp, nb, _, dof = _ols(np.hstack([ones, z[:, varied]]), resid, spent=c.shape[1])
        if dof >= 1:
            peff[varied], ppval[varied] = bb[1:], pp[1:]
            beyond = (ppval < alpha) & (np.abs(peff) > max(nb, MIN_EFFECT))
    rows = [(name, k, effect[j], pval[j], bool(moves[j]), peff[j], ppval[j], bool(beyond[j]))
            for j, k in enumerate(box.keys)]
    summary = (name, int(ok.sum()), r2, noise, r2c,
               ";".join(k for k, m in zip(box.keys, moves) if m),
               ";".join(k for k, m in zip(box.keys, beyond) if m))
    return rows, summary


def _crushing_terms(lc: np.ndarray, dof: int) -> np.ndarray:
    """Regressors of the crushing point from ``(ln u_c, ln F_c)`` columns (centred): quadratic
    when ``dof - 5 >= BEYOND_DOF`` (``dof``: runs less the intercept), else linear."""
    c = lc - lc.mean(axis=0)
    if dof - 5 < BEYOND_DOF:
        return c
    return np.column_stack([c, c ** 2, c[:, 0] * c[:, 1]])
