"""Particle swarm optimisation (paper eq. 5-6), vectorised over the swarm and seeded.

One PSO serves both the network weights (:mod:`bondcal.surrogate.psobp`) and the inverse search
(:mod:`bondcal.inference.calibrate`). The objective receives the whole swarm at once, ``f(X) -> (P,)``
for ``X`` of shape ``(P, D)``, so a network evaluates all particles in one batched pass.

Update, per particle and dimension, with ``r1, r2 ~ U(0, 1)``::

    v <- u v + c1 r1 (p_best - x) + c2 r2 (g_best - x),   |v| <= v_max
    x <- x + v,                                           lower <= x <= upper

``u`` falls linearly from ``inertia[0]`` to ``inertia[1]`` over the iterations. Written here
rather than taken from a library (pyswarms and others) because the paper's variant (linear inertia,
position and velocity clamps, a swarm-batched objective, a recorded convergence curve) is a dozen
lines and the seeded, reproducible stream matters more than options.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bondcal.core.errors import check_number


@dataclass(frozen=True)
class PSOResult:
    """Outcome of :func:`minimize`.

    Attributes
    ----------
    x : ndarray, shape (D,)
        Best position found (global best).
    fun : float
        Objective at ``x``.
    history : ndarray, shape (n_iterations + 1,)
        Global best objective after the initial swarm and after each iteration.
    personal_best : ndarray, shape (P, D)
        Each particle's best position (starts for a local polish).
    personal_best_fun : ndarray, shape (P,)
    n_evaluations : int
        Particle evaluations made (P per iteration, plus the initial swarm).
    """

    x: np.ndarray
    fun: float
    history: np.ndarray
    personal_best: np.ndarray
    personal_best_fun: np.ndarray
    n_evaluations: int


def minimize(
    fun: Callable[[np.ndarray], np.ndarray],
    lower,
    upper,
    *,
    n_particles: int = 30,
    n_iterations: int = 100,
    c1: float = 2.0,
    c2: float = 2.0,
    inertia: tuple[float, float] = (0.9, 0.4),
    velocity_fraction: float = 0.2,
    initial: np.ndarray | None = None,
    seed: int | np.random.Generator | None = 0,
) -> PSOResult:
    """Minimise ``fun`` over the box ``[lower, upper]`` with a particle swarm.

    Parameters
    ----------
    fun : callable
        ``fun(X)`` with ``X`` of shape (P, D) returns the P objective values.
    lower, upper : array_like, shape (D,)
        Position limits.
    n_particles, n_iterations : int
        Swarm size M and number of velocity/position updates.
    c1, c2 : float
        Cognitive and social acceleration coefficients (paper: 2.0).
    inertia : (float, float)
        Inertia weight at the first and the last iteration (linear in between).
    velocity_fraction : float
        ``v_max`` as a fraction of ``upper - lower``.
    initial : ndarray, shape (m, D), optional
        Positions to place in the initial swarm (the rest is uniform in the box).
    seed : int or numpy Generator
        Random stream; the same seed gives the same result.

    Returns
    -------
    PSOResult
    """
    n_particles = check_number(n_particles, "n_particles", "pso", lo=1, lo_closed=True, integer=True)
    n_iterations = check_number(n_iterations, "n_iterations", "pso", lo=0, lo_closed=True, integer=True)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    D = lower.size
    v_max = velocity_fraction * (upper - lower)

    x = rng.uniform(lower, upper, (n_particles, D))
    if initial is not None:
        init = np.clip(np.atleast_2d(np.asarray(initial, float))[:n_particles], lower, upper)
        x[: len(init)] = init
    v = rng.uniform(-v_max, v_max, (n_particles, D))
    f = np.asarray(fun(x), dtype=float)
    f = np.where(np.isfinite(f), f, np.inf)
    p_best, p_fun = x.copy(), f.copy()
    g = int(np.argmin(p_fun))
    g_best, g_fun = p_best[g].copy(), float(p_fun[g])
    history = [g_fun]

    w0, w1 = inertia
    for it in range(n_iterations):
        u = w0 + (w1 - w0) * (it / max(n_iterations - 1, 1))
        r1 = rng.random((n_particles, D))
        r2 = rng.random((n_particles, D))
        v = u * v + c1 * r1 * (p_best - x) + c2 * r2 * (g_best - x)
        np.clip(v, -v_max, v_max, out=v)
        x = np.clip(x + v, lower, upper)
        f = np.asarray(fun(x), dtype=float)
        f = np.where(np.isfinite(f), f, np.inf)
        better = f < p_fun
        p_best[better] = x[better]
        p_fun[better] = f[better]
        g = int(np.argmin(p_fun))
        if p_fun[g] < g_fun:
            g_best, g_fun = p_best[g].copy(), float(p_fun[g])
        history.append(g_fun)

    return PSOResult(
        x=g_best,
        fun=g_fun,
        history=np.asarray(history),
        personal_best=p_best,
        personal_best_fun=p_fun,
        n_evaluations=n_particles * (n_iterations + 1),
    )
