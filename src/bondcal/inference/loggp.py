"""The factor box and the Gaussian process of log responses that sequential calibration, the
posterior and the out-of-reach diagnosis share.

:class:`Box` codes factors to the unit cube. A factor with ``lo > 0`` is coded geometrically by
default (``u = ln(x / lo) / ln(hi / lo)``, :func:`bondcal.doe.coding.geometric_coded`), since DEM
responses are close to power laws of stiffness, strength and bond radius; others are coded linearly.

:class:`LogResponseGP` fits one scikit-learn ``GaussianProcessRegressor`` per response to ln Y on
the coded factors (mapped to [-1, 1] inside). The kernel is::

    C1 * (1 + x . x')  +  C2 * Matern52(ARD)  +  White

The linear part is a Bayesian power law, so a handful of runs already gives a sensible trend.
The Matern part takes what bends; its length scales are kept >= 0.2 (a tenth of the box), so
that jumps are not fitted as fine structure. The white term is the nugget for a DEM run's
non-smooth scatter: on the built-in engine it is about 1-2 %, with jumps of several % in the
displacement where a small change flips which force peak is the crushing point. A run's known variance of ln Y, for example from a
packing ensemble, is added per run through ``alpha``. The predictive variance includes the
nugget: it is the variance of a new run's ln Y, which is what a verification run will show.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.exceptions import NotFittedError

from bondcal.core.errors import ConfigError, check_number
from bondcal.doe.coding import geometric_coded, geometric_natural


class Box:
    """Factors with their ranges, coded to the unit cube.

    Parameters
    ----------
    bounds : dict
        Factor key -> (lo, hi) in SI; ``lo < hi``. The order of the keys is the column order.
    log : bool or collection of str
        Geometric coding: True for every factor with ``lo > 0`` (default), False for none, or the
        keys to code geometrically.
    """

    def __init__(self, bounds: Mapping[str, tuple[float, float]], log=True):
        if not bounds:
            raise ConfigError("The factor box is empty: give at least one factor with (lo, hi).")
        self.keys = list(bounds)
        lo, hi = [], []
        for k, pair in bounds.items():
            try:
                a, b = pair
            except (TypeError, ValueError):
                raise ConfigError(f"The range of factor {k} must be (lo, hi). Got {pair!r}.") from None
            a = check_number(a, f"lower bound of {k}", "the factor box")
            b = check_number(b, f"upper bound of {k}", "the factor box")
            if not a < b:
                raise ConfigError(f"The range of factor {k} must satisfy lo < hi. Got ({a:g}, {b:g}).")
            lo.append(a)
            hi.append(b)
        self.lo = np.array(lo)
        self.hi = np.array(hi)
        if log is True:
            self.log = self.lo > 0
        elif log is False or log is None:
            self.log = np.zeros(len(self.keys), bool)
        else:
            chosen = set(log)
            for k in chosen:
                if k not in self.keys:
                    raise ConfigError(f"Log-scaled factor {k} is not in the box ({', '.join(self.keys)}).")
            self.log = np.array([k in chosen for k in self.keys])
            bad = [k for k, lg, a in zip(self.keys, self.log, self.lo) if lg and a <= 0]
            if bad:
                raise ConfigError(f"Factor {bad[0]} cannot be log-scaled: its lower bound is not > 0.")

    @property
    def d(self) -> int:
        return len(self.keys)

    def bounds(self) -> dict[str, tuple[float, float]]:
        return {k: (float(a), float(b)) for k, a, b in zip(self.keys, self.lo, self.hi)}

    def to_dict(self) -> dict:
        return {"bounds": {k: [a, b] for k, (a, b) in self.bounds().items()},
                "log": [k for k, lg in zip(self.keys, self.log) if lg]}

    @classmethod
    def from_dict(cls, d: dict) -> "Box":
        return cls({k: tuple(v) for k, v in d["bounds"].items()}, log=d.get("log", True))

    def encode(self, X) -> np.ndarray:
        """Natural values (n, d) -> coded (n, d); the box maps to [0, 1] (outside: beyond it)."""
        X = np.atleast_2d(np.asarray(X, float))
        U = np.empty_like(X)
        g = self.log
        U[:, g] = geometric_coded(X[:, g], self.lo[g], self.hi[g], centred=False)
        U[:, ~g] = (X[:, ~g] - self.lo[~g]) / (self.hi[~g] - self.lo[~g])
        return U

    def decode(self, U) -> np.ndarray:
        """Coded (n, d) -> natural values (n, d)."""
        U = np.atleast_2d(np.asarray(U, float))
        X = np.empty_like(U)
        g = self.log
        X[:, g] = geometric_natural(U[:, g], self.lo[g], self.hi[g], centred=False)
        X[:, ~g] = self.lo[~g] + U[:, ~g] * (self.hi[~g] - self.lo[~g])
        return X

    def points(self, X) -> list[dict[str, float]]:
        """Rows of natural values -> point dicts (factor key -> SI value)."""
        return [{k: float(v) for k, v in zip(self.keys, row)} for row in np.atleast_2d(X)]

    def matrix(self, points) -> np.ndarray:
        """Point dicts, or an (n, d) array in key order, -> an (n, d) array."""
        if isinstance(points, np.ndarray):
            X = np.atleast_2d(points.astype(float))
        else:
            pts = list(points)
            if not pts:
                return np.zeros((0, self.d))
            if isinstance(pts[0], Mapping):
                try:
                    X = np.array([[float(p[k]) for k in self.keys] for p in pts])
                except KeyError as exc:
                    raise ConfigError(f"A run lacks factor {exc.args[0]} of the box.") from None
            else:
                X = np.atleast_2d(np.asarray(pts, float))
        if X.shape[1] != self.d:
            raise ConfigError(f"Runs need {self.d} factor columns ({', '.join(self.keys)}). Got {X.shape[1]}.")
        return X


def response_matrix(Y, names: Sequence[str], n: int) -> np.ndarray:
    """Responses as dicts / sequences / None (a failed run) -> (n, k) array with NaN for missing."""
    k = len(names)
    if isinstance(Y, np.ndarray) and Y.dtype != object:
        out = np.atleast_2d(Y.astype(float))
        if out.shape != (n, k):
            raise ConfigError(f"Responses need shape ({n}, {k}) (runs x {', '.join(names)}). Got {out.shape}.")
        return out
    rows = list(Y)
    if len(rows) != n:
        raise ConfigError(f"There are {n} runs but {len(rows)} response rows.")
    out = np.full((n, k), np.nan)
    for i, r in enumerate(rows):
        if r is None:
            continue
        if isinstance(r, Mapping):
            out[i] = [float(r.get(name, np.nan)) for name in names]
        else:
            v = np.asarray(r, float).ravel()
            if v.size != k:
                raise ConfigError(f"Run {i + 1} has {v.size} responses; {k} expected ({', '.join(names)}).")
            out[i] = v
    return out


def ok_mask(Y: np.ndarray, status=None) -> np.ndarray:
    """Runs usable for a fit: status ``ok`` (when given) and every response finite and > 0."""
    good = np.all(np.isfinite(Y) & (Y > 0), axis=1)
    if status is not None:
        st = list(status)
        if len(st) != len(Y):
            raise ConfigError(f"There are {len(Y)} runs but {len(st)} statuses.")
        good &= np.array([s == "ok" for s in st], bool)
    return good


def canonical_order(U: np.ndarray) -> np.ndarray:
    """A row order that depends only on the rows' values (so fits ignore the store's order)."""
    if len(U) == 0:
        return np.arange(0)
    return np.lexsort(np.round(U, 12).T[::-1])


class LogResponseGP(BaseEstimator):
    """One Gaussian process per response on ln Y (see the module docstring).

    It follows the estimator contract of the surrogates (:mod:`bondcal.surrogate.base`): a
    keyword-only ``__init__`` that only stores (``get_params``, ``clone``), ``fit`` returning
    ``self``, learned attributes ending in ``_``, ``predict`` refusing an unfitted model. It is
    not a :class:`bondcal.surrogate.base.SurrogateBase` kind: it works in coded factors and ln Y,
    and ``predict`` gives the variance beside the mean.

    Parameters
    ----------
    restarts : int
        Extra optimiser restarts of the kernel hyper-parameters (seeded).
    seed : int
    nugget_bounds : (float, float)
        Bounds of the white-noise variance, in units of the variance of ln Y (``normalize_y``).
    """

    def __init__(self, *, restarts: int = 2, seed: int = 0, nugget_bounds=(1e-8, 1e-1)):
        self.restarts = restarts
        self.seed = seed
        self.nugget_bounds = nugget_bounds

    def _kernel(self, d: int):
        from sklearn.gaussian_process.kernels import ConstantKernel as C
        from sklearn.gaussian_process.kernels import DotProduct, Matern, WhiteKernel

        return (C(0.1, (1e-4, 1e2)) * DotProduct(sigma_0=1.0, sigma_0_bounds="fixed")
                + C(0.1, (1e-4, 1e2)) * Matern(length_scale=np.full(d, 0.7), length_scale_bounds=(0.2, 2e1), nu=2.5)
                + WhiteKernel(1e-4, self.nugget_bounds))

    def fit(self, U, Y, log_var=None, kernels=None) -> "LogResponseGP":
        """Fit to coded factors ``U`` (n, d) and positive responses ``Y`` (n, k).

        ``log_var`` (n, k): known variance of each run's ln Y (added to the kernel's diagonal).
        ``kernels``: fitted kernels to reuse as they are (no optimisation), one per response.
        """
        import warnings

        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor

        from bondcal.limits import check_count

        # the fit keeps n x n kernel matrices (and their gradients, d + 1 of them): sized first
        check_count(len(U), "runs to fit a Gaussian process to (n x n matrices)", "the Gaussian process of ln Y",
                    "max_gp_runs", "fit it to fewer runs")
        U = np.atleast_2d(np.asarray(U, float))
        Y = np.atleast_2d(np.asarray(Y, float))
        order = canonical_order(U)
        U, Y = U[order], Y[order]
        Z = np.log(Y)
        lv = None if log_var is None else np.atleast_2d(np.asarray(log_var, float))[order]
        self.U_, self.Z_ = U, Z
        self.models_ = []
        for j in range(Z.shape[1]):
            z = Z[:, j]
            alpha = 1e-10 if lv is None else np.maximum(lv[:, j], 0.0) / max(z.var(), 1e-300) + 1e-10
            fixed = kernels is not None
            gp = GaussianProcessRegressor(
                kernel=kernels[j] if fixed else self._kernel(U.shape[1]), alpha=alpha, normalize_y=True,
                optimizer=None if fixed else "fmin_l_bfgs_b", n_restarts_optimizer=0 if fixed else self.restarts,
                random_state=self.seed)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                warnings.simplefilter("ignore", UserWarning)
                gp.fit(2.0 * U - 1.0, z)
            self.models_.append(gp)
        return self

    @property
    def kernels_(self) -> list:
        return [m.kernel_ for m in self.models_]

    def predict(self, U) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance of ln Y of a new run at coded ``U`` (m, d): two (m, k) arrays.

        The kernel is evaluated here in numpy, with the fitted hyper-parameters and scikit-learn's
        own Cholesky factor and weights. The numbers are the same as ``GaussianProcessRegressor
        .predict`` gives (tested), without its per-call overhead: the posterior's MCMC calls this
        thousands of times.
        """
        from scipy.linalg import solve_triangular

        self._check_fitted()
        V = 2.0 * np.atleast_2d(np.asarray(U, float)) - 1.0
        mu = np.empty((len(V), len(self.models_)))
        var = np.empty_like(mu)
        for j, m in enumerate(self.models_):
            (c1, s0), (c2, ls), white = self._params(m)
            Xt = m.X_train_
            D = (V[:, None, :] - Xt[None, :, :]) / ls
            r = np.sqrt(np.maximum((D * D).sum(axis=2), 0.0)) * math.sqrt(5.0)
            Kt = c1 * (s0 * s0 + V @ Xt.T) + c2 * (1.0 + r + r * r / 3.0) * np.exp(-r)
            ys = float(np.ravel(m._y_train_std)[0])
            mu[:, j] = (Kt @ m.alpha_).ravel() * ys + float(np.ravel(m._y_train_mean)[0])
            W = solve_triangular(m.L_, Kt.T, lower=True, check_finite=False)
            prior = c1 * (s0 * s0 + (V * V).sum(axis=1)) + c2 + white
            var[:, j] = np.maximum(prior - (W * W).sum(axis=0), 0.0) * ys * ys
        return mu, var

    def _check_fitted(self) -> None:
        if not hasattr(self, "models_"):
            raise NotFittedError(f"This {type(self).__name__} is not fitted yet; call fit() first.")

    @staticmethod
    def _params(m):
        k = m.kernel_
        lin, mat, white = k.k1.k1, k.k1.k2, k.k2
        return ((float(lin.k1.constant_value), float(lin.k2.sigma_0)),
                (float(mat.k1.constant_value), np.asarray(mat.k2.length_scale, float)), float(white.noise_level))

    def nugget_(self) -> np.ndarray:
        """Fitted white-noise variance of ln Y per response (original units of ln Y)."""
        out = []
        for m in self.models_:
            white = m.kernel_.k2.noise_level
            out.append(white * float(m._y_train_std) ** 2)
        return np.array(out)

    def believe(self, U_new) -> "LogResponseGP":
        """The same GP, hyper-parameters kept, with its own mean at ``U_new`` added as data
        (the kriging believer of batch proposals)."""
        mu, _ = self.predict(U_new)
        other = LogResponseGP(restarts=self.restarts, seed=self.seed, nugget_bounds=self.nugget_bounds)
        U = np.vstack([self.U_, np.atleast_2d(U_new)])
        return other.fit(U, np.exp(np.vstack([self.Z_, mu])), kernels=self.kernels_)

    def describe(self) -> list[dict]:
        """JSON-ready fitted hyper-parameters per response."""
        out = []
        for m in self.models_:
            k = m.kernel_
            out.append({"kernel": str(k), "log_marginal_likelihood": float(m.log_marginal_likelihood_value_)})
        return out


def lhs(d: int, n: int, seed) -> np.ndarray:
    """A Latin hypercube of ``n`` points in [0, 1]^d, centred-discrepancy optimised, seeded."""
    from scipy.stats import qmc

    if n <= 0:
        return np.zeros((0, d))
    return qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed), optimization="random-cd").random(n)


def standard_normals(n: int, k: int, seed) -> np.ndarray:
    """``n`` quasi-random standard-normal draws in ``k`` dimensions (scrambled Sobol, seeded)."""
    from scipy.special import ndtri
    from scipy.stats import qmc

    m = max(1, math.ceil(math.log2(max(n, 2))))
    P = qmc.Sobol(d=k, scramble=True, seed=np.random.default_rng(seed)).random_base2(m)[:n]
    return ndtri(np.clip(P, 1e-12, 1 - 1e-12))
