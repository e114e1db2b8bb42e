"""Say when the target is out of reach: which response the box cannot give, and which factor,
moved which way, brings it closer.

From the runs a first-order model is fitted by least squares: ``ln Y_i = a_i + b_i . v``, with the
factors coded to [-1, 1] over the box (geometrically for positive factors, so the model is a power
law, as DEM responses in stiffness, strength and bond radius nearly are). On that model the best
compromise inside the box solves the bounded least-squares problem::

    min_v  sum_i w_i^2 (ln T_i - a_i - b_i . v)^2     subject to  -1 <= v <= 1

(``scipy.optimize.lsq_linear``). The response with the largest weighted residual there is the one
that cannot be reached. The factor to move is the one at a bound whose outward move lowers that
objective fastest (its gradient, the bound's multiplier). Moved alone, the fitted power law says
where it would meet the missed response's target, and the line gives that value as "about".
If no bound is active, the factor with the largest effect on the missed response is named, in
the direction that closes the gap. When that response alone could be met inside the box (its
fitted range over the box holds its target), the box is not what stops it: the targets pull
against each other (two series, or two features, that no one set meets on this model), and the
line says so.

When that model does meet every target inside the box, the miss is the runs', not the box's. The
line then also gives the runs' **local scatter**: the median, over pairs of runs closer than
:data:`SCATTER_RADIUS` coded to each other, of the eq. 7 difference between the two after the
fitted trend is removed. A smooth response has almost none. The built-in DEM's crushing point
flips between force peaks within a few hundredths of the box, and a scatter above the tolerance
says that a run within it comes by chance, not by a better search.

:func:`diagnose_reach` is pure. It returns None when the best verified error is within the
tolerance, and otherwise a :class:`ReachDiagnosis` whose ``line`` is the one sentence for the CLI
and the report.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from bondcal.core.errors import ConfigError
from bondcal.doe.objective import eq7, normalise_weights
from bondcal.inference.loggp import Box, ok_mask, response_matrix
from bondcal.inference.text import factor_label, format_value, unit_of

#: Runs closer than this (coded, [0, 1] per factor) are neighbours for the local scatter.
SCATTER_RADIUS = 0.1
#: Pairs of neighbours the local scatter needs before it is stated.
SCATTER_MIN_PAIRS = 3


@dataclass
class ReachDiagnosis:
    """Why the best verified run misses the targets.

    Attributes
    ----------
    line : str
        One sentence: the response, how far the box gets it, and the factor to move which way.
    response : str
        The response the box cannot reach (largest weighted residual of the best compromise).
    factor : str
        The factor to move; ``direction`` is ``"raise"`` or ``"lower"``.
    direction : str
    at_bound : bool
        True when the factor sits at its bound in the compromise (moving it means leaving the box).
    suggested_value : float or None
        Where the fitted power law, moving that factor alone, meets the missed response's target (SI).
    best_error : float
        Best verified eq. 7 error of the runs (fraction).
    model_error : float
        Eq. 7 error of the fitted model's best compromise inside the box (fraction).
    reachable_in_model : bool
        The fitted first-order model meets every target inside the box (the miss is then the
        model's curvature or too few runs, and the line says so).
    compromise : dict
        Factor -> value (SI) of the fitted model's best compromise.
    effects : dict
        Response -> factor -> coefficient b (ln Y per coded unit, half the box).
    local_scatter : float or None
        Median eq. 7 difference (fraction) between runs closer than :data:`SCATTER_RADIUS` coded,
        the fitted trend removed; None with fewer than :data:`SCATTER_MIN_PAIRS` such pairs.
    """

    line: str
    response: str
    factor: str
    direction: str
    at_bound: bool
    suggested_value: float | None
    best_error: float
    model_error: float
    reachable_in_model: bool
    compromise: dict = field(default_factory=dict)
    effects: dict = field(default_factory=dict)
    local_scatter: float | None = None

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("line", "response", "factor", "direction", "at_bound",
                                              "suggested_value", "best_error", "model_error",
                                              "reachable_in_model", "compromise", "effects", "local_scatter")}


def fit_first_order(V: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``Z = a + V b`` per column: intercepts (k,) and effects (k, d)."""
    A = np.hstack([np.ones((len(V), 1)), V])
    coef, *_ = np.linalg.lstsq(A, Z, rcond=None)
    return coef[0], coef[1:].T


def local_scatter(U: np.ndarray, residuals: np.ndarray, weights: np.ndarray,
                  radius: float = SCATTER_RADIUS) -> tuple[float | None, int]:
    """Median eq. 7 difference between neighbouring runs, their trend removed.

    Parameters
    ----------
    U : (n, d) array
        Coded factors of the runs ([0, 1] over the box).
    residuals : (n, k) array
        ln Y of each run minus the fitted trend there.
    weights : (k,) array
        Eq. 7 weights (summing to 1).
    radius : float
        Coded distance under which two runs are neighbours.

    Returns
    -------
    (scatter, pairs)
        The median over neighbouring pairs of ``sum_i w_i |exp(r_pi - r_qi) - 1|`` (fraction; None
        with fewer than :data:`SCATTER_MIN_PAIRS` pairs) and the number of pairs.
    """
    from scipy.spatial import cKDTree

    pairs = np.array(sorted(cKDTree(U).query_pairs(radius)), dtype=int).reshape(-1, 2)
    if len(pairs) < SCATTER_MIN_PAIRS:
        return None, len(pairs)
    diff = np.abs(np.expm1(residuals[pairs[:, 0]] - residuals[pairs[:, 1]])) @ weights
    return float(np.median(diff)), len(pairs)


def diagnose_reach(space, X, Y, targets: Mapping[str, float], *, status=None, weights=None,
                   tolerance: float = 0.01, symbols: Mapping[str, str] | None = None,
                   units: Mapping[str, str] | None = None) -> ReachDiagnosis | None:
    """Diagnose an unreached target (see the module docstring).

    Parameters
    ----------
    space : dict or Box
        Factor key -> (lo, hi), SI: the box the calibration searched.
    X, Y : runs
        Factors ((n, d) array or point dicts) and responses ((n, k) array or dicts / None).
    targets : dict
        Response -> measured value (SI, > 0).
    status : sequence of str, optional
    weights : dict or sequence, optional
        Eq. 7 weights (default equal).
    tolerance : float
        Eq. 7 error (fraction) under which nothing is said (None is returned).
    symbols, units : dict, optional
        Factor -> label (default X1..X5 for the paper's keys) and factor/response -> unit.

    Returns
    -------
    ReachDiagnosis or None
    """
    from scipy.optimize import lsq_linear

    box = space if isinstance(space, Box) else Box(space)
    names = list(targets)
    t = np.array([float(targets[k]) for k in names])
    if np.any(~np.isfinite(t)) or np.any(t <= 0):
        raise ConfigError(f"Targets must be finite and > 0 for the reach diagnosis. Got {dict(zip(names, t))}.")
    if isinstance(weights, Mapping):
        weights = [weights.get(k, 0.0) for k in names]
    w = normalise_weights(weights, len(names), "the reach diagnosis")
    Xm = box.matrix(X)
    Ym = response_matrix(Y, names, len(Xm))
    ok = ok_mask(Ym, status)
    if ok.sum() < 2:
        raise ConfigError(f"The reach diagnosis needs at least 2 ok runs; got {int(ok.sum())}.")
    err = eq7(Ym[ok], t, w)
    best_error = float(err.min())
    if best_error <= tolerance:
        return None
    V = 2.0 * box.encode(Xm[ok]) - 1.0
    Z = np.log(Ym[ok])
    a, B = fit_first_order(V, Z)
    lnT = np.log(t)
    sol = lsq_linear(w[:, None] * B, w * (lnT - a), bounds=(-1.0, 1.0), method="bvls")
    v = np.clip(sol.x, -1.0, 1.0)
    r = lnT - a - B @ v  # log residual per response: > 0 means the target lies above the compromise
    y_comp = np.exp(a + B @ v)
    model_error = float(eq7(y_comp, t, w))
    i = int(np.argmax(w * np.abs(r)))
    resp = names[i]
    reachable = model_error <= tolerance

    g = -2.0 * (B.T @ (w ** 2 * r))  # gradient of the objective in v
    at_hi = v >= 1.0 - 1e-9
    at_lo = v <= -1.0 + 1e-9
    outward = np.where(at_hi & (g < 0), -g, 0.0) + np.where(at_lo & (g > 0), g, 0.0)
    if np.any(outward > 0) and not reachable:
        j = int(np.argmax(outward))
        raise_it = bool(at_hi[j])
        at_bound = True
    else:
        j = int(np.argmax(np.abs(B[i])))
        raise_it = bool(r[i] * B[i, j] > 0)
        at_bound = bool((at_hi[j] and raise_it) or (at_lo[j] and not raise_it))
    key = box.keys[j]
    suggested = None
    if abs(B[i, j]) > 1e-12:
        vj = v[j] + r[i] / B[i, j]
        if math.isfinite(vj) and abs(vj) < 50:
            row = (v + 1.0) / 2.0
            row[j] = (vj + 1.0) / 2.0
            suggested = float(box.decode(row[None, :])[0, j])
            if (suggested > float(box.decode(((v + 1.0) / 2.0)[None, :])[0, j])) != raise_it:
                suggested = None

    lab = factor_label(key, symbols)
    fname = key if lab == key else f"{key} ({lab})"
    ru = unit_of(resp, units)
    fu = unit_of(key, units)
    lo, hi = box.lo[j], box.hi[j]
    verb = "raising" if raise_it else "lowering"
    bound_txt = (f"above its upper bound {format_value(hi, fu, 3)}" if raise_it else f"below its lower bound {format_value(lo, fu, 3)}") \
        if at_bound else ("within the box" if not reachable else "")
    gap = 100.0 * (y_comp[i] - t[i]) / t[i]
    scatter, n_pairs = local_scatter((V + 1.0) / 2.0, Z - (a + V @ B.T), w)
    if reachable:
        line = (f"No run reached the tolerance ({100 * best_error:.3g} % > {100 * tolerance:.3g} %), yet the "
                f"fitted first-order effects meet every target inside the box (model error "
                f"{100 * model_error:.3g} %): the target looks reachable, and more runs near that compromise "
                "should get there.")
        if scatter is not None and scatter > tolerance:
            line += (f" Runs closer than {SCATTER_RADIUS:g} coded to each other differ by a median "
                     f"{100 * scatter:.2g} % (eq. 7, {n_pairs} pairs, the trend removed): the response is rough "
                     "at the tolerance's scale, so a run within it comes by chance, and more runs raise that "
                     "chance; a tolerance below the scatter asks for a finer match than the model resolves.")
    elif abs(lnT[i] - a[i]) <= np.abs(B[i]).sum():  # alone, the box gives it: the targets conflict
        line = (f"The targets cannot all be met at once inside the box (each could be alone): at the fitted effects' "
                f"best compromise {resp} is {format_value(y_comp[i], ru, 3)} against the target "
                f"{format_value(t[i], ru, 3)} ({gap:+.0f} %); {verb} {fname} {bound_txt} brings it closer, "
                f"or the targets disagree under this model (another product, test or size, or the "
                f"granule-to-granule scatter)".replace("  ", " "))
    else:
        line = (f"{resp} cannot be reached inside the box: the closest the fitted effects come is "
                f"{format_value(y_comp[i], ru, 3)} against the target {format_value(t[i], ru, 3)} ({gap:+.0f} %); {verb} {fname} "
                f"{bound_txt} brings it closer".replace("  ", " "))
        if suggested is not None:
            line += f" (the fitted power law meets the target near {format_value(suggested, fu, 3)})"
        line += "."
    effects = {n: {k: float(B[c, jj]) for jj, k in enumerate(box.keys)} for c, n in enumerate(names)}
    compromise = {k: float(x) for k, x in zip(box.keys, box.decode(((v + 1.0) / 2.0)[None, :])[0])}
    return ReachDiagnosis(line=line, response=resp, factor=key, direction="raise" if raise_it else "lower",
                          at_bound=at_bound, suggested_value=suggested, best_error=best_error,
                          model_error=model_error, reachable_in_model=reachable, compromise=compromise,
                          effects=effects, local_scatter=scatter)
