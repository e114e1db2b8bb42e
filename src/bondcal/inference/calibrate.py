"""Inverse calibration: the factor values whose predicted responses match the measured ones.

Paper eq. 7 on a trained surrogate: minimise ``sum_i w_i |Y_i(x) - Y_i0| / |Y_i0|`` over the
factor box (weights 0.5/0.5 by default), with some factors optionally fixed, and return several
distinct candidates with their predicted responses and errors, like the paper's Table 6.

Search, in coded units (each free factor mapped to [-1, 1] over its bounds):

1. a particle swarm (:func:`bondcal.surrogate.pso.minimize`) over the whole box, the swarm
   evaluated in one batched prediction per iteration;
2. local polish with L-BFGS-B (scipy, bounded) from the swarm's best distinct personal bests and
   from Latin-hypercube starts spread over the box. Eq. 7 has kinks where an error crosses zero,
   so the polish minimises the smooth ``sum_i w_i y_i^2`` instead (same minimisers wherever the
   targets can be met exactly), its gradient by forward differences predicted in one batch;
   candidates are then ranked by eq. 7 itself, the unpolished swarm positions among them;
3. candidates kept in order of error, each at least ``min_distance`` (coded, Euclidean over the
   free factors) from those already kept.
"""

from __future__ import annotations

import html
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.optimize import minimize as scipy_minimize
from scipy.stats import qmc
from threadpoolctl import threadpool_limits

from bondcal.core.errors import ConfigError, check_number, unknown_key
from bondcal.core.io import jsonable
from bondcal.doe.objective import normalise_weights, relative_error, weighted_relative_error
from bondcal.surrogate import pso
from bondcal.surrogate.base import MAX_EXTRAPOLATION, widths_outside


class CalibrationWarning(UserWarning):
    """A calibration that runs but may mislead (targets outside the data, too few candidates)."""


@dataclass
class InverseResult:
    """Candidates of an inverse calibration.

    Attributes
    ----------
    candidates : DataFrame
        One row per candidate, best first (index ``rank`` from 1): every factor (original units;
        fixed ones included), every predicted response, ``rel_error_pct_<response>`` for each
        target, ``error_pct`` (eq. 7, weighted, %) and ``sum_error_pct`` (the plain sum of the
        relative errors, which is what the paper's Table 6 prints as "y").
    targets, weights : dict
        Response -> measured value; response -> weight (normalised to sum to 1).
    bounds : dict
        Factor -> (lo, hi) searched (original units).
    fixed : dict
        Factor -> value held fixed.
    warnings : list of str
    n_evaluations : int
        Surrogate evaluations made.
    seconds : float
    surrogate_kind : str
    factor_units, response_units : dict
    """

    candidates: pd.DataFrame
    targets: dict
    weights: dict
    bounds: dict
    fixed: dict
    warnings: list = field(default_factory=list)
    n_evaluations: int = 0
    seconds: float = 0.0
    surrogate_kind: str = ""
    factor_units: dict = field(default_factory=dict)
    response_units: dict = field(default_factory=dict)

    @property
    def best(self) -> pd.Series:
        """The candidate with the lowest eq. 7 error."""
        return self.candidates.iloc[0]

    def to_dict(self) -> dict:
        """JSON-ready dictionary (candidates as a list of records)."""
        recs = [
            {"rank": int(r), **jsonable(dict(row.items()))}
            for r, row in self.candidates.iterrows()
        ]
        return {
            "surrogate_kind": self.surrogate_kind,
            "targets": self.targets,
            "weights": self.weights,
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "fixed": self.fixed,
            "candidates": recs,
            "warnings": list(self.warnings),
            "n_evaluations": self.n_evaluations,
            "seconds": self.seconds,
            "factor_units": self.factor_units,
            "response_units": self.response_units,
        }

    def _header(self) -> list[str]:
        units = {**self.factor_units, **self.response_units}
        out = []
        for c in self.candidates.columns:
            u = units.get(c, "%" if c.endswith("_pct") or "_pct_" in c else "")
            out.append(f"{c} ({u})" if u else c)
        return out

    def to_text(self) -> str:
        """Plain-text table like the paper's Table 6, with the targets and any warnings."""
        t = ", ".join(f"{k} = {v:.6g} {self.response_units.get(k, '')}".rstrip() for k, v in self.targets.items())
        w = ", ".join(f"{k} {v:.3g}" for k, v in self.weights.items())
        lines = [f"Inverse calibration on the {self.surrogate_kind} surrogate: targets {t}; weights {w}."]
        if self.fixed:
            lines.append("Fixed: " + ", ".join(f"{k} = {v:.6g}" for k, v in self.fixed.items()) + ".")
        body = self.candidates.copy()
        body.columns = self._header()
        lines.append(body.to_string(float_format=lambda v: f"{v:.6g}"))
        for i, msg in enumerate(self.warnings, 1):
            lines.append(f"Note {i}: {msg}")
        return "\n".join(lines)

    def to_html(self) -> str:
        """HTML table (for the report) with the same content as :meth:`to_text`."""
        body = self.candidates.copy()
        body.columns = self._header()
        t = ", ".join(f"{k} = {v:.6g}" for k, v in self.targets.items())
        table = body.to_html(float_format=lambda v: f"{v:.6g}", classes="inverse-candidates", border=0)
        notes = "".join(f"<li>{html.escape(m)}</li>" for m in self.warnings)
        cap = html.escape(f"Inverse calibration ({self.surrogate_kind}): targets {t}")
        return f"<figure><figcaption>{cap}</figcaption>{table}" + (f"<ol>{notes}</ol>" if notes else "") + "</figure>"


def _warn(msgs: list[str], text: str, stacklevel: int = 4) -> None:
    """Note ``text`` and warn at the caller of :func:`invert` (``_warn`` <- a check <- invert <- it)."""
    msgs.append(text)
    warnings.warn(text, CalibrationWarning, stacklevel=stacklevel)


def invert(
    surrogate,
    targets: Mapping[str, float],
    *,
    weights: Mapping[str, float] | Sequence[float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    fixed: Mapping[str, float] | None = None,
    n_candidates: int = 5,
    min_distance: float = 0.1,
    n_starts: int = 20,
    pso_particles: int = 40,
    pso_iterations: int = 60,
    seed: int = 0,
) -> InverseResult:
    """Find factor values whose predicted responses match ``targets`` (paper eq. 7, Table 6).

    Parameters
    ----------
    surrogate : fitted surrogate
        Anything from :mod:`bondcal.surrogate` (``predict``, ``factor_names_``, ...).
    targets : dict
        Response name -> measured value (original units, non-zero), e.g.
        ``{"crushing_displacement_m": 4.5e-4, "crushing_load_N": 58.668}``.
    weights : dict or sequence, optional
        Weight per target (normalised to sum to 1); default equal (the paper's 0.5/0.5).
    bounds : dict, optional
        Factor -> (lo, hi) to search (original units); default the training range of each factor.
    fixed : dict, optional
        Factor -> value held fixed (not searched).
    n_candidates : int
        Distinct candidates to return.
    min_distance : float
        Least Euclidean distance between two candidates, coded units over the free factors.
    n_starts : int
        Local polishes (best distinct swarm positions first, then Latin-hypercube starts).
    pso_particles, pso_iterations : int
        Size and length of the global swarm search.
    seed : int
        Seed of the swarm and of the starts; the same seed gives the same candidates.

    Returns
    -------
    InverseResult

    Warns
    -----
    CalibrationWarning
        A target outside the range of the training responses (saying how far), bounds or fixed
        values outside the training range, fewer distinct candidates than asked.
    """
    t_start = time.perf_counter()
    fnames = list(surrogate.factor_names_)
    rnames = list(surrogate.response_names_)
    notes: list[str] = []
    owner = "invert"
    tnames, tvals, w, tcols = _checked_targets(surrogate, targets, weights, notes, owner)
    lo_all, hi_all, fixed_vals = _search_box(surrogate, bounds, fixed, notes, owner)
    box = {name: (float(lo_all[c]), float(hi_all[c])) for c, name in enumerate(fnames)}
    free = [c for c, n in enumerate(fnames) if n not in fixed_vals]
    if not free:
        raise ConfigError("invert has no factor left to search: every factor is fixed.")
    n_candidates = check_number(n_candidates, "n_candidates", owner, lo=1, lo_closed=True, integer=True)
    min_distance = check_number(min_distance, "min_distance", owner, lo=0, lo_closed=True)
    n_starts = check_number(n_starts, "n_starts", owner, lo=0, lo_closed=True, integer=True)
    from bondcal.limits import check_count

    check_count(n_starts, "local polishes (n_starts)", owner, advice="ask for fewer starts")
    check_count(n_candidates, "candidates (n_candidates)", owner, advice="ask for fewer candidates")

    base = np.array([fixed_vals.get(n, 0.0) for n in fnames], dtype=float)
    obj = _CodedObjective(surrogate, base, free, lo_all[free], hi_all[free], tcols, tvals, w)
    U, err = _search(obj, min_distance, n_starts, pso_particles, pso_iterations, seed)
    order = np.argsort(err, kind="stable")
    keep = _distinct(U[order], min_distance, n_candidates)
    if len(keep) < n_candidates:
        _warn(
            notes,
            f"Only {len(keep)} candidate{'s' if len(keep) != 1 else ''} at least {min_distance:g} coded units apart were found "
            f"(asked for {n_candidates}); lower min_distance or raise n_starts.",
            stacklevel=3,
        )
    return InverseResult(
        candidates=_candidate_table(surrogate, obj.decode(keep), tnames, tvals, w, tcols, owner),
        targets={n: float(v) for n, v in zip(tnames, tvals)},
        weights={n: float(v) for n, v in zip(tnames, w)},
        bounds=box,
        fixed=fixed_vals,
        warnings=notes,
        n_evaluations=obj.n_eval,
        seconds=time.perf_counter() - t_start,
        surrogate_kind=getattr(surrogate, "kind", type(surrogate).__name__),
        factor_units=dict(zip(fnames, surrogate.factor_units_)),
        response_units=dict(zip(rnames, surrogate.response_units_)),
    )


def _checked_targets(surrogate, targets, weights, notes: list[str], owner: str):
    """Targeted responses, their values, normalised weights and columns; warns for a target
    outside the training responses."""
    rnames = list(surrogate.response_names_)
    runits = dict(zip(rnames, surrogate.response_units_))
    if not targets:
        raise ConfigError(f"invert needs at least one target; responses of this surrogate: {', '.join(rnames)}.")
    tnames = []
    tvals = []
    for name, value in targets.items():
        if name not in rnames:
            raise unknown_key(name, rnames, "the targets (responses of the surrogate)")
        v = check_number(value, f"target {name}", owner)
        if v == 0.0:
            raise ConfigError(f"The target of {name} must be non-zero (the relative error divides by it). Got 0.")
        tnames.append(name)
        tvals.append(v)
    tvals = np.asarray(tvals)
    if isinstance(weights, Mapping):
        for name in weights:
            if name not in tnames:
                raise unknown_key(name, tnames, "the weights (targeted responses)")
        w_raw = [weights.get(n, 0.0) for n in tnames]
    else:
        w_raw = weights
    w = normalise_weights(w_raw, len(tnames), "invert")
    tcols = [rnames.index(n) for n in tnames]

    for c, name in enumerate(tnames):
        lo = surrogate.output_min_[tcols[c]]
        hi = surrogate.output_max_[tcols[c]]
        v = tvals[c]
        if v < lo or v > hi:
            gap = lo - v if v < lo else v - hi
            u = runits.get(name, "")
            if not widths_outside(v, lo, hi) <= MAX_EXTRAPOLATION:  # 1e308: a typing or unit error, not a target
                raise ConfigError((f"Target {name} = {v:.6g} {u} lies {'below' if v < lo else 'above'} the training "
                                   f"range [{lo:.6g}, {hi:.6g}] {u} by more than {MAX_EXTRAPOLATION:g} times its "
                                   f"width; the surrogate says nothing there. Is the value (its unit) right?")
                                  .replace("  ", " "))
            _warn(
                notes,
                f"Target {name} = {v:.6g} {u} lies {'below' if v < lo else 'above'} the training range "
                f"[{lo:.6g}, {hi:.6g}] {u} by {gap:.4g} {u} ({gap / (hi - lo) * 100:.1f} % of the range); "
                "the surrogate extrapolates there.".replace("  ", " "),
            )
    return tnames, tvals, w, tcols


def _search_box(surrogate, bounds, fixed, notes: list[str], owner: str):
    """Lower and upper search bounds of every factor, and the fixed values; warns for bounds or
    fixed values outside the training range."""
    fnames = list(surrogate.factor_names_)
    lo_all = np.asarray(surrogate.input_min_, float).copy()
    hi_all = np.asarray(surrogate.input_max_, float).copy()
    for name, (lo, hi) in (bounds or {}).items():
        if name not in fnames:
            raise unknown_key(name, fnames, "the bounds (factors of the surrogate)")
        lo = check_number(lo, f"lower bound of {name}", owner)
        hi = check_number(hi, f"upper bound of {name}", owner)
        if not lo < hi:
            raise ConfigError(f"The bounds of {name} must satisfy lo < hi. Got ({lo:g}, {hi:g}).")
        if not math.isfinite(hi - lo):  # -1e308:1e308: the coding overflowed and a candidate was inf
            raise ConfigError(f"The bounds of {name} ({lo:g}, {hi:g}) are too wide: hi - lo overflows.")
        c = fnames.index(name)
        if lo < lo_all[c] or hi > hi_all[c]:
            _warn(
                notes,
                f"Bounds of {name} [{lo:.6g}, {hi:.6g}] reach outside the training range "
                f"[{lo_all[c]:.6g}, {hi_all[c]:.6g}]; the surrogate extrapolates there.",
            )
        lo_all[c], hi_all[c] = lo, hi
    fixed_vals: dict[str, float] = {}
    for name, value in (fixed or {}).items():
        if name not in fnames:
            raise unknown_key(name, fnames, "the fixed factors (factors of the surrogate)")
        v = check_number(value, f"fixed {name}", owner, lo=-math.inf)
        c = fnames.index(name)
        if v < surrogate.input_min_[c] or v > surrogate.input_max_[c]:
            _warn(
                notes,
                f"Fixed {name} = {v:.6g} is outside the training range "
                f"[{surrogate.input_min_[c]:.6g}, {surrogate.input_max_[c]:.6g}]; the surrogate extrapolates there.",
            )
        fixed_vals[name] = v
    return lo_all, hi_all, fixed_vals


class _CodedObjective:
    """Eq. 7 on the surrogate over the free factors in coded units (-1..1), counting predictions."""

    step = 1e-7  # coded units, forward differences

    def __init__(self, surrogate, base, free, flo, fhi, tcols, tvals, w) -> None:
        self.surrogate, self.base, self.free, self.flo, self.fhi = surrogate, base, free, flo, fhi
        self.tcols, self.tvals, self.w = tcols, tvals, w
        self.d = len(free)
        self.n_eval = 0

    def decode(self, U: np.ndarray) -> np.ndarray:
        X = np.tile(self.base, (len(U), 1))
        X[:, self.free] = self.flo + (np.clip(U, -1.0, 1.0) + 1.0) * 0.5 * (self.fhi - self.flo)
        return X

    def __call__(self, U: np.ndarray) -> np.ndarray:
        self.n_eval += len(U)
        Y = self.surrogate.predict(self.decode(U))[:, self.tcols]
        return weighted_relative_error(Y, self.tvals, self.w)

    def squared_error(self, u: np.ndarray) -> tuple[float, np.ndarray]:
        """Smooth stand-in of eq. 7 for the polish: sum_i w_i y_i^2 and its gradient, the
        d + 1 points of the forward differences predicted in one batch."""
        P = np.vstack([u, u + self.step * np.eye(self.d)])
        self.n_eval += len(P)
        rel = (self.surrogate.predict(self.decode(P))[:, self.tcols] - self.tvals) / np.abs(self.tvals)
        f = (rel * rel) @ self.w
        return float(f[0]), (f[1:] - f[0]) / self.step


def _search(obj: _CodedObjective, min_distance: float, n_starts: int, pso_particles: int, pso_iterations: int,
            seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A global swarm search, then local polishes from its distinct best points and from
    Latin-hypercube starts; every point reached (coded) and its eq.-7 error."""
    d = obj.d
    rng = np.random.default_rng(seed)
    with threadpool_limits(limits=1, user_api="blas"):
        res = pso.minimize(
            obj,
            -np.ones(d),
            np.ones(d),
            n_particles=pso_particles,
            n_iterations=pso_iterations,
            seed=rng,
        )
        # Starts: distinct personal bests of the swarm (best first), then space-filling points.
        order = np.argsort(res.personal_best_fun)
        starts = _distinct(res.personal_best[order], min_distance, n_starts // 2 or 1)
        n_lhs = max(n_starts - len(starts), 0)
        if n_lhs:
            lhs = qmc.LatinHypercube(d=d, seed=rng).random(n_lhs) * 2.0 - 1.0
            starts = np.vstack([starts, lhs])
        points = [res.personal_best[order]]
        for u0 in starts:
            opt = scipy_minimize(
                obj.squared_error, u0, jac=True, method="L-BFGS-B", bounds=[(-1.0, 1.0)] * d,
                options={"maxiter": 100, "ftol": 1e-15, "gtol": 1e-12},
            )
            points.append(np.clip(opt.x, -1.0, 1.0)[None, :])
        U = np.vstack(points)
        err = obj(U)
    return U, err


def _candidate_table(surrogate, X: np.ndarray, tnames, tvals, w, tcols, owner: str) -> pd.DataFrame:
    """The candidates (rank 1 = best): factors, predicted responses, relative errors (%)."""
    Yall = surrogate.predict(X)
    if not np.all(np.isfinite(Yall)):
        from bondcal.core.errors import InputFileError

        raise InputFileError(f"{owner}: the {surrogate.kind} surrogate predicts non-finite responses inside the "
                             f"search box; check the model file (train it again).")
    rows = pd.DataFrame(X, columns=list(surrogate.factor_names_))
    for c, name in enumerate(surrogate.response_names_):
        rows[name] = Yall[:, c]
    rel = relative_error(Yall[:, tcols], tvals) * 100.0
    for c, name in enumerate(tnames):
        rows[f"rel_error_pct_{name}"] = rel[:, c]
    rows["error_pct"] = rel @ w
    rows["sum_error_pct"] = rel.sum(axis=1)
    rows.index = pd.RangeIndex(1, len(rows) + 1, name="rank")
    return rows


def _distinct(U: np.ndarray, min_distance: float, n: int) -> np.ndarray:
    """The first ``n`` rows of ``U`` (already ordered) at least ``min_distance`` from earlier picks."""
    kept: list[np.ndarray] = []
    for u in U:
        if all(np.linalg.norm(u - v) >= min_distance for v in kept) and (min_distance > 0 or not any(np.array_equal(u, v) for v in kept)):
            kept.append(u)
            if len(kept) == n:
                break
    return np.array(kept).reshape(len(kept), U.shape[1])
