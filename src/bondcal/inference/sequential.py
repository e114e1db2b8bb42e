"""Sequential calibration: a deterministic, resumable planner of DEM runs toward the targets.

The planner does not own the simulations. It is a pure function of the runs done so far and the
seed:

1. :meth:`SequentialPlanner.initial_design`: a Latin hypercube of ``n_init`` points (default
   2 x the factor count), centred-discrepancy optimised, in the coded box (:class:`bondcal.inference.loggp.Box`:
   geometric coding of positive factors).
2. :meth:`SequentialPlanner.next_batch`: given every run done (factors, responses, status), the
   next ``batch_size`` points (one per worker). It fits a :class:`bondcal.inference.loggp.LogResponseGP`
   (one GP per response on ln Y) to the ``ok`` runs. It then maximises the **expected improvement
   of the eq. 7 error** over the best verified run. EI is computed by Monte Carlo from the GPs'
   predictive distributions, with fixed quasi-random normal draws (common random numbers), so it
   is deterministic and smooth in x. Candidates come from a Sobol set over the whole box plus
   Gaussian clouds around the best runs (a trust region), refined once around the best
   candidates. Further points of a batch come from the kriging believer: the GP's own mean at the
   chosen point is added as data with the kernel kept, and EI is maximised again.
3. :meth:`SequentialPlanner.stop` says why to stop: a verified run within the tolerance, the
   budget spent, or stalled (the best error has not improved by 1 % in ``stall_runs`` runs).

Escape. DEM responses are not smooth everywhere: the built-in engine's displacement jumps by
several % where a small change flips which force peak is the crushing point, so a region can
hold the best run and yet no run within the tolerance. When ``ESCAPE_AFTER`` runs in a row
have not improved the best error by 1 %, the best run and the runs since repel new points
within ``ESCAPE_RADIUS`` (coded). The solution set of two targets in five factors is
three-dimensional, so EI then looks for another part of it.

A failed run (status other than ``ok``, or a missing response) is infeasible. It is left out of
the fit, and EI is multiplied by ``1 - exp(-r^2 / (2 * 0.1^2))`` around it (r coded distance),
so the planner moves away from it instead of crashing or repeating it. Every run done also
repels new points within about 0.02 coded units: DEM engines are deterministic, so a repeat
teaches nothing.

Resumability. Inputs are put in a canonical order before fitting, and the random streams are
seeded by ``(seed, number of runs done)``. A study that stores each proposed batch as planned
runs, and calls :meth:`next_batch` only once all of them are finished, proposes exactly the same
points after an interruption.

:func:`run_sequential` is a convenience loop for benchmarks and tests:
``evaluate(points) -> list of responses or None``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from bondcal.core.errors import ConfigError, check_number
from bondcal.doe.objective import eq7, normalise_weights, weighted_relative_error
from bondcal.inference.loggp import Box, LogResponseGP, lhs, ok_mask, response_matrix, standard_normals
from bondcal.limits import check_count

#: Radius (coded units) of the repulsion around a failed run.
FAILED_RADIUS = 0.1
#: Radius (coded units) of the repulsion around every run done (a deterministic engine repeats itself).
DONE_RADIUS = 0.02

#: Runs without a 1 % improvement after which the planner leaves the region of the best run ...
ESCAPE_AFTER = 4
#: ... by repelling new points within this coded distance of the best run and the runs since.
ESCAPE_RADIUS = 0.15

STOP_REASONS = ("tolerance", "budget", "stalled")


@dataclass(frozen=True)
class Stop:
    """Why a sequential calibration stops: ``reason`` in :data:`STOP_REASONS` and one line."""

    reason: str
    message: str


def eq7_errors(Y: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Eq. 7 per row (fraction; :func:`bondcal.doe.objective.weighted_relative_error`); NaN where a
    response is missing."""
    return weighted_relative_error(Y, targets, weights)


class SequentialPlanner:
    """Plans DEM runs toward the targets (see the module docstring).

    Parameters
    ----------
    space : dict or Box
        Factor key -> (lo, hi), SI, or a :class:`bondcal.inference.loggp.Box`.
    targets : dict
        Response name -> measured value (SI, > 0), e.g. ``{"crushing_displacement_m": 4.5e-4,
        "crushing_load_N": 58.668}``.
    weights : dict or sequence, optional
        Eq. 7 weights (normalised); default equal.
    n_init : int, optional
        Runs of the space-filling start; default 2 x the factor count. 0: none, for a warm start
        from runs done elsewhere (the paper method's verification rounds).
    batch_size : int
        Points per proposal (one per worker).
    tolerance : float
        Eq. 7 error (fraction, > 0) a verified run must reach; 0.01 is 1 %.
    max_runs : int
        Budget of runs, the start included (>= ``n_init``).
    seed : int
    log : bool or collection of str
        Geometric coding of factors (see :class:`bondcal.inference.loggp.Box`).
    stall_runs : int, optional
        Stop as stalled when the last ``stall_runs`` runs improved the best error by less than
        1 % of it; default max(10, 2 x the factor count). 0 never stalls.
    mc_samples : int
        Monte Carlo draws of the expected improvement.
    """

    def __init__(self, space, targets: Mapping[str, float], weights=None, *, n_init: int | None = None,
                 batch_size: int = 1, tolerance: float = 0.01, max_runs: int = 25, seed: int = 0,
                 log=True, stall_runs: int | None = None, mc_samples: int = 128):
        owner = "sequential calibration"
        self.box = space if isinstance(space, Box) else Box(space, log=log)
        d = self.box.d
        if not targets:
            raise ConfigError("Sequential calibration needs at least one target.")
        self.names = list(targets)
        self.targets = np.array([check_number(v, f"target {k}", owner, lo=0) for k, v in targets.items()])
        if isinstance(weights, Mapping):
            unknown = [k for k in weights if k not in self.names]
            if unknown:
                raise ConfigError(f"Weight for {unknown[0]}, which is not a target ({', '.join(self.names)}).")
            weights = [weights.get(k, 0.0) for k in self.names]
        self.weights = normalise_weights(weights, len(self.names), owner)
        self.tolerance = check_number(tolerance, "tolerance", owner, lo=0)
        self.n_init = check_number(2 * d if n_init is None else n_init, "n_init", owner, lo=0,
                                   lo_closed=True, integer=True)
        if self.n_init == 1:
            raise ConfigError(f"The start design n_init of {owner} must be 0 (a warm start) or at least 2. Got 1.")
        self.batch_size = check_number(batch_size, "batch_size", owner, lo=1, lo_closed=True, integer=True)
        check_count(self.batch_size, "points of one batch (batch_size; each refits the GP)", owner, "max_batch")
        check_count(max_runs, "runs of the budget (max_runs; the GP is fitted to all of them)", owner, "max_gp_runs")
        self.max_runs = check_number(max_runs, "max_runs", owner, lo=1, lo_closed=True, integer=True)
        if self.max_runs < self.n_init:
            raise ConfigError(f"The budget max_runs = {self.max_runs} of {owner} is smaller than its start "
                              f"design of n_init = {self.n_init} runs.")
        self.seed = check_number(seed, "seed", owner, lo=0, lo_closed=True, integer=True)
        self.stall_runs = check_number(max(10, 2 * d) if stall_runs is None else stall_runs, "stall_runs",
                                       owner, lo=0, lo_closed=True, integer=True)
        self.mc_samples = check_number(mc_samples, "mc_samples", owner, lo=8, lo_closed=True, integer=True)
        self._init_U = lhs(d, self.n_init, [self.seed, 0])
        self.gp_ = None  # the GP of the last proposal

    # -- the runs ---------------------------------------------------------------------------
    def _runs(self, X_done, Y_done, status_done):
        X = self.box.matrix(X_done)
        Y = response_matrix(Y_done if Y_done is not None else [None] * len(X), self.names, len(X))
        ok = ok_mask(Y, status_done)
        return X, Y, ok

    def errors(self, X_done, Y_done, status_done=None) -> np.ndarray:
        """Eq. 7 error of each run (fraction); NaN for a failed run."""
        _, Y, ok = self._runs(X_done, Y_done, status_done)
        e = eq7_errors(Y, self.targets, self.weights)
        e[~ok] = np.nan
        return e

    def best(self, X_done, Y_done, status_done=None) -> tuple[int | None, float]:
        """Index and eq. 7 error of the best verified run (None, inf when no run is ok)."""
        e = self.errors(X_done, Y_done, status_done)
        if not np.any(np.isfinite(e)):
            return None, math.inf
        i = int(np.nanargmin(e))
        return i, float(e[i])

    def initial_design(self) -> list[dict[str, float]]:
        """The space-filling start: ``n_init`` point dicts (SI)."""
        return self.box.points(self.box.decode(self._init_U))

    # -- stopping ---------------------------------------------------------------------------
    def stop(self, X_done, Y_done, status_done=None) -> Stop | None:
        """Why to stop now (tolerance met by a run, budget spent, stalled), or None."""
        e = self.errors(X_done, Y_done, status_done)
        n = len(e)
        best = np.fmin.accumulate(np.where(np.isfinite(e), e, np.inf)) if n else np.zeros(0)
        if n and best[-1] <= self.tolerance:
            i = int(np.nanargmin(e))
            return Stop("tolerance", f"run {i + 1} is within the tolerance: eq. 7 error {100 * e[i]:.3g} % "
                                     f"<= {100 * self.tolerance:.3g} % after {n} runs.")
        if n >= self.max_runs:
            b = f"{100 * best[-1]:.3g} %" if n and math.isfinite(best[-1]) else "none ok"
            return Stop("budget", f"the budget of {self.max_runs} runs is spent; best eq. 7 error {b}.")
        s = self.stall_runs
        if s and n >= self.n_init + s and math.isfinite(best[-1]):
            before = best[n - s - 1]
            if not best[-1] < 0.99 * before:
                return Stop("stalled", f"the last {s} runs improved the best eq. 7 error by less than 1 % "
                                       f"(best {100 * best[-1]:.3g} % after {n} runs).")
        return None

    stop_reason = stop

    # -- proposals --------------------------------------------------------------------------
    def next_batch(self, X_done, Y_done, status_done=None, *, log_var=None) -> list[dict[str, float]]:
        """The next points to simulate (point dicts, SI); [] when :meth:`stop` says stop.

        Parameters
        ----------
        X_done : (n, d) array in box key order, or list of point dicts
            Every run done so far (any order).
        Y_done : (n, k) array in target order, or list of response dicts / sequences / None
        status_done : sequence of str, optional
            Run statuses; a run is used when ``ok`` and its responses are finite and > 0.
        log_var : (n, k) array, optional
            Known variance of each run's ln Y (packing ensemble: ``(sd / mean)^2 / N``).
        """
        X, Y, ok = self._runs(X_done, Y_done, status_done)
        if self.stop(X, Y, status_done) is not None:
            return []
        room = self.max_runs - len(X)
        U_done = self.box.encode(X) if len(X) else np.zeros((0, self.box.d))
        missing = [u for u in self._init_U if not _near_any(u, U_done, 1e-6)]
        if missing:
            return self.box.points(self.box.decode(np.array(missing[:room])))
        q = min(self.batch_size, room)
        rng = np.random.default_rng([self.seed, len(X), 1])
        if ok.sum() < 3:  # nothing to fit yet: more space-filling points
            more = lhs(self.box.d, q, [self.seed, len(X), 2])
            return self.box.points(self.box.decode(more))
        lv = None if log_var is None else np.atleast_2d(np.asarray(log_var, float))[ok]
        with threadpool_limits(limits=1, user_api="blas"):
            gp = LogResponseGP(seed=self.seed).fit(U_done[ok], Y[ok], log_var=lv)
            self.gp_ = gp  # the fit of the runs done (the batch's kriging believers come after)
            e = eq7_errors(Y[ok], self.targets, self.weights)
            best = float(e.min())
            order = np.argsort(e, kind="stable")
            anchors = U_done[ok][order[:3]]
            Zn = standard_normals(self.mc_samples, len(self.names), [self.seed, 3])
            repel = [(U_done[~ok], FAILED_RADIUS), (U_done, DONE_RADIUS)]
            stuck = self._stuck(U_done, ok, Y)
            if len(stuck):
                repel.append((stuck, ESCAPE_RADIUS))
                anchors = anchors[[not _near_any(a, stuck, ESCAPE_RADIUS) for a in anchors]]
            chosen: list[np.ndarray] = []
            for j in range(q):
                u = self._maximise(gp, best, anchors, Zn, repel + [(np.array(chosen).reshape(-1, self.box.d), DONE_RADIUS)], rng)
                chosen.append(u)
                if j + 1 < q:
                    gp = gp.believe(u[None, :])
        return self.box.points(self.box.decode(np.array(chosen)))

    def _stuck(self, U_done, ok, Y) -> np.ndarray:
        """The best run and the runs since it, when more than ``ESCAPE_AFTER`` runs (and at least
        a batch) have not improved the best error by 1 %: the region to leave."""
        e = np.where(ok, eq7_errors(np.where(ok[:, None], Y, 1.0), self.targets, self.weights), np.inf)
        best = np.inf
        last = 0
        for i, v in enumerate(e):
            if v < 0.99 * best:
                best, last = v, i
        since = len(e) - 1 - max(last, self.n_init - 1)  # proposals only, not the start design
        if since < max(ESCAPE_AFTER, self.batch_size):
            return np.zeros((0, self.box.d))
        return U_done[last:][ok[last:]]

    def expected_improvement(self, gp: LogResponseGP, U, best: float, Zn) -> np.ndarray:
        """Monte Carlo EI of the eq. 7 error at coded points ``U`` (m, d) over ``best``."""
        mu, var = gp.predict(U)
        sd = np.sqrt(var)
        t = self.targets
        # (m, S, k) draws of the responses of a new run
        Yd = np.exp(mu[:, None, :] + sd[:, None, :] * Zn[None, :, :])
        err = eq7(Yd, t, self.weights)
        return np.maximum(best - err, 0.0).mean(axis=1)

    def _maximise(self, gp, best, anchors, Zn, repel, rng) -> np.ndarray:
        from scipy.stats import qmc

        d = self.box.d
        glob = qmc.Sobol(d=d, scramble=True, seed=rng).random_base2(10)
        local = [np.clip(a + s * rng.standard_normal((256, d)), 0.0, 1.0) for a in anchors for s in (0.03, 0.1, 0.25)]
        C = np.vstack([glob, *local])

        def score(P):
            a = self.expected_improvement(gp, P, best, Zn)
            for R, r in repel:
                if len(R):
                    d2 = ((P[:, None, :] - R[None, :, :]) ** 2).sum(axis=2)
                    a = a * np.prod(1.0 - np.exp(-d2 / (2 * r * r)), axis=1)
            return a

        a = score(C)
        top = C[np.argsort(-a, kind="stable")[:4]]
        R = np.vstack([np.clip(t + s * rng.standard_normal((128, d)), 0.0, 1.0) for t in top for s in (0.01, 0.04)])
        C2 = np.vstack([C, R])
        a2 = np.concatenate([a, score(R)])
        if not np.any(a2 > 0):  # no improvement expected anywhere: the lowest predicted error
            mu, _ = gp.predict(C2)
            err = eq7(np.exp(mu), self.targets, self.weights)
            far = np.ones(len(C2), bool)
            for Rp, r in repel:
                if len(Rp):
                    far &= ((C2[:, None, :] - Rp[None, :, :]) ** 2).sum(axis=2).min(axis=1) > r * r
            err = np.where(far, err, np.inf)
            return C2[int(np.argmin(err))]
        return C2[int(np.argmax(a2))]


def _near_any(u: np.ndarray, U: np.ndarray, tol: float) -> bool:
    return bool(len(U)) and bool(np.any(np.max(np.abs(U - u), axis=1) <= tol))


@dataclass
class SequentialResult:
    """What :func:`run_sequential` did.

    Attributes
    ----------
    points : list of dict
        Every run, in the order simulated (SI).
    responses : ndarray (n, k)
        NaN for failed runs; columns in the planner's target order.
    status : list of str
    errors : ndarray (n,)
        Eq. 7 error per run (fraction; NaN when failed).
    best_error : ndarray (n,)
        Best verified error after each run (the convergence curve).
    best_index : int or None
    stop : Stop or None
    batches : list of int
        Size of each proposal.
    seconds : float
        Wall time, simulations included.
    """

    points: list
    responses: np.ndarray
    status: list
    errors: np.ndarray
    best_error: np.ndarray
    best_index: int | None
    stop: Stop | None
    batches: list = field(default_factory=list)
    seconds: float = 0.0

    def runs_to(self, tolerance: float) -> int | None:
        """Runs needed for a verified eq. 7 error below ``tolerance`` (None if never)."""
        hit = np.flatnonzero(self.best_error < tolerance)
        return int(hit[0]) + 1 if hit.size else None

    def to_dict(self) -> dict:
        fin = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {"points": self.points, "responses": [[fin(v) for v in r] for r in self.responses],
                "status": self.status, "errors": [fin(v) for v in self.errors],
                "best_error": [fin(v) for v in self.best_error], "best_index": self.best_index,
                "stop": None if self.stop is None else {"reason": self.stop.reason, "message": self.stop.message},
                "batches": self.batches, "seconds": self.seconds}


def run_sequential(evaluate: Callable[[list[dict]], Sequence], planner: SequentialPlanner,
                   callback: Callable[[SequentialResult], None] | None = None) -> SequentialResult:
    """Simulate the planner's proposals until it says stop.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(points) -> list`` with, per point, a dict of responses (SI), a sequence in the
        planner's target order, or None for a failed run.
    planner : SequentialPlanner
    callback : callable, optional
        Called with the result so far after each batch.
    """
    t0 = time.perf_counter()
    points: list[dict] = []
    rows: list = []
    status: list[str] = []
    batches: list[int] = []
    while True:
        batch = planner.next_batch(points, rows, status)
        if not batch:
            break
        out = list(evaluate(batch))
        if len(out) != len(batch):
            raise ConfigError(f"evaluate returned {len(out)} results for {len(batch)} points.")
        for p, r in zip(batch, out):
            points.append(p)
            rows.append(r)
            y = response_matrix([r], planner.names, 1)[0]
            status.append("ok" if r is not None and np.all(np.isfinite(y) & (y > 0)) else "failed")
        batches.append(len(batch))
        if callback is not None:
            callback(_result(planner, points, rows, status, batches, t0))
    return _result(planner, points, rows, status, batches, t0)


def _result(planner, points, rows, status, batches, t0) -> SequentialResult:
    Y = response_matrix(rows, planner.names, len(points)) if points else np.zeros((0, len(planner.names)))
    e = planner.errors(points, Y, status) if points else np.zeros(0)
    best = np.fmin.accumulate(np.where(np.isfinite(e), e, np.inf)) if len(e) else e
    i, _ = planner.best(points, Y, status) if points else (None, math.inf)
    return SequentialResult(points=list(points), responses=Y, status=list(status), errors=e, best_error=best,
                            best_index=i, stop=planner.stop(points, Y, status) if points else None,
                            batches=list(batches), seconds=time.perf_counter() - t0)


def ensemble_mean(Y_by_packing) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean, sample s.d. (ddof 1; 0 for one packing) and count over packings.

    Parameters
    ----------
    Y_by_packing : array_like, shape (N, n, k) or (N, k)
        Responses of the same points on N packings (NaN for a failed run: left out).

    Returns
    -------
    mean, sd : ndarray, shape (n, k) or (k,)
    n : int
        Packings (N).
    """
    A = np.asarray(Y_by_packing, float)
    if A.ndim < 2 or A.shape[0] < 1:
        raise ConfigError(f"An ensemble needs at least one packing. Got shape {A.shape}.")
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(A, axis=0)
            cnt = np.sum(np.isfinite(A), axis=0)
            sd = np.where(cnt > 1, np.nanstd(A, axis=0, ddof=1) if A.shape[0] > 1 else 0.0, 0.0)
    return mean, sd, int(A.shape[0])


def ensemble_log_var(mean, sd, n: int) -> np.ndarray:
    """Variance of ln of an ensemble mean, ``(sd / mean)^2 / n``: the ``log_var`` of the planner."""
    mean = np.asarray(mean, float)
    sd = np.asarray(sd, float)
    with np.errstate(all="ignore"):
        return np.where(mean > 0, (sd / mean) ** 2 / max(int(n), 1), 0.0)
