"""Baselines the PSO-BP surrogate is compared with.

- ``bp``: the same network and training without PSO (Nguyen-Widrow random start);
- ``gp``: a Gaussian process (Kriging), scikit-learn's ``GaussianProcessRegressor`` with an
  anisotropic RBF kernel times a constant plus white noise, one process per response, on inputs
  scaled to [-1, 1];
- ``rsm``: a full quadratic response surface (Design-Expert's "quadratic model") fitted by least
  squares in coded units.

Every baseline saves through :mod:`bondcal.surrogate.serialize` as plain numbers: the GP as its
fitted kernel hyper-parameters (the training data are saved with every kind) (rebuilt and re-conditioned on load, never
pickled), the response surface as its coefficients.
"""

from __future__ import annotations

import inspect
import warnings
from itertools import combinations

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from threadpoolctl import threadpool_limits

from bondcal.core.errors import InputFileError, check_number

from .base import SurrogateBase
from .network import MinMaxScaling
from .psobp import PSOBPRegressor


class BPRegressor(PSOBPRegressor):
    """The same network without PSO: Nguyen-Widrow random start, then the same training.

    Its parameters are PSO-BP's with ``use_pso=False`` by default (scikit-learn reads them from
    the signature, so the signature is PSO-BP's with that one default changed).
    """

    kind = "bp"

    def __init__(self, **params):
        super().__init__(**{"use_pso": False, **params})

    _sig = inspect.signature(PSOBPRegressor.__init__)
    __init__.__signature__ = _sig.replace(parameters=[
        p.replace(default=False) if p.name == "use_pso" else p for p in _sig.parameters.values()])
    del _sig


def _gp_kernel(n_inputs: int):
    return ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(n_inputs), (1e-2, 1e2)) + WhiteKernel(
        1e-4, (1e-10, 1e0)
    )


class GPRegressor(SurrogateBase):
    """Gaussian-process (Kriging) surrogate, one process per response.

    Parameters
    ----------
    n_restarts : int
        Extra random starts of the kernel hyper-parameter search.
    seed : int
        Seed of those starts.

    Attributes
    ----------
    kernels_ : list of sklearn kernels
        Fitted kernel of each response.
    scaling_ : dict
        ``{"input": MinMaxScaling}``.
    """

    kind = "gp"

    def __init__(self, *, n_restarts=0, seed=0):
        self.n_restarts = n_restarts
        self.seed = seed

    def _fit(self, X, Y, source):
        n_restarts = check_number(self.n_restarts, "n_restarts", "GPRegressor", lo=0, lo_closed=True, integer=True)
        from bondcal.limits import check_count

        # the fit keeps n x n kernel matrices (and their gradients): sized first (20000 runs of a
        # table were a MemoryError traceback, 3.7 million of a 64 MiB one would have been 100 TB)
        check_count(len(X), "runs to fit a Gaussian process to (n x n matrices)", f"{source} (--model gp)",
                    "max_gp_runs", "fit it to fewer runs, or use another --model")
        self.scaling_ = {"input": MinMaxScaling.fit(X)}
        self.split_ = {"train": np.arange(len(X))}
        Xs = self.scaling_["input"].forward(X)
        self.gps_ = []
        for c in range(Y.shape[1]):
            gp = GaussianProcessRegressor(
                _gp_kernel(X.shape[1]), normalize_y=True, n_restarts_optimizer=n_restarts, random_state=self.seed
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                gp.fit(Xs, Y[:, c])
            self.gps_.append(gp)
        self.kernels_ = [gp.kernel_ for gp in self.gps_]

    def _predict(self, X):
        Xs = self.scaling_["input"].forward(X)
        return np.column_stack([gp.predict(Xs) for gp in self.gps_])

    def _state(self):
        return {
            "scaling": {"input": self.scaling_["input"].to_dict()},
            "kernel_theta": [k.theta.tolist() for k in self.kernels_],
            "kernel": [repr(k) for k in self.kernels_],
        }

    def _load_state(self, s):
        self.scaling_ = {"input": MinMaxScaling.from_dict(s["scaling"]["input"])}
        self.split_ = {"train": np.arange(self.n_samples_)}
        Xs = self.scaling_["input"].forward(self.X_train_)
        self.gps_ = []
        for c, theta in enumerate(s["kernel_theta"]):
            kernel = _gp_kernel(self.X_train_.shape[1]).clone_with_theta(np.asarray(theta, dtype=float))
            gp = GaussianProcessRegressor(kernel, normalize_y=True, optimizer=None)
            with threadpool_limits(limits=1, user_api="blas"):  # as in fit: the same bits
                gp.fit(Xs, self.Y_train_[:, c])
            self.gps_.append(gp)
        self.kernels_ = [gp.kernel_ for gp in self.gps_]


def n_quadratic_terms(n_factors: int) -> int:
    """How many terms :func:`quadratic_terms` has, without building them: 1 + 2i + i(i-1)/2."""
    return (n_factors + 1) * (n_factors + 2) // 2


def quadratic_terms(n_factors: int) -> list[tuple[int, ...]]:
    """Terms of a full quadratic model: (), (i,), (i, j) for i < j, (i, i)."""
    lin = [(a,) for a in range(n_factors)]
    inter = list(combinations(range(n_factors), 2))
    sq = [(a, a) for a in range(n_factors)]
    return [()] + lin + inter + sq


def _design_matrix(Xc: np.ndarray, terms) -> np.ndarray:
    cols = [np.prod(Xc[:, list(t)], axis=1) if t else np.ones(len(Xc)) for t in terms]
    return np.column_stack(cols)


class QuadraticRSM(SurrogateBase):
    """Full quadratic response surface in coded units (-1..1), least squares per response.

    Attributes
    ----------
    terms_ : list of tuple
        Factor indices of each model term (``()`` intercept, ``(a,)``, ``(a, b)``, ``(a, a)``).
    coef_ : ndarray, shape (n_terms, k)
    """

    kind = "rsm"

    def __init__(self):
        pass

    def _fit(self, X, Y, source):
        self.scaling_ = {"input": MinMaxScaling.fit(X)}
        self.split_ = {"train": np.arange(len(X))}
        need = n_quadratic_terms(X.shape[1])  # counted first: 10000 factors are 50 million terms
        if len(X) < need:
            raise InputFileError(
                f"{source} has {len(X)} runs; a quadratic surface in {X.shape[1]} factors needs "
                f"at least {need}."
            )
        self.terms_ = quadratic_terms(X.shape[1])
        A = _design_matrix(self.scaling_["input"].forward(X), self.terms_)
        self.coef_, *_ = np.linalg.lstsq(A, Y, rcond=None)

    def _predict(self, X):
        return _design_matrix(self.scaling_["input"].forward(X), self.terms_) @ self.coef_

    def _state(self):
        return {
            "scaling": {"input": self.scaling_["input"].to_dict()},
            "terms": [list(t) for t in self.terms_],
            "coef": self.coef_.tolist(),
        }

    def _load_state(self, s):
        self.scaling_ = {"input": MinMaxScaling.from_dict(s["scaling"]["input"])}
        self.terms_ = [tuple(t) for t in s["terms"]]
        self.coef_ = np.asarray(s["coef"], dtype=float)
        self.split_ = {"train": np.arange(self.n_samples_)}
