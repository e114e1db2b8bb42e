"""A registry of named kinds: bondcal's own, registered in code, and third parties' entry points.

The surrogate kinds (:data:`bondcal.surrogate.registry.SURROGATES`) and the design kinds
(:data:`bondcal.doe.registry.DESIGNS`) are each one :class:`Registry`: name -> entry. Every list of
names (a config key's allowed values, a command's choices, the loader of a saved file) reads the
registry, so a new kind is one :meth:`Registry.register` call (or one entry point of the
registry's group in a distribution's ``pyproject.toml``).

An entry may be given as ``"module:attribute"``: it is imported the first time it is used, so
listing the names (``bondcal --help``) imports nothing heavy.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from importlib import import_module
from typing import Any, Generic, TypeVar

from .errors import ConfigError, suggest

T = TypeVar("T")


def _resolve(ref: str) -> Any:
    module, _, attr = ref.partition(":")
    obj = import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


class Registry(Mapping[str, T], Generic[T]):
    """Name -> entry, in registration order (bondcal's own first, then entry points by name).

    Parameters
    ----------
    what : str
        What the entries are, for messages ("surrogate kind").
    group : str, optional
        Entry-point group read on first use (``bondcal.surrogates``): each entry point's name is a
        name of the registry, its object the entry.
    check : callable, optional
        ``check(name, obj) -> entry``: turns what was registered into the entry (and raises
        ``TypeError`` for what cannot be one); called once, when the entry is first used.
    """

    def __init__(self, what: str, group: str | None = None, check: Callable[[str, Any], T] | None = None):
        self.what = what
        self.group = group
        self._check = check
        self._refs: dict[str, Any] = {}  # name -> entry, "module:attr" or entry point (not loaded)
        self._loaded: dict[str, T] = {}
        self._discovered = group is None
        self._from_group: set[str] = set()

    # -- registering --------------------------------------------------------------------------
    def register(self, name: str, entry: Any, *, replace: bool = False) -> None:
        """Register ``entry`` (or ``"module:attribute"``) as ``name``.

        Raises
        ------
        ValueError
            ``name`` is registered already (unless ``replace``), or is not a non-empty name.
        """
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            raise ValueError(f"a {self.what} needs a non-empty name without spaces around it, not {name!r}")
        self._discover()
        if name in self._refs and not replace:
            raise ValueError(f"the {self.what} '{name}' is registered already (replace=True to replace it)")
        self._refs[name] = entry
        self._loaded.pop(name, None)

    def unregister(self, name: str) -> None:
        """Forget ``name`` (a test's toy kind); nothing when it is not registered."""
        self._from_group.discard(name)
        self._refs.pop(name, None)
        self._loaded.pop(name, None)

    def refresh(self) -> None:
        """Read the entry points again (after installing a package in a running process)."""
        for name in list(self._from_group):
            self.unregister(name)
        self._from_group.clear()
        self._discovered = self.group is None

    def _discover(self) -> None:
        if self._discovered:
            return
        self._discovered = True
        from importlib.metadata import entry_points

        for ep in sorted(entry_points(group=self.group), key=lambda e: (e.name, e.value)):
            if ep.name not in self._refs:  # bondcal's own registration comes first
                self._refs[ep.name] = ep
                self._from_group.add(ep.name)

    # -- reading ------------------------------------------------------------------------------
    def __getitem__(self, name: str) -> T:
        self._discover()
        if name not in self._loaded:
            ref = self._refs[name]  # KeyError for an unknown name, as a Mapping does
            try:
                obj = ref.load() if hasattr(ref, "load") and hasattr(ref, "group") else (
                    _resolve(ref) if isinstance(ref, str) else ref)
            except (ImportError, AttributeError) as exc:
                raise ConfigError(f"The {self.what} '{name}' ({getattr(ref, 'value', ref)}) cannot be "
                                  f"loaded: {exc}.") from None
            self._loaded[name] = self._check(name, obj) if self._check else obj
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        self._discover()
        return iter(list(self._refs))

    def __len__(self) -> int:
        self._discover()
        return len(self._refs)

    def __contains__(self, name: object) -> bool:
        self._discover()
        return name in self._refs

    def names(self) -> tuple[str, ...]:
        """The registered names, in order."""
        return tuple(self)

    def get_or_raise(self, name: str, where: str) -> T:
        """The entry of ``name``, or one :class:`ConfigError` line naming ``where`` and the valid names."""
        if name not in self:
            raise ConfigError(f"Unknown {self.what} {name!r} in {where}.{suggest(str(name), self)} "
                              f"Valid: {', '.join(self)}.")
        return self[name]

    def __repr__(self) -> str:
        return f"Registry({self.what!r}: {', '.join(self)})"
