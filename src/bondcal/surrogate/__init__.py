"""Surrogates of the DEM responses: the paper's PSO-BP network and the baselines it is compared
with (plain BP network, Gaussian process, quadratic response surface), their JSON files and plots.

>>> from bondcal.surrogate import PSOBPRegressor, save_surrogate, load_surrogate

The kinds are one registry, :data:`SURROGATES` (:mod:`.registry`): a new kind is one
:func:`register_surrogate` call. Names load on first use, so that reading the registry's names
(``bondcal --help``) does not import scikit-learn.
"""

from importlib import import_module

_WHERE = {
    "PSOBPRegressor": "psobp",
    "BPRegressor": "baselines",
    "GPRegressor": "baselines",
    "QuadraticRSM": "baselines",
    "KINDS": "serialize",
    "make_surrogate": "serialize",
    "save_surrogate": "serialize",
    "load_surrogate": "serialize",
    "compare_surrogates": "compare",
    "best_kind": "compare",
    "SURROGATES": "registry",
    "SurrogateKind": "registry",
    "register_surrogate": "registry",
}
__all__ = list(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
