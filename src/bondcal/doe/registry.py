"""The one registry of design kinds: name -> :class:`DesignKind` (a builder with one signature).

``bondcal design KIND``'s choices and help, the study config's ``[screening] design`` and the
screening stage all read :data:`DESIGNS`. Every builder is called the same way::

    build(factors, *, runs=None, levels=4, center=None, alpha="rotatable", seed=None, randomize=False) -> Design

(``factors``: :class:`bondcal.doe.designs.Factor` list; a builder names the arguments its design
has and takes the others as ``**_``, ignored: ``bondcal design`` warns of an option given to a kind
that ignores it, :meth:`DesignKind.uses`). A new kind is one call::

    from bondcal.doe.registry import register_design
    register_design("my-design", my_builder, doc="what it is")

or one entry point of the group ``bondcal.designs`` (object: a builder or a :class:`DesignKind`).
This module imports no numerical library: bondcal's own builders (:mod:`bondcal.doe.designs`) are
imported when a design is built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..core.registry import Registry, _resolve

__all__ = ["DesignKind", "DESIGNS", "ENTRY_POINT_GROUP", "register_design", "build_design"]

#: The entry-point group third-party design kinds are registered in.
ENTRY_POINT_GROUP = "bondcal.designs"


@dataclass(frozen=True)
class DesignKind:
    """One design kind.

    Attributes
    ----------
    name : str
        ``bondcal design NAME``, ``[screening] design = "NAME"``.
    builder : callable or str
        ``builder(factors, *, runs, levels, center, alpha, seed, randomize) -> Design`` (see the
        module docstring), or ``"module:function"``.
    doc : str
        One line of help (``bondcal design --help``).
    """

    name: str
    builder: Callable[..., Any] | str
    doc: str = ""

    def uses(self, option: str) -> bool:
        """Whether the builder takes ``option`` (``"levels"``, ``"alpha"``, ...): a parameter of its
        own name, or a ``**options`` of another name than ``**_`` (which the builder ignores)."""
        import inspect

        fn = _resolve(self.builder) if isinstance(self.builder, str) else self.builder
        params = inspect.signature(fn).parameters.values()
        return any(p.name == option or (p.kind is p.VAR_KEYWORD and p.name != "_") for p in params)

    def build(self, factors, *, runs: int | None = None, levels: Any = 4, center: Any = None,
              alpha: Any = "rotatable", seed: Any = None, randomize: bool = False):
        """The design of ``factors`` (natural units): see the module docstring."""
        fn = _resolve(self.builder) if isinstance(self.builder, str) else self.builder
        return fn(factors, runs=runs, levels=levels, center=center, alpha=alpha, seed=seed, randomize=randomize)


def _as_kind(name: str, obj: Any) -> DesignKind:
    if isinstance(obj, DesignKind):
        return obj
    if callable(obj):
        return DesignKind(name, obj, (obj.__doc__ or "").strip().split("\n")[0])
    raise TypeError(f"the design kind '{name}' is {obj!r}, not a DesignKind or a builder")


#: Design kind name -> :class:`DesignKind` (bondcal's own, then the ``bondcal.designs`` group).
DESIGNS: Registry[DesignKind] = Registry("design kind", ENTRY_POINT_GROUP, _as_kind)


def register_design(name: str, builder: Callable[..., Any] | str, *, doc: str = "",
                    replace: bool = False) -> DesignKind:
    """Register a design kind (see :class:`DesignKind`) and return it.

    Raises
    ------
    ValueError
        ``name`` is registered already (unless ``replace``).
    """
    kind = DesignKind(name, builder, doc)
    DESIGNS.register(name, kind, replace=replace)
    return kind


def build_design(name: str, factors, where: str = "design kinds", **options):
    """Build the design ``name`` (one :class:`~bondcal.core.errors.ConfigError` line for an unknown name)."""
    return DESIGNS.get_or_raise(name, where).build(factors, **options)


_D = "bondcal.doe.designs:"
register_design("pb", _D + "build_plackett_burman",
                doc="Plackett-Burman screening (12, 20 or 24 runs; unused columns kept as dummies D1..)")
register_design("factorial", _D + "build_full_factorial",
                doc="full factorial, --levels equally spaced levels per factor (paper: 4^4 = 256)")
register_design("lhs", _D + "build_latin_hypercube", doc="Latin hypercube of --runs points")
register_design("sobol", _D + "build_sobol", doc="scrambled Sobol sequence of --runs points")
register_design("ccd", _D + "build_central_composite", doc="central composite (rotatable alpha unless --alpha)")
register_design("bbd", _D + "build_box_behnken", doc="Box-Behnken (3 or more factors)")
