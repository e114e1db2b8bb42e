"""Surrogates of the DEM responses: the paper's PSO-BP network and the baselines it is compared
with (plain BP network, Gaussian process, quadratic response surface), their JSON files and plots.

>>> from bondcal.surrogate import PSOBPRegressor, save_surrogate, load_surrogate
"""

from .baselines import BPRegressor, GPRegressor, QuadraticRSM
from .compare import best_kind, compare_surrogates
from .psobp import PSOBPRegressor
from .serialize import KINDS, load_surrogate, make_surrogate, save_surrogate

__all__ = [
    "PSOBPRegressor",
    "BPRegressor",
    "GPRegressor",
    "QuadraticRSM",
    "KINDS",
    "make_surrogate",
    "save_surrogate",
    "load_surrogate",
    "compare_surrogates",
    "best_kind",
]
