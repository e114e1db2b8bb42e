"""The one registry of surrogate kinds: name -> :class:`SurrogateKind` (class, state schema, help).

The study config's ``[surrogate] model`` and ``baselines`` values, ``bondcal train --model``'s
choices, the kinds ``--model auto`` cross-validates and the loader of ``model.json`` all read
:data:`SURROGATES`. A new kind is one call::

    from bondcal.surrogate.registry import register_surrogate
    register_surrogate("my-kind", MyRegressor, doc="what it is")

(``MyRegressor``: a :class:`bondcal.surrogate.base.SurrogateBase` with ``kind = "my-kind"``), or one
entry point of the group ``bondcal.surrogates`` (object: a class or a :class:`SurrogateKind`) in a
distribution's ``pyproject.toml``. bondcal's own four are registered below, in the order the
cross-validation lists them (ties go to the first). This module imports no numerical library:
the classes are imported when a kind is used.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..core.registry import Registry, _resolve

__all__ = ["SurrogateKind", "SURROGATES", "ENTRY_POINT_GROUP", "register_surrogate", "surrogate_class"]

#: The entry-point group third-party surrogate kinds are registered in.
ENTRY_POINT_GROUP = "bondcal.surrogates"


@dataclass(frozen=True)
class SurrogateKind:
    """One surrogate kind.

    Attributes
    ----------
    name : str
        The kind's name (``model.json``'s ``kind``, ``bondcal train --model NAME``).
    factory : type or str
        Its class (a :class:`~bondcal.surrogate.base.SurrogateBase`), or ``"module:Class"``.
    check_state : callable or str, optional
        ``check_state(state, shape)``: the schema check of the ``state`` of its saved document
        (:func:`bondcal.surrogate.serialize.check_document`; raises its ``_Bad`` naming the field), or
        ``"module:function"``. None: only the common fields are checked, and any damage shows when
        the state is loaded.
    network : bool
        A neural network (hidden layer, training/validation/test split, training record).
    doc : str
        One line of help.
    """

    name: str
    factory: Any
    check_state: Callable | str | None = None
    network: bool = False
    doc: str = ""

    @property
    def cls(self) -> type:
        """The kind's class (imported on first use)."""
        return _resolve(self.factory) if isinstance(self.factory, str) else self.factory

    def state_checker(self) -> Callable | None:
        c = self.check_state
        return _resolve(c) if isinstance(c, str) else c

    def params(self) -> dict[str, Any]:
        """The constructor parameters of the kind and their defaults."""
        return self.cls().get_params()


def _as_kind(name: str, obj: Any) -> SurrogateKind:
    if isinstance(obj, SurrogateKind):
        return obj
    if isinstance(obj, type) and hasattr(obj, "get_params") and hasattr(obj, "fit"):
        return SurrogateKind(name, obj, doc=(obj.__doc__ or "").strip().split("\n")[0])
    raise TypeError(f"the surrogate kind '{name}' is {obj!r}, not a SurrogateKind or a surrogate class")


#: Surrogate kind name -> :class:`SurrogateKind` (bondcal's own, then the ``bondcal.surrogates`` group).
SURROGATES: Registry[SurrogateKind] = Registry("surrogate kind", ENTRY_POINT_GROUP, _as_kind)


def register_surrogate(name: str, factory: Any, *, check_state: Callable | str | None = None, network: bool = False,
                       doc: str = "", replace: bool = False) -> SurrogateKind:
    """Register a surrogate kind (see :class:`SurrogateKind`) and return it.

    Raises
    ------
    ValueError
        ``name`` is registered already (unless ``replace``).
    """
    kind = SurrogateKind(name, factory, check_state, network, doc)
    SURROGATES.register(name, kind, replace=replace)
    return kind


def surrogate_class(name: str) -> type:
    """The class of the registered kind ``name`` (``KeyError`` when there is none)."""
    return SURROGATES[name].cls


_S = "bondcal.surrogate.serialize:"
register_surrogate("pso-bp", "bondcal.surrogate.psobp:PSOBPRegressor", check_state=_S + "check_network_state",
                   network=True, doc="the paper's network: PSO initial weights, then Levenberg-Marquardt")
register_surrogate("bp", "bondcal.surrogate.baselines:BPRegressor", check_state=_S + "check_network_state",
                   network=True, doc="network without PSO")
register_surrogate("gp", "bondcal.surrogate.baselines:GPRegressor", check_state=_S + "check_gp_state",
                   doc="Gaussian process (Kriging)")
register_surrogate("rsm", "bondcal.surrogate.baselines:QuadraticRSM", check_state=_S + "check_rsm_state",
                   doc="quadratic response surface")
