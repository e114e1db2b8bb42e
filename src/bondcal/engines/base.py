"""The one Engine interface.

An engine receives design points — dicts of model parameter keys (see
:mod:`bondcal.core.parameters`) to values in SI units — together with the base model (a
:class:`bondcal.core.model.Model`: complete and validated once, which the points override), and
returns one :class:`RunResult` per point, in order. Every engine (built-in, Yade, external files,
command template) returns the same thing, so every stage of a study works with any of them.

Contract
--------
* ``evaluate`` never raises for a point that fails physically: it returns a RunResult with
  status ``"unstable"``, ``"no-crush"`` or ``"failed"`` and a message. It raises
  :class:`bondcal.core.errors.BondcalError` only for problems that concern all points (a missing
  program, an invalid base model).
* Results are deterministic for a given model, point and engine settings.
* ``settings_key()`` is a JSON-serialisable dict of everything besides the point that changes the
  numbers (engine name and version, packing hash, resolution...). The store keys runs by
  ``(point_hash, settings_key)``.

What an engine receives
-----------------------
``model``: a :class:`~bondcal.core.model.Model` (a read-only dict: granule and packing, particle
and platen materials, the five bond parameters, loading; SI). A plain dict is accepted and
validated once (:func:`~bondcal.core.model.as_model`). ``points``: dicts of the factor keys of a
design (any parameter key may be a factor), SI; the run's parameters are
``model.with_point(point)``. The packing is the built-in engine's for those parameters
(:func:`bondcal.dem.compression.granule_for`: the same spheres for every point of a design, as
the paper does).

What it returns
---------------
One :class:`RunResult` per point, in order: ``travel_m`` from first contact (the first sample at
or above the contact threshold), forces compressive-positive (N), responses from the shared
:func:`bondcal.core.crushing.detect_crushing` with ``loading.drop_fraction`` — so that every
engine's crushing point means the same thing — and ``diagnostics`` with at least ``engine``,
``engine_version``, ``wall_s`` (and ``packing_hash`` when it uses bondcal's packing).

How an engine is made
---------------------
``cls(**options, workers=W, progress=P)``, always through :func:`bondcal.engines.make_engine`:

* ``OPTIONS`` (a class attribute) lists the engine's options, the ``[engine]`` keys of a study
  config besides ``name``; each is a keyword-only argument of ``__init__``. Any other key is
  refused before the engine is made, in one line with the nearest valid key.
* ``in_folder(options, folder)`` (an optional classmethod) returns the options with their
  relative paths taken from ``folder``: a study gives its folder, as it does for ``[target]
  curves`` (``work_root``, a command's program).
* ``workers`` (int, or None for all cores) and ``progress`` (bool) are passed to every engine by
  the executors: the cores the engine may use for one ``evaluate`` call and whether it may show
  progress on a terminal. They are not options (a config cannot set them in ``[engine]``).
* The constructor raises :class:`bondcal.core.errors.EngineError` when the engine cannot run at
  all (missing program, bad template), so the error comes before any run.

Adding an engine
----------------
A class with ``name``, ``version``, ``OPTIONS``, ``simulates``, ``evaluate`` and
``settings_key`` (and optionally ``warmup() -> str``, which the Dask executor calls once on
each worker before a campaign: compile or load what the first run would, return one line),
registered as an entry point of the group ``bondcal.engines`` in its
distribution's metadata (``pyproject.toml``)::

    [project.entry-points."bondcal.engines"]
    my-dem = "my_package.engine:MyEngine"

After ``pip install`` it is a valid ``[engine] name``; bondcal's own engines are registered the
same way. ``simulates = False`` marks an engine whose runs happen elsewhere (the external
engine): the pipeline then leaves the runs pending for ``export-design`` / ``import-results``.
``MODEL_KEYS`` (a class attribute, a frozenset of parameter keys) lists the model keys the
engine honours; :func:`check_model_keys` refuses, in one line, a key outside it that a study
gives (a ``[model]`` value other than the key's default, or a factor). Without ``MODEL_KEYS`` an
engine is taken to honour every key. An engine that runs one program per point can build on
:class:`bondcal.engines.process.SubprocessEngine`. docs/engines.md shows the engines side by
side.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, ClassVar, Protocol, runtime_checkable

from ..core.errors import ConfigError, suggest
from ..core.parameters import PARAMETERS
from ..core.results import RUN_STATUSES, RunResult, point_hash

__all__ = ["Engine", "RunResult", "RUN_STATUSES", "point_hash", "check_options", "check_model_keys",
           "ALL_MODEL_KEYS", "all_keys_but", "given_keys", "refused_keys"]

#: Every model parameter key (:data:`bondcal.core.parameters.PARAMETERS`).
ALL_MODEL_KEYS: frozenset[str] = frozenset(PARAMETERS)


@runtime_checkable
class Engine(Protocol):
    """What every engine implements."""

    name: ClassVar[str]
    version: str
    OPTIONS: ClassVar[tuple[str, ...]]
    simulates: ClassVar[bool]
    # optional: MODEL_KEYS (frozenset of parameter keys), the model keys it honours; absent: all

    def evaluate(self, model: Mapping[str, Any], points: list[dict[str, Any]]) -> list[RunResult]:
        """Simulate each point (model values overridden by the point); one result per point."""
        ...

    def settings_key(self, model: Mapping[str, Any]) -> dict[str, Any]:
        """Everything besides the point that changes the numbers (JSON-serialisable)."""
        ...


def check_options(engine: str, valid: tuple[str, ...], options: Mapping[str, Any], where: str) -> None:
    """Refuse an option that ``engine`` does not take, in one line naming ``where`` and the valid keys."""
    for key in options:
        if key not in valid:
            raise ConfigError(f"Unknown key '{key}' in {where} for engine '{engine}'.{suggest(key, valid)}"
                              f" Valid keys: {', '.join(sorted(valid)) or 'none'}.")


def all_keys_but(*keys: str) -> frozenset[str]:
    """Every model key except ``keys`` (for an engine's ``MODEL_KEYS``)."""
    unknown = [k for k in keys if k not in PARAMETERS]
    if unknown:
        raise KeyError(f"not model keys: {unknown}")
    return ALL_MODEL_KEYS - set(keys)


def given_keys(model: Mapping[str, Any], factors: Iterable[str] = ()) -> dict[str, str]:
    """The model keys a study gives, in :data:`PARAMETERS` order, each with how it is given.

    A key is given when ``model`` holds it at a value other than its default, or when it is a
    factor (the design varies it). A key at its default value is not given.

    Parameters
    ----------
    model : mapping
        Parameter key -> value (SI), e.g. the complete base model.
    factors : iterable of str, or mapping key -> (low, high)
        The factor keys of the design (with their range, SI, when a mapping).

    Returns
    -------
    dict
        Key -> ``"= VALUE"`` or ``"as a factor (LOW to HIGH)"``, for messages.
    """
    factors = factors if isinstance(factors, Mapping) else {k: None for k in factors}
    out: dict[str, str] = {}
    for key, par in PARAMETERS.items():
        if key in factors:
            rng = factors[key]
            unit = f" {par.unit}" if par.unit not in ("", "-") else ""
            out[key] = f"as a factor ({rng[0]:g} to {rng[1]:g}{unit})" if rng is not None else "as a factor"
        elif key in model and model[key] != par.default:
            value = model[key]
            unit = f" {par.unit}" if par.unit not in ("", "-") and not isinstance(value, str) else ""
            out[key] = f"= {value!r}" if isinstance(value, str) else f"= {value:g}{unit}"
    return out


def refused_keys(engine_cls: type, model: Mapping[str, Any], factors: Iterable[str] = ()) -> dict[str, str]:
    """The given model keys (:func:`given_keys`) that ``engine_cls`` does not honour (its ``MODEL_KEYS``)."""
    honoured = getattr(engine_cls, "MODEL_KEYS", None)
    if honoured is None:
        return {}
    return {k: how for k, how in given_keys(model, factors).items() if k not in honoured}


def check_model_keys(engine: str, engine_cls: type, model: Mapping[str, Any], factors: Iterable[str] = (),
                     where: str = "the model") -> None:
    """Refuse, in one line, a model key the study gives that the engine does not honour.

    The same study must mean the same thing on every engine: an engine that would ignore a key
    (``granule.force_scale`` on Yade) refuses it instead.

    Parameters
    ----------
    engine : str
        The engine's name, for the message.
    engine_cls : type
        The engine class; its ``MODEL_KEYS`` are the keys it honours (absent: all).
    model : mapping
        Parameter key -> value (SI); keys at their default value are not checked.
    factors : iterable of str, or mapping key -> (low, high)
        The design's factor keys (always checked: a factor varies its key).
    where : str
        Where the model comes from (``"study.toml"``), for the message.

    Raises
    ------
    ConfigError
        The first refused key (in :data:`PARAMETERS` order), naming it, its value and the engine.
    """
    refused = refused_keys(engine_cls, model, factors)
    if refused:
        key, how = next(iter(refused.items()))
        more = f" (also refused: {', '.join(list(refused)[1:])})" if len(refused) > 1 else ""
        raise ConfigError(f"{where}: {key} {how} is not honoured by the '{engine}' engine, which would ignore it"
                          f"{more}; remove it, or choose an engine that honours it (docs/engines.md, "
                          f"'Model keys').")
