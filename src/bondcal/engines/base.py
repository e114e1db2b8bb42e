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
An engine that runs one program per point can build on
:class:`bondcal.engines.process.SubprocessEngine`. docs/engines.md shows the engines side by
side.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, Protocol, runtime_checkable

from ..core.errors import ConfigError, suggest
from ..core.results import RUN_STATUSES, RunResult, point_hash

__all__ = ["Engine", "RunResult", "RUN_STATUSES", "point_hash", "check_options"]


@runtime_checkable
class Engine(Protocol):
    """What every engine implements."""

    name: ClassVar[str]
    version: str
    OPTIONS: ClassVar[tuple[str, ...]]
    simulates: ClassVar[bool]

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
