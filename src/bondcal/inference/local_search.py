"""Local search for a target: a trust region around the best run so far.

For responses that are rough near the target (the built-in DEM engine: which force peak is the
crushing point jumps, so points a smooth global model puts on the target scatter by several %),
a global fit spreads its proposals over the box. This search stays near the best run instead:

1. the centre is the run of least eq. 7 error;
2. a local linear model of ln Y on the coded factors, through the centre's own responses, has its
   slopes fitted by weighted least squares to the ``neighbours`` runs nearest the centre
   (Gaussian weights, bandwidth the farthest neighbour's distance): on a rough response the best
   run's offset from a smooth fit is real (the same force peak nearby), so the step starts from it;
3. the first proposal is the centre plus the minimum-norm step that meets the targets on that
   model (2 targets, 4 factors: underdetermined), within the trust region: the cube of half-side
   the trust radius about the centre, inside the box (bounded least squares, a tiny ridge for
   the minimum norm);
4. the other proposals are that point moved along the model's null space (directions it predicts
   leave every response unchanged), uniformly in a ball of the trust radius, then clipped to the
   trust region: on a rough response several nearby tries, each predicted on the target, have a
   real chance to land within the tolerance;
5. the trust radius starts at ``radius`` and is replayed from the rounds already run: times
   ``grow`` after a round that improved on every earlier run, times ``shrink`` after one that did
   not (within ``[min_radius, max_radius]``).

The proposals are a pure function of the runs, their round numbers and the seed, so a study
gives the same numbers alone or resumed. Coordinates are coded (:class:`bondcal.inference.loggp.Box`:
the box is the unit cube, log-scaled factors geometric), so distances and radii are fractions of
the box's sides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bondcal.core.errors import ConfigError
from bondcal.doe.objective import eq7, normalise_weights


@dataclass(frozen=True)
class LocalProposal:
    """The next points of a local search.

    Attributes
    ----------
    points : ndarray, shape (n, d)
        Coded points (inside the unit cube); the first is the model's step, empty when too few runs.
    predicted : ndarray, shape (n, k)
        The local model's responses at ``points`` (the units of the responses).
    centre : ndarray, shape (d,)
        The coded run of least eq. 7 error.
    radius : float
        The trust radius used (coded units).
    """

    points: np.ndarray
    predicted: np.ndarray
    centre: np.ndarray
    radius: float


def trust_radius(errors, rounds, radius: float = 0.08, grow: float = 1.5, shrink: float = 0.5,
                 min_radius: float = 0.01, max_radius: float = 0.5) -> float:
    """The trust radius after the rounds already run (coded units).

    Parameters
    ----------
    errors : (m,) array
        Eq. 7 error of each run (fraction; NaN or inf: failed).
    rounds : (m,) int array
        0 for runs made before the search, ``j >= 1`` for those of its round ``j``.
    radius, grow, shrink, min_radius, max_radius : float
        Start radius, factors after a round that improved / did not, and bounds.
    """
    e = np.where(np.isfinite(errors), errors, np.inf)
    rounds = np.asarray(rounds, int)
    r = float(radius)
    for j in sorted(set(rounds[rounds > 0].tolist())):
        before = e[rounds < j]
        improved = e[rounds == j].min() < (before.min() if before.size else np.inf)
        r = float(np.clip(r * (grow if improved else shrink), min_radius, max_radius))
    return r


def local_fit(U: np.ndarray, log_Y: np.ndarray, centre: np.ndarray, neighbours: int, anchor=None):
    """Weighted least-squares plane of ``log_Y`` about ``centre`` from the nearest runs.

    ``anchor`` (shape (k,)): the plane goes through it at the centre (only the slopes are fitted);
    None fits the intercept too. Returns ``(a, B)``: ``log_Y ~= a + B @ (u - centre)``, ``a`` shape
    (k,), ``B`` shape (k, d).
    """
    D = U - centre
    dist = np.linalg.norm(D, axis=1)
    near = np.argsort(dist, kind="stable")[:neighbours]
    h = max(float(dist[near].max()), 1e-9)
    sw = np.exp(-0.5 * (dist[near] / h) ** 2)  # sqrt of the Gaussian weights
    if anchor is not None:
        A = D[near] * sw[:, None]
        rhs = (log_Y[near] - anchor) * sw[:, None]
        return np.asarray(anchor, float), np.linalg.solve(A.T @ A + 1e-8 * np.eye(A.shape[1]), A.T @ rhs).T
    A = np.column_stack([np.ones(near.size), D[near]]) * sw[:, None]
    ridge = 1e-8 * np.eye(A.shape[1])
    ridge[0, 0] = 0.0
    coef = np.linalg.solve(A.T @ A + ridge, A.T @ (log_Y[near] * sw[:, None]))
    return coef[0], coef[1:].T


def _null_basis(Bw: np.ndarray, d: int) -> np.ndarray:
    """Orthonormal columns spanning the null space of ``Bw`` (the whole space when it is empty)."""
    _, s, Vt = np.linalg.svd(Bw)
    rank = int((s > 1e-10 * max(s.max(initial=0.0), 1e-300)).sum())
    N = Vt[rank:].T
    return N if N.shape[1] else np.eye(d)


def region(centre: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The trust region's corners: the cube of half-side ``radius`` about ``centre`` within the unit cube."""
    return np.maximum(centre - radius, 0.0), np.minimum(centre + radius, 1.0)


def min_norm_step(B: np.ndarray, rhs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The least-norm ``s`` of least ``|B s - rhs|`` with ``lo <= s <= hi`` (bounded least squares
    with a ridge of 1e-6: between exact solutions, the shortest)."""
    from scipy.optimize import lsq_linear

    d = B.shape[1]
    A = np.vstack([B, 1e-3 * np.eye(d)])
    b = np.concatenate([rhs, np.zeros(d)])
    if np.all(hi - lo <= 0):
        return lo.copy()
    return lsq_linear(A, b, bounds=(lo, np.maximum(hi, lo + 1e-15)), method="bvls").x


def propose(U, Y, rounds, targets, weights, n: int, *, seed, radius: float = 0.08,
            neighbours: int | None = None, anchored: bool = True, **rules) -> LocalProposal:
    """The next ``n`` points of the local search (module docstring).

    Parameters
    ----------
    U : (m, d) array
        Coded runs (:meth:`bondcal.inference.loggp.Box.encode`).
    Y : (m, k) array
        Their responses (positive; a row with NaN or <= 0 is a failed run and is left out).
    rounds : (m,) int array
        0 for runs made before the search, ``j >= 1`` for its round ``j`` (:func:`trust_radius`).
    targets, weights : (k,) arrays
        Measured values (units of ``Y``) and eq. 7 weights (normalised here).
    n : int
        Points to propose.
    seed : int or sequence of int
        Seed of the null-space samples.
    radius : float
        Start trust radius (coded units, fraction of the box's side).
    neighbours : int, optional
        Runs in the local fit (default ``2 (d + 1)``).
    anchored : bool
        The local model goes through the centre's own responses (default; on a rough response the
        best run's offset from a smooth fit is kept) or fits its intercept too.
    **rules
        ``grow``, ``shrink``, ``min_radius``, ``max_radius`` of :func:`trust_radius`.
    """
    U = np.atleast_2d(np.asarray(U, float))
    Y = np.atleast_2d(np.asarray(Y, float))
    rounds = np.asarray(rounds, int)
    t = np.asarray(targets, float)
    if not (U.shape[0] == Y.shape[0] == rounds.shape[0]) or Y.shape[1] != t.size:
        raise ConfigError(f"local search: {U.shape[0]} runs, {Y.shape[0]} response rows and {rounds.shape[0]} "
                          f"round numbers, {Y.shape[1]} responses and {t.size} targets do not match.")
    w = normalise_weights(weights, t.size, "local search")
    d = U.shape[1]
    ok = np.isfinite(U).all(axis=1) & np.isfinite(Y).all(axis=1) & (Y > 0).all(axis=1)
    if ok.sum() < d + 1 or n < 1:
        empty = np.zeros((0, d))
        return LocalProposal(empty, np.zeros((0, t.size)), np.full(d, np.nan), float(radius))
    e = eq7(Y[ok], t, w)
    r = trust_radius(e, rounds[ok], radius, **rules)
    best = int(np.argmin(e))
    centre = U[ok][best]
    a, B = local_fit(U[ok], np.log(Y[ok]), centre, neighbours or 2 * (d + 1),
                     np.log(Y[ok][best]) if anchored else None)
    sw = np.sqrt(w)
    Bw = B * sw[:, None]
    lo, hi = region(centre, r)
    base = centre + min_norm_step(Bw, (np.log(t) - a) * sw, lo - centre, hi - centre)
    N = _null_basis(Bw, d)
    rng = np.random.default_rng(seed)
    pts = [base]
    for _ in range(n - 1):
        z = rng.standard_normal(N.shape[1])
        z *= r * rng.random() ** (1.0 / N.shape[1]) / max(float(np.linalg.norm(z)), 1e-300)
        pts.append(np.clip(base + N @ z, lo, hi))
    P = np.array(pts)
    return LocalProposal(P, np.exp(a + (P - centre) @ B.T), centre, r)
