"""The granule model: a complete parameter set, validated once where it enters bondcal.

A :class:`Model` is built at the edge — from a study config's ``[model]`` table, from
``bondcal simulate``'s ``--set`` options, from a script — by validating every value against
:data:`bondcal.core.parameters.PARAMETERS`. Inside bondcal (engines, the DEM test driver) it is
trusted as it is: only the values a design point changes are validated again
(:meth:`Model.with_point`).

It is a read-only ``dict`` (key -> SI value), so JSON, hashing of the store's settings and
``{**model, **point}`` see exactly the dict they saw before; it pickles for Dask workers.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

from .errors import unknown_key
from .parameters import PARAMETERS, resolve


def _read_only(self, *args, **kwargs):
    raise TypeError("a Model is read-only; make a new one with Model(...) or model.with_point(...)")


class Model(dict):
    """Every parameter of a granule model (dotted key -> SI value), validated.

    Parameters
    ----------
    overrides : mapping, optional
        Values that differ from the defaults (the paper's coated fertilizer); unknown keys and
        invalid values raise :class:`bondcal.core.errors.ConfigError` naming ``owner``.
    owner : str
        Where the values come from, for messages (``"study.toml [model]"``, ``"--set"``).
    """

    __slots__ = ()

    def __init__(self, overrides: Mapping[str, Any] | None = None, owner: str = "the model") -> None:
        super().__init__(resolve(dict(overrides or {}), owner))

    @classmethod
    def _trusted(cls, values: Mapping[str, Any]) -> Model:
        """A Model of values already validated (no check)."""
        m = dict.__new__(cls)
        dict.update(m, values)
        return m

    def with_point(self, point: Mapping[str, Any], owner: str = "the design point", *,
                   trusted: Collection[str] = ()) -> Model:
        """This model overridden by a design point, whose values (only) are validated.

        Parameters
        ----------
        point : mapping
            Dotted key -> SI value.
        owner : str
            Where the point comes from, for messages.
        trusted : collection of str
            Keys of ``point`` whose values bondcal set itself from values it validated (the seed
            and size of one packing of an ensemble): taken as they are, not validated again.
        """
        values = dict(self)
        for key, value in point.items():
            if key in trusted:
                values[key] = value
                continue
            if key not in PARAMETERS:
                raise unknown_key(key, PARAMETERS, owner)
            values[key] = PARAMETERS[key].validate(value, owner)
        return Model._trusted(values)

    def overrides(self) -> dict[str, Any]:
        """The values that differ from the defaults."""
        return {k: v for k, v in self.items() if v != PARAMETERS[k].default}

    def __reduce__(self):
        return (Model._trusted, (dict(self),))

    def __repr__(self) -> str:
        return f"Model({self.overrides()!r})"

    __setitem__ = __delitem__ = _read_only
    clear = pop = popitem = setdefault = update = __ior__ = _read_only


def as_model(model: Mapping[str, Any], owner: str = "the model") -> Model:
    """``model`` itself when it is a :class:`Model`, else the Model its values give (validated)."""
    return model if isinstance(model, Model) else Model(model, owner)
